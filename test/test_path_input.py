"""
A global path in (issue 14): the supervisor follows it, the guard checks it, the loop uses it.

Pure tests (no rclpy) plus one deterministic closed-loop episode round a box.
"""
import math

from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.input_guard import COUNTERS, InputGuard
from ellipsoid_planner.reference_path import ReferencePath
from ellipsoid_planner.supervisor import BRAKE, decide, LatestInputs, supervise
from ellipsoid_tools.closed_loop import run_episode
import numpy as np
from numpy.testing import assert_allclose
import pytest
from test_supervisor import FakePlanner, fresh, GOAL, MOVING

CONFIG = PlannerConfig()              # path_lookahead 2 m
RULES = PlannerNodeConfig()           # path_timeout 30 s
L_PATH = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0]])


def test_the_new_fields_have_their_defaults():
    assert CONFIG.path_lookahead == 2.0
    assert (RULES.path_topic_in, RULES.path_timeout) == ('/plan', 30.0)


def test_with_a_path_the_mpc_is_solved_toward_the_carrot():
    planner = FakePlanner()
    command = supervise(planner, fresh(goal=None, path=ReferencePath(L_PATH)), RULES)
    assert command.decision.reason == 'ok'
    assert_allclose(planner.solves[0][1], [2.0, 0.0])      # MOVING is at the origin
    state = np.array([3.5, 0.0, 1.0, 0.0])
    path = ReferencePath(L_PATH)
    supervise(planner, fresh(state=state, goal=None, path=path), RULES)
    supervise(planner, fresh(state=state, goal=None, path=path), RULES)
    assert_allclose(planner.solves[-1][1], [4.0, 1.5])     # round the corner
    assert path.progress == pytest.approx(3.5)


def test_a_path_outranks_the_goal_of_the_same_inputs():
    planner = FakePlanner()
    supervise(planner, fresh(goal=GOAL, path=ReferencePath(L_PATH)), RULES)
    assert_allclose(planner.solves[0][1], [2.0, 0.0])


def test_the_goal_of_a_path_is_its_end_once_the_carrot_is_there():
    at_end = np.array([4.0, 3.95, 0.0, 0.0])
    path = ReferencePath(L_PATH)
    # Never followed: the vehicle is at the end's place, but the carrot has not got there.
    assert decide(fresh(state=at_end, goal=None, path=path), CONFIG, RULES).reason == 'ok'
    for position in ([2.0, 0.0], [4.0, 0.0], [4.0, 2.0], [4.0, 3.95]):
        path.follow(np.array(position), CONFIG.path_lookahead)
    assert path.at_end
    decision = decide(fresh(state=at_end, goal=None, path=path), CONFIG, RULES)
    assert (decision.action, decision.reason) == (BRAKE, 'goal_reached')


def test_a_loop_back_to_the_start_is_not_reached_at_the_start():
    loop = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 0.0]])
    planner = FakePlanner()
    command = supervise(planner, fresh(state=np.zeros(4), goal=None,
                                       path=ReferencePath(loop)), RULES)
    assert command.decision.reason == 'ok'


@pytest.mark.parametrize('timeout,age,reason', [
    (30.0, 29.0, 'ok'), (30.0, 31.0, 'stale_path'), (0.0, 1e6, 'ok')])   # 0 = never stale
def test_a_stale_path_brakes(timeout, age, reason):
    rules = PlannerNodeConfig(path_timeout=timeout)
    inputs = fresh(goal=None, path=ReferencePath(L_PATH), path_age=age)
    decision = decide(inputs, CONFIG, rules)
    assert decision.reason == reason
    if reason == 'stale_path':
        assert decision.action == BRAKE and decision.warn and '31.0 s' in decision.message
        planner = FakePlanner()
        assert supervise(planner, inputs, rules).result is None and planner.solves == []


def test_the_newer_of_a_path_and_a_goal_wins():
    latest = LatestInputs()
    latest.set_odometry(MOVING, 1.0)
    latest.set_ellipses([], 1.0)
    latest.set_goal(GOAL)
    latest.set_path(L_PATH, 1.0)
    inputs = latest.at(1.5)
    assert inputs.goal is None and inputs.path.length == pytest.approx(8.0)
    assert inputs.path_age == pytest.approx(0.5)
    latest.set_goal(GOAL)                          # a newer goal replaces the path
    inputs = latest.at(1.5)
    assert inputs.path is None and np.array_equal(inputs.goal, GOAL)
    latest.set_path(L_PATH, 1.2)
    latest.set_path(np.zeros((0, 2)), 1.3)         # an empty path clears path and goal
    inputs = latest.at(1.5)
    assert inputs.path is None and inputs.goal is None
    decision = decide(inputs, CONFIG, RULES)
    assert (decision.action, decision.reason) == (BRAKE, 'no_goal')


def test_a_new_path_starts_from_its_beginning():
    latest = LatestInputs()
    latest.set_path(L_PATH, 0.0)
    first = latest.path
    first.follow(np.array([2.0, 0.0]), 2.0)
    latest.set_path(L_PATH, 1.0)
    assert latest.path is not first and latest.path.progress == 0.0


@pytest.fixture
def guard():
    return InputGuard(PlannerNodeConfig(), clock=lambda: 0.0)


def test_the_guard_accepts_a_path_in_the_fixed_frame(guard):
    verdict = guard.path('odom', L_PATH)
    assert_allclose(verdict.value, L_PATH)
    assert 'new path: 3 poses' in verdict.logs[0].text and not verdict.logs[0].warn
    assert guard.path('odom', L_PATH).logs == ()           # 'new path' lines are throttled


def test_the_guard_refuses_a_path_in_another_frame(guard):
    verdict = guard.path('map', L_PATH)
    assert verdict.value is None and guard.counters['rejected_path_frame'] == 1
    assert "'map' is not 'odom'" in verdict.logs[0].text and verdict.logs[0].warn


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_the_guard_refuses_a_path_with_a_non_finite_pose(guard, bad):
    points = L_PATH.copy()
    points[1, 1] = bad
    verdict = guard.path('odom', points)
    assert verdict.value is None and guard.counters['rejected_path'] == 1
    assert '1 of 3 poses not finite' in verdict.logs[0].text


def test_the_guard_passes_an_empty_path_on_to_clear_it(guard):
    verdict = guard.path('odom', np.zeros((0, 2)))
    assert verdict.value.shape == (0, 2) and 'cleared' in verdict.logs[0].text


def test_path_counters_are_on_the_diagnostics(guard):
    guard.period('stale_path', 'stale', True, 5.0)
    values = guard.diagnostics()
    assert values['stale_path'] == 1
    for name in ('rejected_path_frame', 'rejected_path', 'stale_path'):
        assert name in COUNTERS and name in values


def _box_scenario():
    from sim_world.scenario import ObstacleSpec, Scenario
    box = ObstacleSpec(id=1, kind='box', params={'length': 1.0, 'width': 1.0}, x=1.5, y=1.2,
                       n_points=120)
    return Scenario(name='l-path', obstacles=[box], start=(0.0, 0.0), goal=(3.0, 2.5),
                    time_limit_s=10.0, goal_tolerance_m=0.3, vehicle_radius_m=0.2,
                    expected_ellipses=1, optimal_clusters=1)


def test_the_closed_loop_follows_an_l_shaped_path_round_a_box_to_its_end():
    """The straight line to the goal crosses the box; the path goes below and right of it."""
    path = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.5]])
    result = run_episode(_box_scenario(), path=path, deterministic=True,
                         measure_velocity=False)
    assert result.status == 'reached', result.summary()
    assert result.min_clearance_m > 0.0
    reference = ReferencePath(path)
    positions = result.trajectory[:, 1:3]
    deviation = [np.hypot(*(reference.point_at(reference.nearest(p, 0.0, 100.0)) - p))
                 for p in positions]
    assert max(deviation) < 0.75        # along the path; the corner is cut by < 0.6 m
    assert np.hypot(*(positions[-1] - path[-1])) <= 0.3 + 1e-9
