"""
A failed solve follows the rest of the last plan, or brakes when there is none to follow.

The policy is :func:`ellipsoid_planner.supervisor.failed_solve` (``failure_action``), shared by
the node, replay and the closed loop. A fake planner with a hand-made straight plan checks each
rule; the real MPC checks that a genuine failure right after a good solve keeps the plan.
"""
from dataclasses import replace
import math
from pathlib import Path

from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.input_guard import InputGuard
from ellipsoid_planner.mpc import LastPlan, MpcPlanner
from ellipsoid_planner.point_mass import simulate_point_mass
from ellipsoid_planner.reference_path import ReferencePath
from ellipsoid_planner.supervisor import (BRAKE, FOLLOW, open_loop_drift, PlannerInputs,
                                          supervise)
import numpy as np
from numpy.testing import assert_allclose
import pytest
from test_supervisor import FakePlanner, FakeResult

REPO = Path(__file__).resolve().parent.parent
RULES = PlannerNodeConfig()
CONFIG = PlannerConfig(failure_action='follow_last_plan')
DT, STEPS = CONFIG.dt, CONFIG.horizon
T_SOLVED = 10.0            # [s]
GOAL = np.array([5.0, 0.0])
BRAKE_FORCE = np.array([-99.0, 0.0])   # recognisable: no plan force is this


def straight_plan() -> LastPlan:
    """Return a plan that decelerates from 10 m/s to rest along x in the horizon."""
    controls = np.tile([-10.0 / (STEPS * DT), 0.0], (STEPS, 1))   # [N], mass 1 kg
    controls[:, 1] = np.linspace(0.0, 1.0, STEPS)                 # each step's force differs
    trajectory = [np.array([0.0, 0.0, 10.0, 0.0])]
    for force in controls:
        trajectory.append(simulate_point_mass(trajectory[-1], force, DT))
    return LastPlan(T_SOLVED, GOAL.copy(), np.array(trajectory), controls, DT)


def failing(plan: LastPlan | None, config: PlannerConfig = CONFIG) -> FakePlanner:
    """Return a fake planner whose solve fails (the brake result) with ``plan`` kept."""
    result = FakeResult(BRAKE_FORCE.copy(), ok=False, status='brake: solver failed (injected)')
    return FakePlanner(result, config, last_plan=plan)


def inputs_at(step: float, plan: LastPlan, **changes) -> PlannerInputs:
    """Return the inputs ``step`` periods after the solve, the vehicle on the plan."""
    values = {'now': T_SOLVED + step * DT, 'state': plan.trajectory[int(step)], 'odom_age': 0.0,
              'goal': GOAL, 'ellipses_age': 0.0}
    values.update(changes)
    return PlannerInputs(**values)


@pytest.mark.parametrize('step', [1, 2, 7, STEPS - 1])
def test_a_failed_solve_follows_the_plans_force_of_the_present_step(step):
    plan = straight_plan()
    command = supervise(failing(plan), inputs_at(step, plan), RULES)
    assert (command.decision.action, command.decision.reason) == (
        FOLLOW, 'solver_failed_following_plan')
    assert_allclose(command.force, plan.controls[step])
    assert_allclose(command.result.force, plan.controls[step])       # what the node publishes
    assert_allclose(command.result.trajectory, plan.trajectory[step:])
    assert not command.result.ok and 'injected' in command.decision.message


def test_the_step_is_the_time_since_the_solve_rounded_to_periods():
    plan = straight_plan()
    state = plan.trajectory[3]
    command = supervise(failing(plan), inputs_at(3, plan, now=T_SOLVED + 3.4 * DT,
                                                 state=state), RULES)
    assert_allclose(command.force, plan.controls[3])


def test_once_the_plan_has_run_out_it_brakes():
    plan = straight_plan()
    command = supervise(failing(plan), inputs_at(STEPS, plan), RULES)
    assert (command.decision.action, command.decision.reason) == (BRAKE, 'solver_failed_brake')
    assert_allclose(command.force, BRAKE_FORCE)
    assert 'run out' in command.decision.message


def test_a_plan_from_the_future_is_not_followed():
    plan = straight_plan()
    command = supervise(failing(plan), inputs_at(0, plan, now=T_SOLVED - 1.0), RULES)
    assert command.decision.reason == 'solver_failed_brake'


@pytest.mark.parametrize('slack,follows', [(0.0, True), (0.05, True), (0.5, False),
                                           (math.nan, False)])
def test_a_plan_that_cut_into_an_ellipse_is_not_followed(slack, follows):
    plan = replace(straight_plan(), max_slack=slack)
    command = supervise(failing(plan), inputs_at(2, plan), RULES)
    assert (command.decision.action == FOLLOW) == follows
    if not follows:
        assert 'slack' in command.decision.message


def test_a_non_finite_time_brakes_instead_of_raising():
    plan = straight_plan()
    command = supervise(failing(plan), inputs_at(2, plan, now=math.nan), RULES)
    assert command.decision.reason == 'solver_failed_brake'
    assert_allclose(command.force, BRAKE_FORCE)


def test_without_a_previous_plan_it_brakes():
    plan = straight_plan()
    command = supervise(failing(None), inputs_at(1, plan), RULES)
    assert command.decision.reason == 'solver_failed_brake'
    assert_allclose(command.force, BRAKE_FORCE)
    assert 'no previous plan' in command.decision.message


@pytest.mark.parametrize('offset,follows', [
    ([0.05, 0.0, 0.0, 0.0], True),     # 5 cm off: within 0.1 m
    ([0.15, 0.0, 0.0, 0.0], False),    # 15 cm off now
    ([0.0, 0.0, 0.0, 0.2], False),     # on it now, 0.2 m/s off: 0.18 m off at the end
    ([0.0, 0.0, 0.0, 0.05], True),     # 0.05 m/s off: 0.045 m at the end
])
def test_a_vehicle_that_has_drifted_off_the_plan_brakes(offset, follows):
    plan = straight_plan()
    state = plan.trajectory[2] + np.array(offset)
    command = supervise(failing(plan), inputs_at(2, plan, state=state), RULES)
    assert (command.decision.reason == 'solver_failed_following_plan') is follows
    if not follows:
        assert 'off the last plan' in command.decision.message


def test_open_loop_drift_is_the_largest_gap_over_the_time_left():
    planned = np.array([0.0, 0.0, 1.0, 0.0])
    assert open_loop_drift(planned + [0.1, 0, 0, 0], planned, 1.0) == pytest.approx(0.1)
    assert open_loop_drift(planned + [0, 0, 0.3, 0], planned, 0.5) == pytest.approx(0.15)
    # the velocity error brings the vehicle back: the gap is largest now
    assert open_loop_drift(planned + [0.1, 0, -0.1, 0], planned, 0.5) == pytest.approx(0.1)


def test_a_plan_for_another_goal_is_not_followed():
    plan = straight_plan()
    command = supervise(failing(plan), inputs_at(1, plan, goal=GOAL + [0.0, 1.0]), RULES)
    assert command.decision.reason == 'solver_failed_brake'
    assert 'another goal' in command.decision.message


def test_with_a_path_the_plan_is_followed_when_its_goal_lies_on_the_path():
    plan = straight_plan()
    on_path = ReferencePath(np.array([[0.0, 0.0], [8.0, 0.0]]))      # GOAL lies on it
    off_path = ReferencePath(np.array([[0.0, 0.0], [0.0, 8.0]]))
    reasons = [supervise(failing(plan), inputs_at(1, plan, goal=None, path=path),
                         RULES).decision.reason for path in (on_path, off_path)]
    assert reasons == ['solver_failed_following_plan', 'solver_failed_brake']


def test_failure_action_brake_always_brakes():
    plan = straight_plan()
    config = replace(CONFIG, failure_action='brake')
    command = supervise(failing(plan, config), inputs_at(1, plan), RULES)
    assert command.decision.reason == 'solver_failed_brake'
    assert_allclose(command.force, BRAKE_FORCE)


def test_both_outcomes_are_counted_and_logged_once_per_throttle_period():
    guard = InputGuard(RULES)
    logs = [guard.period('solver_failed_following_plan', 'MPC failed: following', True, 2.0)
            for _ in range(5)]
    guard.period('solver_failed_brake', 'MPC failed: braking', True, 2.0)
    values = guard.diagnostics()
    assert (values['solver_failed_following_plan'], values['solver_failed_brake']) == (5, 1)
    assert sum(len(lines) for lines in logs) == 1 and values['decision'] == 'solver_failed_brake'


# ------------------------------------------------------------------ the real MPC
def test_a_real_failure_right_after_a_good_solve_follows_that_plan():
    """Hard constraints (no slack) make the solve fail once an ellipse appears on the vehicle."""
    config = replace(PlannerConfig.from_yaml(REPO / 'config' / 'planner.yaml'),
                     max_cpu_time=1e3, allow_slack=False)
    planner = MpcPlanner(config)
    state, goal = np.array([0.0, 0.0, 3.0, 0.0]), np.array([8.0, 0.0])
    aside = (Track(id=1, stamp=0.0, cx=4.0, cy=3.0, r1=0.5, r2=1.0, theta=0.0),)
    good = supervise(planner, PlannerInputs(0.0, state, 0.0, goal, aside, 0.0), RULES)
    assert good.result.ok and good.decision.reason == 'ok'
    plan = planner.last_plan
    now = plan.dt
    here = plan.trajectory[1]
    on_vehicle = Track(id=2, stamp=now, cx=here[0], cy=here[1], r1=0.5, r2=0.5, theta=0.0)
    failed = supervise(planner, PlannerInputs(now, here, 0.0, goal, aside + (on_vehicle,), 0.0),
                       RULES)
    assert not failed.result.ok and 'solver failed' in failed.result.status
    assert failed.decision.reason == 'solver_failed_following_plan'
    assert planner.last_plan is plan                   # a failure keeps the plan
    assert_allclose(failed.force, plan.controls[1])
    brake = planner.brake_command(here)
    assert np.hypot(*(failed.force - brake)) > 1.0     # not the brake (3 m/s: -20 N along x)


def test_reset_forgets_the_last_plan():
    planner = MpcPlanner(replace(PlannerConfig(), max_cpu_time=1e3))
    assert planner.solve(np.zeros(4), np.array([1.0, 0.0]), (), 0.0).ok
    assert planner.last_plan is not None and math.isclose(planner.last_plan.t_solved, 0.0)
    planner.reset()
    assert planner.last_plan is None


@pytest.mark.parametrize('action', ['follow_last_plan', 'brake'])
def test_after_a_failure_the_next_solve_starts_from_the_rest_of_the_followed_plan(action):
    """Following, the rest of the plan is the cold start (a detour guess at speed misled it)."""
    config = replace(PlannerConfig.from_yaml(REPO / 'config' / 'planner.yaml'),
                     max_cpu_time=1e3, failure_action=action)
    planner = MpcPlanner(config)
    goal = np.array([8.0, 0.0])
    assert planner.solve(np.array([0.0, 0.0, 3.0, 0.0]), goal, (), 0.0).ok
    plan = planner.last_plan
    planner._previous = None                       # what a failed solve leaves
    here = plan.trajectory[3]
    guess = planner._plan_guess(here, 3 * plan.dt)
    if action == 'brake':
        assert guess is None
        return
    states = guess['x0'][:4 * (STEPS + 1)].reshape(STEPS + 1, 4)
    assert_allclose(states[:STEPS - 2], plan.trajectory[3:])
    assert_allclose(states[STEPS - 2:], np.repeat(plan.trajectory[-1:], 3, 0))
    assert planner._plan_guess(here, STEPS * plan.dt) is None        # run out
    result = planner.solve(here, goal, (), 3 * plan.dt)
    assert result.ok and result.max_slack < 1e-6
