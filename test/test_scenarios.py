"""The paper's five maps (DESIGN §7), scenario files, and the seeded random generator."""
import math

import numpy as np
import pytest
from sim_world import geometry
from sim_world.generator import generate_scenario
from sim_world.obstacles import RigidObstacle
from sim_world.scenario import (load_scenario, ObstacleSpec, PAPER_MAPS, parse_number,
                                resolve_scenario_path, save_scenario, Scenario)
from sim_world.world import SimWorld

PAPER = {  # name: (points, obstacles, moving, ellipses, optimal clusters)
    'map-1': (520, 6, 0, 6, 6),
    'map-2': (214, 1, 1, 2, 2),
    'map-3': (248, 2, 2, 4, 4),
    'map-4': (908, 3, 1, 4, 4),
    'map-5': (2418, 8, 4, 12, 12),
}
PHASES_S = np.linspace(0.0, 1.0, 41)    # one period of a plus turning at pi/2 rad/s (+ 1/4)


@pytest.mark.parametrize('name', PAPER_MAPS)
def test_paper_map_counts(name):
    points, n_obstacles, n_moving, ellipses, clusters = PAPER[name]
    scenario = load_scenario(name)
    assert scenario.name == name
    assert scenario.n_points == points
    assert SimWorld(scenario).observe().points.shape == (points, 2)
    assert len(scenario.obstacles) == n_obstacles
    assert sum(not spec.is_static for spec in scenario.obstacles) == n_moving
    assert scenario.expected_ellipses == ellipses
    assert sum(spec.expected_ellipses for spec in scenario.obstacles) == ellipses
    assert scenario.optimal_clusters == clusters
    assert scenario.vehicle_radius_m == 0.2


def test_paper_map_motions():
    (plus,) = load_scenario('map-2').obstacles
    assert plus.kind == 'plus'
    assert (plus.vx, plus.vy, plus.omega) == (5.0, 2.0, pytest.approx(math.pi / 2))
    for spec in load_scenario('map-3').obstacles:
        assert (spec.vx, spec.vy, spec.omega) == (-5.0, 0.0, 0.0)
    for name, n_walls in (('map-4', 2), ('map-5', 4)):
        specs = load_scenario(name).obstacles
        walls = [s for s in specs if s.is_static]
        turning = [s for s in specs if not s.is_static]
        assert len(walls) == n_walls and all(s.kind == 'box' for s in walls)
        assert all(s.kind == 'plus' and s.omega == pytest.approx(math.pi / 2)
                   and s.vx == 0.0 and s.vy == 0.0 for s in turning)


@pytest.mark.parametrize('name', PAPER_MAPS)
def test_start_and_goal_are_free_and_goal_beyond_the_obstacles(name):
    scenario = load_scenario(name)
    world = SimWorld(scenario)
    assert world.clearance(scenario.start, 0.0) > 0.5
    assert world.clearance(scenario.goal, 0.0) > 0.5
    assert 5.0 <= scenario.distance_m <= 25.0
    # the straight line start -> goal is blocked at t = 0 in every planning map
    if name in ('map-1', 'map-3', 'map-4', 'map-5'):
        line = np.linspace(scenario.start, scenario.goal, 400)
        blocked = [geometry.points_in_polygon(line, poly).any() for _, poly in world.polygons(0)]
        assert any(blocked)


def _gap_m(a: RigidObstacle, b: RigidObstacle, t: float) -> float:
    return geometry.polygons_distance(a.polygon(t), b.polygon(t))


@pytest.mark.parametrize('name', ['map-4', 'map-5'])
def test_rotating_obstacles_leave_a_passable_gap_to_the_walls(name):
    scenario = load_scenario(name)
    obstacles = [RigidObstacle.from_spec(s) for s in scenario.obstacles]
    walls = [o for o in obstacles if o.is_static]
    diameter = 2 * scenario.vehicle_radius_m
    for plus in (o for o in obstacles if not o.is_static):
        gaps = np.array([min(_gap_m(plus, wall, t) for wall in walls) for t in PHASES_S])
        # every plus can be passed at some phase with >= 1 m to spare on its wide side ...
        wide = max(max(_gap_m(plus, wall, t) for t in PHASES_S) for wall in walls)
        assert wide >= diameter + 1.0
        # ... and is never jammed against a wall
        assert gaps.min() >= diameter + 0.5


@pytest.mark.parametrize('name', ['map-4', 'map-5'])
def test_goal_is_reached_only_past_the_rotating_obstacles(name):
    scenario = load_scenario(name)
    world = SimWorld(scenario)
    walls = [poly for (oid, poly), spec in zip(world.polygons(0), scenario.obstacles)
             if spec.is_static]
    ys = [y for poly in walls for y in poly[:, 1]]
    xs = [x for poly in walls for x in poly[:, 0]]
    # the walls enclose start and goal vertically and extend past both ends
    for point in (scenario.start, scenario.goal):
        assert min(ys) < point[1] < max(ys)
        assert min(xs) < point[0] - 1.5 and point[0] + 1.5 < max(xs)
    # every plus sweeps across the band between the walls that the vehicle must cross
    for spec in scenario.obstacles:
        if not spec.is_static:
            assert min(scenario.start[0], scenario.goal[0]) < spec.x < max(scenario.start[0],
                                                                           scenario.goal[0])


def test_map5_room_is_closed_to_the_vehicle():
    scenario = load_scenario('map-5')
    walls = [RigidObstacle.from_spec(s) for s in scenario.obstacles if s.is_static]
    diameter = 2 * scenario.vehicle_radius_m
    end_walls = [w for w in walls if abs(w.theta) > 1.0]
    long_walls = [w for w in walls if abs(w.theta) < 1.0]
    for end in end_walls:
        for side in long_walls:
            assert _gap_m(end, side, 0.0) < diameter


def test_save_and_load_round_trip(tmp_path):
    scenario = load_scenario('map-5')
    path = save_scenario(scenario, tmp_path / 'copy.yaml')
    again = load_scenario(path)
    assert again.to_dict() == scenario.to_dict()


def test_named_scenarios_are_found_in_an_installed_share_dir(tmp_path, monkeypatch):
    share = tmp_path / 'share' / 'ellipsoid_nav' / 'config' / 'scenarios'
    scenario = load_scenario('map-2')
    scenario.name = 'installed-only'
    save_scenario(scenario, share / 'installed-only.yaml')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    assert resolve_scenario_path('installed-only') == share / 'installed-only.yaml'
    assert load_scenario('installed-only').n_points == 214
    assert resolve_scenario_path('map-1').name == 'map-1.yaml'
    with pytest.raises(FileNotFoundError):
        load_scenario('map-99')


def test_scenario_validation_and_pi_expressions():
    assert parse_number('pi/2') == pytest.approx(math.pi / 2)
    assert parse_number('-pi / 4') == pytest.approx(-math.pi / 4)
    with pytest.raises(ValueError):
        parse_number('__import__("os")')
    with pytest.raises(ValueError):
        ObstacleSpec(id=1, kind='blob', params={}).validate()
    with pytest.raises(ValueError):
        Scenario.from_dict({'name': 'x', 'start': [0, 0], 'goal': [1, 1], 'obstacles': [
            {'id': 1, 'kind': 'box', 'params': {'length': 1, 'width': 1}},
            {'id': 1, 'kind': 'box', 'params': {'length': 1, 'width': 1}}]})


@pytest.mark.parametrize('layout', ['arena', 'corridor'])
def test_generator_is_deterministic_and_keeps_start_and_goal_free(layout):
    first = generate_scenario(11, n_static=4, n_moving=3, difficulty=0.7, layout=layout)
    again = generate_scenario(11, n_static=4, n_moving=3, difficulty=0.7, layout=layout)
    other = generate_scenario(12, n_static=4, n_moving=3, difficulty=0.7, layout=layout)
    assert first.to_dict() == again.to_dict()
    assert first.to_dict() != other.to_dict()
    walls = 2 if layout == 'corridor' else 0
    for seed in range(3):
        scenario = generate_scenario(seed, n_static=4, n_moving=3, difficulty=0.7, layout=layout)
        assert len(scenario.obstacles) == 4 + 3 + walls
        assert sum(not s.is_static for s in scenario.obstacles) == 3
        assert scenario.expected_ellipses == sum(s.expected_ellipses
                                                 for s in scenario.obstacles)
        world = SimWorld(scenario)
        for t in np.linspace(0.0, 1.0, 51):
            assert world.clearance(scenario.start, t) > 0.0
            assert world.clearance(scenario.goal, t) > 0.0
        polygons = [poly for _, poly in world.polygons(0.0)]
        for i, a in enumerate(polygons):
            for b in polygons[i + 1:]:
                assert geometry.polygons_distance(a, b) > 0.0


def test_generator_refuses_bad_arguments():
    with pytest.raises(ValueError):
        generate_scenario(0, difficulty=1.5)
    with pytest.raises(ValueError):
        generate_scenario(0, layout='maze')
