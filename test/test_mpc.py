"""MPC core (no rclpy): closed loops with the point-mass model, the enlarged ellipse, failures."""
from dataclasses import fields, replace
from pathlib import Path

import casadi as ca
from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.ellipse_geometry import (boundary_points, enlarged_semi_axes,
                                                signed_distance)
from ellipsoid_planner.mpc import MpcPlanner, N_SLOT
from ellipsoid_planner.obstacles import extrapolate_track
from ellipsoid_planner.point_mass import brake_command, discrete_matrices, simulate_point_mass
import numpy as np
from numpy.testing import assert_allclose
import pytest

REPO = Path(__file__).resolve().parents[1]
CONFIG = PlannerConfig()   # the defaults = the fast profile, config/planner.yaml
DT = CONFIG.dt
RADIUS = CONFIG.vehicle_radius
SUBSTEPS = 10   # collision checks between control steps


PAPER = PlannerConfig.from_yaml(REPO / 'config' / 'planner_paper.yaml')
FAST = PlannerConfig.from_yaml(REPO / 'config' / 'planner.yaml')   # the default profile
TABLE1 = PlannerConfig.from_yaml(REPO / 'config' / 'planner_table1.yaml')
# What Table I (both Table I files) sets apart from the fast default, field by field.
TABLE_I_COSTS = {'q_diag': [1.0] * 4, 'p_diag': [0.1, 0.1], 'position_cost': 'quadratic',
                 'terminal_speed': 1000.0, 'swept_collision': False}


@pytest.fixture(scope='module')
def planner():
    """One planner built once for the whole module (as the node does); reset per test."""
    return MpcPlanner(CONFIG)


@pytest.fixture(scope='module')
def paper_planner():
    """Return the paper profile's planner (config/planner_paper.yaml), built once."""
    return MpcPlanner(PAPER)


def true_pose(obstacle: dict, t: float) -> tuple[float, float, float]:
    """Return the TRUE obstacle pose at time ``t``: constant velocity and spin from t = 0."""
    return (obstacle['cx'] + obstacle['vx'] * t, obstacle['cy'] + obstacle['vy'] * t,
            obstacle['theta'] + obstacle['omega'] * t)


def as_track(obstacle: dict, t: float) -> Track:
    """Return what perception would publish at ``t``: the true ellipse and motion."""
    cx, cy, theta = true_pose(obstacle, t)
    return Track(id=obstacle.get('id', 0), stamp=t, cx=cx, cy=cy, r1=obstacle['r1'],
                 r2=obstacle['r2'], theta=theta % np.pi, vx=obstacle['vx'],
                 vy=obstacle['vy'], omega=obstacle['omega'])


def clearance(position: np.ndarray, obstacle: dict, t: float) -> float:
    """Distance [m] between the vehicle disc and the TRUE ellipse (< 0 = collision)."""
    cx, cy, theta = true_pose(obstacle, t)
    # signed_distance takes (r1, r2) with theta the angle of the r2 axis, as the Track does
    return float(signed_distance(position[None, :], cx, cy, obstacle['r1'], obstacle['r2'],
                                 theta)[0]) - RADIUS


def closed_loop(planner: MpcPlanner, goal, obstacles=(), steps=300, start=(0.0, 0.0)):
    """Run plan → apply force for dt (exact model) → repeat; check collisions on substeps."""
    planner.reset()
    state = np.array([start[0], start[1], 0.0, 0.0])
    states, results = [state], []
    min_clearance = np.inf
    for step in range(steps):
        t = step * DT
        result = planner.solve(state, np.asarray(goal, float),
                               [as_track(o, t) for o in obstacles], t)
        assert np.all(np.isfinite(result.force)) and np.all(np.isfinite(result.trajectory))
        results.append(result)
        for k in range(1, SUBSTEPS + 1):
            sub = simulate_point_mass(state, result.force, DT * k / SUBSTEPS)
            for obstacle in obstacles:
                min_clearance = min(min_clearance,
                                    clearance(sub[:2], obstacle, t + DT * k / SUBSTEPS))
        state = simulate_point_mass(state, result.force, DT)
        states.append(state)
    return np.array(states), results, min_clearance


def first_arrival(states: np.ndarray, goal, tol=CONFIG.goal_tolerance,
                  speed_tol=CONFIG.goal_speed_tolerance) -> int:
    """Index of the first state within the goal tolerance and nearly at rest (-1 = never)."""
    near = np.linalg.norm(states[:, :2] - np.asarray(goal), axis=1) < tol
    slow = np.linalg.norm(states[:, 2:], axis=1) < speed_tol
    hits = np.flatnonzero(near & slow)
    return int(hits[0]) if hits.size else -1


# ------------------------------------------------------------------ model and helpers
def test_exact_model_matches_fine_integration():
    state, force = np.array([1.0, -2.0, 3.0, 0.5]), np.array([4.0, -20.0])
    fine = state.copy()
    for _ in range(1000):
        fine = fine + DT / 1000 * np.array([fine[2], fine[3], force[0], force[1]])
    assert_allclose(simulate_point_mass(state, force, DT), fine, atol=1e-4)
    a_e, b_e = discrete_matrices(DT, 1.0, 'euler')
    assert_allclose(b_e[0:2], 0.0)   # Euler: position does not see the force in one step


def test_brake_command_stops_or_saturates():
    assert_allclose(brake_command(np.array([0, 0, 0.5, -0.25]), DT, 1.0, 20.0), [-10.0, 5.0])
    assert_allclose(brake_command(np.array([0, 0, 30.0, -30.0]), DT, 1.0, 20.0), [-20.0, 20.0])
    assert_allclose(brake_command(np.array([0, 0, np.nan, 1.0]), DT, 1.0, 20.0), [0.0, -20.0])
    state = np.array([0, 0, 0.5, -0.25])
    assert_allclose(simulate_point_mass(state, brake_command(state, DT, 1.0, 20.0), DT)[2:], 0.0,
                    atol=1e-12)


def test_signed_distance_matches_dense_boundary_sampling():
    rng = np.random.default_rng(3)
    points = rng.uniform(-3.0, 3.0, size=(500, 2))
    for r1, r2, theta in [(0.3, 2.0, 0.7), (1.0, 1.0, 0.0), (0.05, 1.5, 2.5)]:
        dense = boundary_points(0.2, -0.1, r1, r2, theta, count=200_000)
        nearest = np.min(np.linalg.norm(points[:, None, :] - dense[None, ::50], axis=2), axis=1)
        exact = np.abs(signed_distance(points, 0.2, -0.1, r1, r2, theta))
        assert np.all(exact <= nearest + 1e-9)              # never farther than a sample
        assert np.max(nearest - exact) < 5e-3                # and close to the 4000-sample bound


def test_extrapolation_moves_a_late_ellipse_to_now():
    track = Track(id=1, stamp=10.0, cx=1.0, cy=2.0, r1=0.5, r2=1.0, theta=0.1, vx=2.0, vy=-1.0,
                  omega=0.5)
    assert_allclose(extrapolate_track(track, 10.5, 1.0), (2.0, 1.5, 0.35))
    assert_allclose(extrapolate_track(track, 20.0, 1.0), (3.0, 1.0, 0.6))   # age capped at 1 s


# ------------------------------------------------------------------ the enlarged ellipse
@pytest.mark.parametrize('r1,r2', [(0.5, 0.5), (0.3, 1.0), (0.05, 2.0), (0.1, 0.4)])
def test_enlarged_ellipse_keeps_the_disc_off_the_true_ellipse(r1, r2):
    radius = RADIUS + CONFIG.safety_margin
    big_r1, big_r2 = enlarged_semi_axes(r1, r2, radius, 'minkowski')
    assert big_r1 <= big_r2       # the enlarged ellipse keeps the convention (minor, major)
    on_enlarged = boundary_points(0.0, 0.0, big_r1, big_r2, 0.4, count=4000)
    assert signed_distance(on_enlarged, 0.0, 0.0, r1, r2, 0.4).min() >= radius - 1e-6
    if r1 == r2:
        assert_allclose((big_r1, big_r2), (r1 + radius, r2 + radius), atol=1e-3)


def test_additive_enlargement_is_not_conservative_for_a_needle():
    """Why 'minkowski' is the default: (r1 + r, r2 + r) lets the disc touch a thin bar."""
    radius = 0.3
    big_r1, big_r2 = enlarged_semi_axes(0.05, 2.0, radius, 'additive')
    on_enlarged = boundary_points(0.0, 0.0, big_r1, big_r2, 0.0, count=4000)
    assert signed_distance(on_enlarged, 0.0, 0.0, 0.05, 2.0, 0.0).min() < radius - 0.05


def test_planner_uses_the_enlarged_ellipse(planner):
    assert planner.enlarged_axes(0.3, 1.0) == enlarged_semi_axes(
        0.3, 1.0, RADIUS + CONFIG.safety_margin, 'minkowski')
    obstacle = {'cx': 3.0, 'cy': 0.0, 'r1': 0.3, 'r2': 1.0, 'theta': np.pi / 2, 'vx': 0.0,
                'vy': 0.0, 'omega': 0.0}
    planner.reset()
    result = planner.solve(np.array([0.0, 0.0, 6.0, 0.0]), np.array([6.0, 0.0]),
                           [as_track(obstacle, 0.0)], 0.0)
    assert result.ok and result.max_slack < 1e-4
    for point in result.trajectory[1:, :2]:    # every planned stage keeps the disc clear
        assert clearance(point, obstacle, 0.0) >= CONFIG.safety_margin - 1e-3


# ------------------------------------------------------------------ closed loops
def test_free_space_reaches_a_goal_10_m_away_and_stops(planner):
    goal = (10.0, 0.0)
    states, results, _ = closed_loop(planner, goal, steps=300)   # 15 s
    arrival = first_arrival(states, goal)
    assert 0 < arrival < 240, f'not at rest at the goal within 12 s (arrival {arrival})'
    after = states[arrival:]
    assert np.max(np.linalg.norm(after[:, :2] - goal, axis=1)) < CONFIG.goal_tolerance
    assert np.max(np.abs(states[:, 2:])) <= CONFIG.v_max + 1e-6
    assert all(r.ok for r in results)
    assert max(np.max(np.abs(r.force)) for r in results) <= CONFIG.u_max + 1e-9


def test_the_true_clearance_measures_the_ellipse_the_planner_sees():
    """The angle theta is that of the r2 axis: a vertical wall covers (0, 1), not (1, 0)."""
    wall = {'cx': 0.0, 'cy': 0.0, 'r1': 0.4, 'r2': 1.2, 'theta': np.pi / 2, 'vx': 0.0,
            'vy': 0.0, 'omega': 0.0}
    track = as_track(wall, 0.0)
    assert ellipse_level(0.0, 1.0, track.cx, track.cy, track.r1, track.r2, track.theta) < 1.0
    assert clearance(np.array([0.0, 1.0]), wall, 0.0) < -RADIUS
    assert clearance(np.array([1.0, 0.0]), wall, 0.0) == pytest.approx(0.6 - RADIUS, abs=1e-6)


def test_static_ellipse_on_the_line_is_avoided(planner):
    goal = (10.0, 0.0)
    wall = {'cx': 5.0, 'cy': 0.0, 'r1': 0.4, 'r2': 1.2, 'theta': np.pi / 2, 'vx': 0.0,
            'vy': 0.0, 'omega': 0.0}
    states, _, min_clearance = closed_loop(planner, goal, [wall], steps=300)
    assert min_clearance > 0.0
    assert np.max(np.abs(states[:, 1])) > wall['r2']          # it went around, not through
    assert first_arrival(states, goal) > 0


@pytest.mark.parametrize('profile', ['default', 'paper'])
def test_moving_ellipse_crossing_the_path_is_avoided(planner, paper_planner, profile):
    planner = planner if profile == 'default' else paper_planner
    goal = (10.0, 0.0)
    # Honest setup: timed so that the obstacle-free run of this profile would be hit by it.
    free, _, _ = closed_loop(planner, goal, [], steps=120)
    crossing_time = DT * int(np.argmax(free[:, 0] >= 4.0))
    crossing = {'cx': 4.0, 'cy': -5.0 * crossing_time, 'r1': 0.5, 'r2': 0.8, 'theta': 0.0,
                'vx': 0.0, 'vy': 5.0, 'omega': 0.0}
    hit = min(clearance(free[k, :2], crossing, k * DT) for k in range(len(free)))
    assert hit < 0.0
    states, _, min_clearance = closed_loop(planner, goal, [crossing], steps=300)
    assert min_clearance > 0.0
    assert first_arrival(states, goal) > 0


def test_rotating_bar_is_avoided(planner):
    goal = (10.0, 0.0)
    bar = {'cx': 5.0, 'cy': 0.0, 'r1': 0.15, 'r2': 1.5, 'theta': 0.0, 'vx': 0.0, 'vy': 0.0,
           'omega': np.pi / 2}
    states, _, min_clearance = closed_loop(planner, goal, [bar], steps=300)
    assert min_clearance > 0.0
    assert first_arrival(states, goal) > 0


# ------------------------------------------------------------------ selection and slots
def test_nearest_surfaces_are_selected_when_slots_run_out(planner):
    state = np.zeros(4)
    tracks = [Track(id=k, stamp=0.0, cx=3.0 + k, cy=5.0, r1=0.3, r2=0.3, theta=0.0)
              for k in range(20)]
    # Far centre but long axis pointing at the vehicle: its surface is the nearest one.
    tracks.append(Track(id=99, stamp=0.0, cx=30.0, cy=0.0, r1=0.2, r2=29.0, theta=0.0))
    selected = planner.select_tracks(state, tracks, 0.0)
    ids = {track.id for track, _ in selected}
    assert len(selected) == CONFIG.max_ellipses
    assert 99 in ids and ids - {99} == set(range(CONFIG.max_ellipses - 1))


def test_empty_and_non_finite_tracks(planner):
    planner.reset()
    bad = Track(id=1, stamp=0.0, cx=float('nan'), cy=0.0, r1=0.3, r2=0.5, theta=0.0)
    result = planner.solve(np.zeros(4), np.array([1.0, 0.0]), [bad], 0.0)
    assert result.ok and result.n_obstacles_used == 0
    assert np.all(np.isfinite(result.trajectory))


# ------------------------------------------------------------------ failure paths
def test_forced_failure_inside_an_obstacle_without_slack_brakes():
    hard = MpcPlanner(replace(CONFIG, allow_slack=False, horizon=5, max_ellipses=1))
    state = np.array([0.0, 0.0, 1.0, -2.0])
    inside = Track(id=1, stamp=0.0, cx=0.0, cy=0.0, r1=1.0, r2=2.0, theta=0.0)
    result = hard.solve(state, np.array([10.0, 0.0]), [inside], 0.0)
    assert not result.ok and result.status.startswith('brake: solver failed')
    assert_allclose(result.force, hard.brake_command(state))
    assert np.all(np.isfinite(result.trajectory)) and result.trajectory.shape == (6, 4)


@pytest.mark.parametrize('state,goal,why', [
    ([np.nan, 0.0, 1.0, 0.0], [1.0, 0.0], 'state'),
    ([0.0, 0.0, np.inf, 0.0], [1.0, 0.0], 'state'),
    ([0.0, 0.0, 1.0, 0.0], [np.nan, 0.0], 'goal'),
    ([0.0, 0.0, 1.0], [1.0, 0.0], 'state'),
])
def test_non_finite_input_brakes_without_nan(planner, state, goal, why):
    result = planner.solve(np.array(state), np.array(goal), [], 0.0)
    assert not result.ok and result.status.startswith('brake:') and why in result.status
    assert np.all(np.isfinite(result.force)) and np.all(np.isfinite(result.trajectory))
    assert result.trajectory.shape == (CONFIG.horizon + 1, 4)


# ------------------------------------------------------------------ config
def test_config_rejects_ill_posed_values():
    for bad in ({'horizon': 0}, {'dt': 0.0}, {'dt': -0.05}, {'u_max': -1.0},
                {'slack_cost': 'cubic'}, {'q_diag': [1.0, 1.0]}, {'max_ellipses': -1}):
        with pytest.raises(ValueError):
            replace(CONFIG, **bad).validate()
    with pytest.raises(ValueError):
        PlannerNodeConfig(control_rate_hz=0.0).validate()


def _differences(config: PlannerConfig) -> dict:
    """Return the fields (name -> value) in which ``config`` differs from ``PlannerConfig()``."""
    default = PlannerConfig()
    return {field.name: getattr(config, field.name) for field in fields(default)
            if getattr(config, field.name) != getattr(default, field.name)}


def test_the_defaults_are_planner_yaml_the_fast_profile():
    """A node started without a parameter file and ``PlannerConfig()`` run planner.yaml."""
    assert FAST == PlannerConfig()
    assert (FAST.position_cost, FAST.terminal_speed, FAST.guide, FAST.swept_collision) == (
        'distance', 0.0, True, True)
    assert FAST.q_diag == [10.0, 10.0, 0.0, 0.0] and FAST.p_diag == [0.01, 0.01]
    node_config = PlannerNodeConfig.from_yaml(REPO / 'config' / 'planner.yaml')
    assert node_config == PlannerNodeConfig()


def test_the_table_i_files_differ_from_the_default_only_in_their_costs_and_guide():
    """
    planner_table1.yaml = Table I costs + guide; planner_paper.yaml = Table I, no guide.

    Both also brake on a failed solve: their plans do not end at rest, so the rest of the last
    plan is no safe fallback past its end.
    """
    assert _differences(TABLE1) == {**TABLE_I_COSTS, 'failure_action': 'brake'}
    assert _differences(PAPER) == {**TABLE_I_COSTS, 'guide': False, 'failure_action': 'brake'}
    for profile in (TABLE1, FAST, PAPER):
        assert (profile.horizon, profile.psi, profile.u_max, profile.v_max, profile.mass) == (
            20, 0.15, 20.0, 20.0, 1.0)
    assert PAPER.terminal_speed > PAPER.v_max     # no terminal constraint
    for name in ('planner_table1.yaml', 'planner_paper.yaml'):
        assert PlannerNodeConfig.from_yaml(REPO / 'config' / name) == PlannerNodeConfig()


def test_the_scp_file_is_the_default_with_only_the_quicker_solver():
    """config/planner_scp.yaml (opt-in, issue 13) changes the solver fields and nothing else."""
    scp = PlannerConfig.from_yaml(REPO / 'config' / 'planner_scp.yaml')
    assert _differences(scp) == {
        'solver': 'scp', 'obstacle_slot_counts': [3, 6], 'horizon': 15, 'scp_step_tol': 0.01,
        'plan_step_schedule': [0.05] * 10 + [0.1] * 5}
    assert sum(scp.plan_step_schedule) == pytest.approx(FAST.horizon * FAST.dt)   # still 1 s
    assert PlannerNodeConfig.from_yaml(REPO / 'config' / 'planner_scp.yaml') == PlannerNodeConfig()


def test_the_fast_profile_plan_ends_at_rest():
    planner = MpcPlanner(FAST)
    result = planner.solve(np.array([0.0, 0.0, 8.0, -3.0]), np.array([10.0, 0.0]), [], 0.0)
    assert result.ok
    assert_allclose(result.trajectory[-1, 2:], 0.0, atol=1e-6)


def test_the_collision_constraint_is_the_common_quadratic_form():
    """Slot columns are (cx, cy, r1, r2, theta, ...): minor, major, angle of the major axis."""
    # the sampled constraint (Table I); the default's swept one: the next test
    planner = MpcPlanner(replace(CONFIG, swept_collision=False, max_ellipses=3))
    state = ca.SX.sym('x', 4)
    obs = ca.SX.sym('obs', N_SLOT, planner.n_slots)
    slack = ca.SX.sym('s', planner.n_slots)
    t = 0.3   # [s] ahead: the ellipse has moved and turned
    constraint = ca.Function('c', [state, obs, slack],
                             [planner._collision(state, obs, slack, t)])
    values = np.zeros((N_SLOT, planner.n_slots))
    values[2:4, :] = 1.0
    values[:, 0] = (1.0, 2.0, 0.4, 1.5, 0.3, 0.5, -0.2, 0.7, 1.0)
    got = np.asarray(constraint([0.2, 2.5, 9.0, -4.0], values,
                                np.zeros(planner.n_slots))).ravel()
    expected = ellipse_level(0.2, 2.5, 1.0 + 0.5 * t, 2.0 - 0.2 * t, 0.4, 1.5, 0.3 + 0.7 * t)
    assert got[0] == pytest.approx(expected, rel=1e-12)
    assert got[0] != pytest.approx(ellipse_level(0.2, 2.5, 1.0 + 0.5 * t, 2.0 - 0.2 * t, 1.5,
                                                 0.4, 0.3 + 0.7 * t))   # axes not swapped
    assert_allclose(got[1:], 2.0)                                        # unused slots


def test_the_swept_constraint_subtracts_a_quarter_of_the_squared_relative_step():
    """The level minus l^2 / 4, l = the step relative to the moving, turning ellipse."""
    planner = MpcPlanner(replace(CONFIG, swept_collision=True, max_ellipses=1))
    state, obs, slack = ca.SX.sym('x', 4), ca.SX.sym('obs', N_SLOT, 1), ca.SX.sym('s', 1)
    t = 0.3
    constraint = ca.Function('c', [state, obs, slack], [planner._collision(state, obs, slack, t)])
    px, py, vx, vy = 0.2, 2.5, 9.0, -4.0
    cx, cy, r1, r2, theta, ovx, ovy, omega = 1.0, 2.0, 0.4, 1.5, 0.3, 0.5, -0.2, 0.7
    got = float(constraint([px, py, vx, vy], [cx, cy, r1, r2, theta, ovx, ovy, omega, 1.0],
                           [0.0]))
    ccx, ccy, ctheta = cx + ovx * t, cy + ovy * t, theta + omega * t
    relative = np.array([vx - ovx + omega * (py - ccy), vy - ovy - omega * (px - ccx)]) * DT
    step_level = ellipse_level(relative[0], relative[1], 0.0, 0.0, r1, r2, ctheta)
    level = ellipse_level(px, py, ccx, ccy, r1, r2, ctheta)
    assert got == pytest.approx(level - 0.25 * step_level, rel=1e-12)


def _deepest_entry_between_samples(config: PlannerConfig) -> float:
    """
    Return how far [m] a fast plan's zero-order-hold path enters the enlarged disc (> 0: in).

    A 0.4 m disc 4 m ahead, 0.1 m off the line, the vehicle already at 15 m/s toward a goal
    12 m away: the plan passes the enlarged disc closely, and between samples (0.75 m apart)
    the path is checked every 1/20 step.
    """
    planner = MpcPlanner(config)
    obstacle = {'cx': 4.0, 'cy': 0.1, 'r1': 0.4, 'r2': 0.4, 'theta': 0.0, 'vx': 0.0,
                'vy': 0.0, 'omega': 0.0}
    result = planner.solve(np.array([0.0, 0.0, 15.0, 0.0]), np.array([12.0, 0.0]),
                           [as_track(obstacle, 0.0)], 0.0)
    assert result.ok and result.max_slack < 1e-6
    enlarged = 0.4 + config.vehicle_radius + config.safety_margin
    deepest = -np.inf
    for state, force in zip(result.trajectory[:-1], result.controls):
        for k in range(21):
            sub = simulate_point_mass(state, force, DT * k / 20)
            deepest = max(deepest, enlarged - float(np.hypot(sub[0] - 4.0, sub[1] - 0.1)))
    return deepest


def test_a_fast_plan_keeps_the_margin_between_samples_only_when_swept():
    """Sampled constraints let the path cut the disc between samples; swept ones do not."""
    sampled = replace(FAST, swept_collision=False, guide=False)
    assert _deepest_entry_between_samples(sampled) > 0.03     # measured 0.06 m
    assert _deepest_entry_between_samples(replace(sampled, swept_collision=True)) <= 0.0


# ------------------------------------------------------------------ far goals (issue 12)
@pytest.mark.parametrize('goal', [(1e4, 0.0), (1e9, 0.0), (1e9, 1e9), (-3e8, 1e9)])
def test_a_far_goal_is_approached_through_the_window(planner, goal):
    """A goal 1e4 / 1e9 m away: bounded solve time, finite force, heading to the goal."""
    goal = np.array(goal)
    direction = goal / np.hypot(*goal)
    # an ellipse 5 m ahead, just off the line to the goal: the guide runs
    ahead = 5.0 * direction + 0.3 * np.array([-direction[1], direction[0]])
    obstacle = {'cx': ahead[0], 'cy': ahead[1], 'r1': 0.5, 'r2': 0.8, 'theta': 0.0, 'vx': 0.0,
                'vy': 0.0, 'omega': 0.0}
    planner.reset()
    state = np.zeros(4)
    worst_ms = 0.0
    for step in range(40):                      # 2 s of closed loop
        result = planner.solve(state, goal, [as_track(obstacle, step * DT)], step * DT)
        worst_ms = max(worst_ms, result.solve_ms)
        assert result.ok and np.all(np.isfinite(result.force)), result.status
        assert np.max(np.abs(result.goal_used - state[:2])) <= 2.0 * CONFIG.guide_window
        state = simulate_point_mass(state, result.force, DT)
        assert clearance(state[:2], obstacle, (step + 1) * DT) > 0.0
    assert float(np.dot(state[:2], direction)) > 5.0     # it went toward the goal
    assert worst_ms < 1000.0, worst_ms                   # no multi-second gaps


def test_a_goal_inside_the_window_is_tracked_unchanged(planner):
    planner.reset()
    goal = np.array([CONFIG.guide_window, -3.0])         # on the window's edge
    result = planner.solve(np.zeros(4), goal, [], 0.0)
    assert result.ok and not result.guide_engaged
    assert_allclose(result.goal_used, goal)
    far = planner.solve(np.zeros(4), np.array([100.0, 0.0]), [], 0.0)
    assert_allclose(far.goal_used, [CONFIG.guide_window, 0.0])


def test_config_rejects_ill_posed_safety_values():
    for bad in ({'guide_window': 0.0}, {'guide_window': float('nan')}):
        with pytest.raises(ValueError, match='guide_window'):
            replace(CONFIG, **bad).validate()
    for bad in ({'max_input_ellipses': 0}, {'unknown_velocity_margin': -0.1},
                {'unknown_velocity_margin': float('nan')}, {'ellipses_timeout': 0.0},
                {'base_frame': ''}, {'frame_id': ''}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            PlannerNodeConfig(**bad).validate()
