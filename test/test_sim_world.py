"""SimWorld: exact vehicle dynamics, rigid obstacle motion, episode outcomes, map and lidar."""
import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from sim_world.config import LidarConfig, SimConfig
from sim_world.geometry import rotation
from sim_world.scenario import load_scenario, ObstacleSpec, Scenario
from sim_world.world import OBSTACLE_STATE_FIELDS, SimWorld


def empty_scenario(goal=(50.0, 0.0), time_limit_s=30.0, obstacles=()):
    return Scenario(name='empty', obstacles=list(obstacles), start=(0.0, 0.0), goal=goal,
                    time_limit_s=time_limit_s)


def box(oid, x, y, length=1.0, width=1.0, **motion):
    return ObstacleSpec(id=oid, kind='box', params={'length': length, 'width': width}, x=x, y=y,
                        n_points=50, **motion)


def test_constant_force_follows_the_analytic_trajectory():
    world = SimWorld(empty_scenario())
    force = np.array([3.0, -2.0])          # [N], within the limits; m = 1 kg
    for _ in range(20):                     # 20 sensor periods of 0.05 s = 1 s
        obs = world.step(force)
    assert obs.t == pytest.approx(1.0)
    assert_allclose(obs.state[:2], 0.5 * force * 1.0 ** 2, atol=1e-12)
    assert_allclose(obs.state[2:], force * 1.0, atol=1e-12)
    obs = world.step(np.zeros(2), duration=0.5)   # coasting
    assert obs.t == pytest.approx(1.5)
    assert_allclose(obs.state[:2], 0.5 * force + force * 0.5, atol=1e-12)


def test_force_is_saturated_per_axis_and_speed_clipped():
    world = SimWorld(empty_scenario(goal=(500.0, 500.0)))
    obs = world.step(np.array([100.0, -50.0]), duration=0.5)
    assert_allclose(obs.state, [0.5 * 20 * 0.25, -0.5 * 20 * 0.25, 10.0, -10.0], atol=1e-12)
    obs = world.step(np.array([100.0, 100.0]), duration=2.0)
    assert obs.state[2] == pytest.approx(20.0) and obs.state[3] == pytest.approx(20.0)


def test_non_finite_force_is_refused():
    world = SimWorld(empty_scenario())
    with pytest.raises(ValueError):
        world.step(np.array([np.nan, 0.0]))
    assert world.t == 0.0


def test_map2_points_move_rigidly_with_v_and_omega():
    world = SimWorld(load_scenario('map-2'))
    spec = world.scenario.obstacles[0]
    centre0 = np.array([spec.x, spec.y])
    p0, p1 = world.obstacle_points(0.0), world.obstacle_points(1.0)
    expected = (p0 - centre0) @ rotation(math.pi / 2).T + centre0 + np.array([5.0, 2.0])
    assert_allclose(p1, expected, atol=1e-9)
    # the reported point velocity is the derivative of the motion
    dt = 1e-6
    numeric = (world.obstacle_points(0.3 + dt) - world.obstacle_points(0.3 - dt)) / (2 * dt)
    assert_allclose(world.point_velocities(0.3), numeric, atol=1e-5)


def test_map3_points_translate_by_minus_5_m_in_one_second():
    world = SimWorld(load_scenario('map-3'))
    displacement = world.obstacle_points(1.0) - world.obstacle_points(0.0)
    assert_allclose(displacement, np.tile([-5.0, 0.0], (displacement.shape[0], 1)), atol=1e-9)


@pytest.mark.parametrize('name', ['map-4', 'map-5'])
def test_rotating_obstacles_turn_a_quarter_in_one_second_and_walls_stay(name):
    world = SimWorld(load_scenario(name))
    p0, p1 = world.obstacle_points(0.0), world.obstacle_points(1.0)
    for spec in world.scenario.obstacles:
        mask = world.point_ids == spec.id
        centre = np.array([spec.x, spec.y])
        angle = math.pi / 2 if spec.kind == 'plus' else 0.0
        expected = (p0[mask] - centre) @ rotation(angle).T + centre
        assert_allclose(p1[mask], expected, atol=1e-9)


def test_obstacle_states_table_matches_the_poses():
    world = SimWorld(load_scenario('map-2'))
    rows = world.obstacle_states(2.0)
    assert OBSTACLE_STATE_FIELDS == ('id', 'x', 'y', 'theta', 'vx', 'vy', 'omega')
    assert_allclose(rows, [[1, 5.0, 2.0, math.pi, 5.0, 2.0, math.pi / 2]])


def test_collision_ends_and_freezes_the_episode():
    world = SimWorld(load_scenario('map-4'))
    obs = world.step(np.array([0.0, 20.0]), duration=2.0)   # straight up into wall 1
    outcome = obs.outcome
    assert outcome is not None and outcome.status == 'collided'
    assert outcome.collided_with == 1
    assert outcome.time_to_goal_s is None
    assert outcome.min_clearance_m <= 0.0
    # the first physics step that overlaps ends it: y + r just past the wall face at y = 3.0
    assert 2.8 <= obs.state[1] <= 2.8 + 0.1
    frozen = world.step(np.array([20.0, 0.0]))
    assert frozen.t == obs.t and frozen.outcome is outcome
    assert_allclose(frozen.state, obs.state)


def test_reaching_the_goal_reports_time_and_path_length():
    world = SimWorld(empty_scenario(goal=(2.0, 0.0)))
    obs = world.step(np.array([20.0, 0.0]), duration=1.0)
    assert obs.outcome.status == 'reached'
    # x = 10 t^2 reaches 2 - 0.3 m at t = sqrt(0.17); first physics step at/after it
    assert obs.outcome.time_to_goal_s == pytest.approx(math.sqrt(0.17), abs=0.005)
    assert obs.outcome.path_length_m == pytest.approx(obs.state[0], abs=1e-9)
    assert obs.outcome.min_clearance_m == math.inf
    assert '"status": "reached"' in obs.outcome.to_json()


def test_timeout():
    world = SimWorld(empty_scenario(time_limit_s=0.5))
    obs = None
    for _ in range(20):
        obs = world.step(np.zeros(2))
    assert obs.outcome.status == 'timeout' and obs.outcome.t == pytest.approx(0.5)


def test_clearance_of_the_vehicle_disc():
    world = SimWorld(empty_scenario(obstacles=[box(1, 3.0, 0.0)]))   # x in [2.5, 3.5]
    assert world.clearance() == pytest.approx(2.5 - 0.2)
    assert world.clearance((2.3, 0.0)) == pytest.approx(0.0, abs=1e-12)
    assert world.clearance((3.0, 0.0)) < 0.0


def test_map_mode_noise_and_dropout_are_seeded():
    config = SimConfig(point_noise_std_m=0.01, dropout_prob=0.2, seed=7)
    a = SimWorld(load_scenario('map-1'), config).step(np.zeros(2))
    b = SimWorld(load_scenario('map-1'), SimConfig(point_noise_std_m=0.01, dropout_prob=0.2,
                                                   seed=7)).step(np.zeros(2))
    assert_allclose(a.points, b.points)
    assert 300 < a.points.shape[0] < 520
    assert a.point_obstacle_ids.shape[0] == a.points.shape[0]
    clean = SimWorld(load_scenario('map-1')).step(np.zeros(2))
    assert clean.points.shape == (520, 2) and clean.ranges is None


def lidar_world(obstacles, **lidar):
    config = SimConfig(sensing_mode='lidar', lidar=LidarConfig(**lidar))
    return SimWorld(empty_scenario(obstacles=obstacles), config)


def test_lidar_does_not_see_an_obstacle_behind_another():
    near, hidden = box(1, 3.0, 0.0, 1.0, 2.0), box(2, 6.0, 0.0, 1.0, 1.0)
    obs = lidar_world([near, hidden], beams=360).observe()
    assert set(obs.point_obstacle_ids.tolist()) == {1}
    scan = obs.scan
    beam0 = int(round((0.0 - scan.angle_min) / scan.angle_increment))
    assert obs.ranges[beam0] == pytest.approx(2.5)
    assert obs.ranges.shape == (360,)
    assert np.isinf(obs.ranges).sum() == 360 - obs.points.shape[0]
    # without the near box, the far one is seen
    alone = lidar_world([hidden], beams=360).observe()
    assert set(alone.point_obstacle_ids.tolist()) == {2}


def test_lidar_does_not_report_returns_beyond_max_range():
    far = box(1, 12.0, 0.0, 1.0, 4.0)                  # nearest face at 11.5 m
    obs = lidar_world([far], max_range_m=10.0).observe()
    assert obs.points.shape == (0, 2)
    assert np.isinf(obs.ranges).all()
    near_enough = lidar_world([far], max_range_m=12.0).observe()
    assert near_enough.points.shape[0] > 0
    assert np.nanmax(near_enough.ranges[np.isfinite(near_enough.ranges)]) <= 12.0


def test_lidar_points_lie_on_the_true_shapes():
    world = SimWorld(load_scenario('map-5'), SimConfig(sensing_mode='lidar'))
    obs = world.step(np.zeros(2))
    polygons = dict(world.polygons())
    from sim_world.geometry import distance_to_boundary
    for oid in set(obs.point_obstacle_ids.tolist()):
        pts = obs.points[obs.point_obstacle_ids == oid]
        assert distance_to_boundary(pts, polygons[oid]).max() < 1e-9
