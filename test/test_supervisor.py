"""The planner's safety decisions (ellipsoid_planner/supervisor.py): pure, no rclpy, no IPOPT."""
from dataclasses import dataclass, field
import math

from ellipsoid_common.ellipse import Ellipse
from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.supervisor import (BRAKE, decide, depth_inside, free_space_tracks,
                                          LatestInputs, PLAN, PlannerInputs, supervise, ZERO)
import numpy as np
from numpy.testing import assert_allclose
import pytest

CONFIG = PlannerConfig()
RULES = PlannerNodeConfig()          # odom_timeout 0.5 s, ellipses_timeout 0.3 s, wait
MOVING = np.array([0.0, 0.0, 1.0, -0.5])
GOAL = np.array([5.0, 0.0])
WALL = (Track(id=1, stamp=0.0, cx=2.0, cy=0.0, r1=0.2, r2=1.0, theta=math.pi / 2),)


def fresh(**changes) -> PlannerInputs:
    """Return fresh, complete planner inputs (the plan case) with some fields changed."""
    values = {'now': 10.0, 'state': MOVING, 'odom_age': 0.05, 'goal': GOAL, 'tracks': WALL,
              'ellipses_age': 0.05}
    values.update(changes)
    return PlannerInputs(**values)


@pytest.mark.parametrize('changes,action,reason', [
    ({}, PLAN, 'ok'),
    ({'state': None}, ZERO, 'no_odom'),
    ({'odom_age': 0.51}, ZERO, 'stale_odom'),
    ({'odom_age': 0.49}, PLAN, 'ok'),
    ({'goal': None}, BRAKE, 'no_goal'),
    ({'state': np.array([4.9, 0.05, 0.1, 0.1])}, BRAKE, 'goal_reached'),
    ({'state': np.array([4.9, 0.05, 1.0, 0.0])}, PLAN, 'ok'),       # at the goal, too fast
    ({'state': np.array([4.8, 0.0, 0.0, 0.0])}, PLAN, 'ok'),        # at rest, 0.2 m short
    ({'ellipses_age': None}, BRAKE, 'no_ellipses'),
    ({'ellipses_age': 0.31}, BRAKE, 'stale_ellipses'),       # perception silent: brake
    ({'ellipses_age': 0.29}, PLAN, 'ok'),
    ({'ellipses_age': 0.0, 'tracks': ()}, PLAN, 'ok'),             # empty message: free space
    # The rules apply in order: no odometry outranks a missing goal and missing ellipses.
    ({'state': None, 'goal': None, 'ellipses_age': None}, ZERO, 'no_odom'),
    ({'odom_age': 2.0, 'goal': None}, ZERO, 'stale_odom'),
    ({'goal': None, 'ellipses_age': None}, BRAKE, 'no_goal'),
])
def test_decisions_follow_the_rules_in_order(changes, action, reason):
    decision = decide(fresh(**changes), CONFIG, RULES)
    assert (decision.action, decision.reason) == (action, reason)


def test_without_wait_for_ellipses_it_plans_in_free_space_and_warns():
    rules = PlannerNodeConfig(wait_for_ellipses=False)
    decision = decide(fresh(ellipses_age=None, tracks=()), CONFIG, rules)
    assert (decision.action, decision.reason, decision.warn) == (PLAN, 'free_space', True)
    assert 'free space' in decision.message


def test_timeouts_come_from_the_rules():
    rules = PlannerNodeConfig(odom_timeout=2.0, ellipses_timeout=0.1)
    assert decide(fresh(odom_age=1.5), CONFIG, rules).reason == 'ok'
    assert decide(fresh(ellipses_age=0.2), CONFIG, rules).reason == 'stale_ellipses'
    assert '0.20 s' in decide(fresh(ellipses_age=0.2), CONFIG, rules).message


@dataclass
class FakeResult:
    """The fields of ``MpcResult`` the supervisor reads."""

    force: np.ndarray
    ok: bool = True
    status: str = 'ok'
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((1, 4)))
    controls: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass
class FakePlanner:
    """Records the solves; brakes with a recognisable force."""

    result: FakeResult = field(default_factory=lambda: FakeResult(np.array([3.0, -1.0])))
    config: PlannerConfig = field(default_factory=PlannerConfig)
    solves: list = field(default_factory=list)
    last_plan: object = None

    def brake_command(self, state):
        return -10.0 * np.asarray(state)[2:4]

    def solve(self, state, goal, tracks, t_now):
        self.solves.append((state, goal, tracks, t_now))
        return self.result


def test_zero_force_never_solves_nor_brakes():
    planner = FakePlanner()
    command = supervise(planner, fresh(odom_age=math.inf), RULES)
    assert_allclose(command.force, [0.0, 0.0])
    assert command.result is None and planner.solves == []


def test_a_brake_decision_brakes_without_solving():
    planner = FakePlanner()
    command = supervise(planner, fresh(ellipses_age=None), RULES)
    assert_allclose(command.force, [-10.0, 5.0])
    assert command.decision.reason == 'no_ellipses' and planner.solves == []


def test_a_plan_solves_with_the_inputs_and_sends_the_first_force():
    planner = FakePlanner()
    command = supervise(planner, fresh(), RULES)
    assert_allclose(command.force, [3.0, -1.0])
    assert command.result is planner.result and command.decision.reason == 'ok'
    state, goal, tracks, t_now = planner.solves[0]
    assert tracks == WALL and t_now == 10.0 and np.array_equal(goal, GOAL)


def test_a_failed_solve_without_a_previous_plan_is_reported_as_a_brake_with_its_status():
    planner = FakePlanner(FakeResult(np.array([-10.0, 5.0]), ok=False,
                                     status='brake: solver failed (Infeasible_Problem_Detected)'))
    command = supervise(planner, fresh(), RULES)
    assert (command.decision.action, command.decision.reason) == (BRAKE, 'solver_failed_brake')
    assert 'no previous plan' in command.decision.message
    assert 'Infeasible' in command.decision.message and command.decision.warn
    assert_allclose(command.force, [-10.0, 5.0])
    assert command.result is planner.result


def test_latest_inputs_give_ages_on_their_clock():
    latest = LatestInputs()
    first = latest.at(3.0)
    assert first.state is None and first.odom_age == math.inf and first.ellipses_age is None
    latest.set_odometry(MOVING, 2.0)
    latest.set_ellipses([], 2.5)
    latest.goal = GOAL
    now = latest.at(3.0)
    assert (now.odom_age, now.ellipses_age, now.tracks) == (1.0, 0.5, ())
    assert decide(now, CONFIG, RULES).reason == 'stale_odom'


def test_stale_ellipses_brake_without_solving_and_say_so():
    planner = FakePlanner()
    command = supervise(planner, fresh(ellipses_age=1.0), RULES)
    assert (command.decision.action, command.decision.reason) == (BRAKE, 'stale_ellipses')
    assert command.decision.warn and '1.00 s' in command.decision.message
    assert_allclose(command.force, [-10.0, 5.0])
    assert planner.solves == []


def test_planning_resumes_by_itself_when_ellipses_return():
    latest = LatestInputs()
    latest.goal = GOAL
    latest.set_ellipses(WALL, 0.0)
    reasons = []
    for now in (0.1, 0.2, 0.4, 0.6):          # perception goes silent after t = 0
        latest.set_odometry(MOVING, now)
        reasons.append(decide(latest.at(now), CONFIG, RULES).reason)
    latest.set_ellipses(WALL, 0.65)            # ... and speaks again
    latest.set_odometry(MOVING, 0.7)
    reasons.append(decide(latest.at(0.7), CONFIG, RULES).reason)
    assert reasons == ['ok', 'ok', 'stale_ellipses', 'stale_ellipses', 'ok']


# A laser's clusters across a gap: a 10 m x 3 m ellipse round the vehicle at MOVING (0, 0).
BRIDGE = Track(id=7, stamp=0.0, cx=1.0, cy=0.5, r1=1.5, r2=5.0, theta=0.0)
# A box's ellipse the vehicle has cut 0.2 m into (a close pass with collision slack).
GRAZED = Track(id=8, stamp=0.0, cx=0.0, cy=1.0, r1=1.2, r2=1.2, theta=0.0)


def test_depth_inside_is_the_distance_to_the_boundary_or_zero_outside():
    assert depth_inside(GRAZED, np.array([0.0, 0.0])) == pytest.approx(0.2, abs=0.01)
    assert depth_inside(BRIDGE, np.array([1.0, 0.5])) == pytest.approx(1.5, abs=0.01)
    assert depth_inside(BRIDGE, np.array([1.0, 2.5])) == 0.0
    assert depth_inside(WALL[0], MOVING[0:2]) == 0.0


def test_an_ellipse_with_the_vehicle_deep_inside_is_shrunk_to_it_never_dropped():
    planner = FakePlanner()
    command = supervise(planner, fresh(tracks=WALL + (BRIDGE, GRAZED)), RULES)
    assert command.decision.reason == 'ok' and command.bridged_ellipses == 1
    given = planner.solves[0][2]
    assert [t.id for t in given] == [1, 7, 8]          # every obstacle reaches the MPC
    assert given[0] == WALL[0] and given[2] == GRAZED  # the wall and the grazed box unchanged
    shrunk = given[1]
    assert (shrunk.cx, shrunk.cy, shrunk.theta) == (BRIDGE.cx, BRIDGE.cy, BRIDGE.theta)
    assert shrunk.r2 / shrunk.r1 == pytest.approx(BRIDGE.r2 / BRIDGE.r1)
    level = Ellipse(shrunk.cx, shrunk.cy, shrunk.r1, shrunk.r2, shrunk.theta).level(
        MOVING[None, 0:2])[0]
    assert level == pytest.approx(1.0, abs=1e-9)      # the vehicle on its boundary


def test_bridged_ellipse_depth_zero_keeps_every_ellipse():
    rules = PlannerNodeConfig(bridged_ellipse_depth=0.0)
    kept, dropped = free_space_tracks(WALL + (BRIDGE,), MOVING[0:2], 0.0)
    assert dropped == 0 and kept == WALL + (BRIDGE,)
    planner = FakePlanner()
    assert supervise(planner, fresh(tracks=(BRIDGE,)), rules).bridged_ellipses == 0
    assert planner.solves[0][2] == (BRIDGE,)
