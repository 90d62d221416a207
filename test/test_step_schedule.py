"""Plan-step schedules (plan_step_schedule): exact steps, the control grid, the shift, a loop."""
from dataclasses import replace

from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.ellipse_geometry import signed_distance
from ellipsoid_planner.mpc import MpcPlanner
from ellipsoid_planner.mpc_plan import shift_plan, shift_rows
from ellipsoid_planner.point_mass import discrete_matrices, simulate_point_mass
from ellipsoid_planner.step_schedule import sample_plan, schedule_errors, StepSchedule
import numpy as np
from numpy.testing import assert_allclose
import pytest

DT = 0.05   # [s] the control period
MASS = 1.5  # [kg] not 1, so a missing 1 / m shows
COARSE = [0.05] * 2 + [0.1] * 4 + [0.2] * 2     # 0.9 s in 8 steps (18 of dt)
RNG = np.random.default_rng(13)


def random_plan(schedule: StepSchedule) -> tuple[np.ndarray, np.ndarray]:
    """Return a plan that meets the schedule's dynamics: random forces rolled exactly."""
    forces = RNG.uniform(-20.0, 20.0, (len(schedule.steps), 2))
    states = [RNG.uniform(-2.0, 2.0, 4)]
    for k, force in enumerate(forces):
        a_d, b_d = schedule.matrices(k)
        states.append(a_d @ states[-1] + b_d @ force)
    return np.array(states), forces


def test_a_constant_force_over_one_long_step_equals_the_short_steps():
    """Exact zero-order hold: one 0.1 s step is two 0.05 s steps, one 0.2 s four."""
    a_1, b_1 = discrete_matrices(DT, MASS, 'exact')
    for periods in (2, 4):
        a_k, b_k = StepSchedule([periods * DT], DT, MASS).matrices(0)
        a_n, b_n = np.eye(4), np.zeros((4, 2))
        for _ in range(periods):
            a_n, b_n = a_1 @ a_n, a_1 @ b_n + b_1
        assert_allclose(a_k, a_n, atol=1e-12)
        assert_allclose(b_k, b_n, atol=1e-12)


def test_the_plan_on_the_control_grid_is_the_same_motion():
    """Each grid row is the dt roll of the grid forces, and every stage lies on the grid."""
    schedule = StepSchedule(COARSE, DT, MASS)
    states, forces = random_plan(schedule)
    grid_states, grid_forces = schedule.to_grid(states, forces)
    assert grid_states.shape == (19, 4) and grid_forces.shape == (18, 2)
    for k, force in enumerate(grid_forces):
        assert_allclose(grid_states[k + 1], simulate_point_mass(grid_states[k], force, DT, MASS),
                        atol=1e-9)
    rows = np.round(schedule.times / DT).astype(int)
    assert_allclose(grid_states[rows], states, atol=1e-9)
    assert_allclose(grid_forces[rows[:-1]], forces, atol=0.0)


def test_sampling_past_the_end_rolls_on_with_zero_force():
    schedule = StepSchedule(COARSE, DT, MASS)
    states, forces = random_plan(schedule)
    end = schedule.times[-1]
    sampled, held = sample_plan(schedule.times, states, forces, np.array([end, end + 0.3]),
                                MASS)
    assert_allclose(held, 0.0, atol=0.0)
    assert_allclose(sampled[1, 2:], states[-1, 2:], atol=1e-12)
    assert_allclose(sampled[1, :2], states[-1, :2] + 0.3 * states[-1, 2:], atol=1e-12)


def test_a_uniform_schedule_shifted_one_step_is_the_zero_force_shift():
    """The schedule's shift generalises mpc_plan.shift_plan and shift_rows."""
    schedule = StepSchedule([DT] * 6, DT, MASS)
    states, forces = random_plan(schedule)
    x, u, x_rows, u_rows = schedule.shifted(states, forces, DT)
    a_d, _ = discrete_matrices(DT, MASS, 'exact')
    x_ref, u_ref = shift_plan(states, forces, a_d)
    assert_allclose(x, x_ref, atol=1e-9)
    assert_allclose(u, u_ref, atol=0.0)
    assert_allclose(states[x_rows], shift_rows(states), atol=0.0)
    assert_allclose(forces[u_rows], shift_rows(forces), atol=0.0)


def test_a_shift_inside_a_long_step_lands_on_the_motion():
    """Half a 0.1 s step on: the new stages are the old motion at those times."""
    schedule = StepSchedule([0.1] * 5, DT, MASS)
    states, forces = random_plan(schedule)
    x, u, _, _ = schedule.shifted(states, forces, DT)
    grid_states, grid_forces = schedule.to_grid(states, forces)
    assert_allclose(x[:-1], grid_states[1::2], atol=1e-9)
    assert_allclose(u, grid_forces[1::2], atol=0.0)


@pytest.mark.parametrize('schedule, horizon, method, why', [
    ([0.1] * 10, 20, 'exact', 'steps, horizon is'),
    ([0.05, 0.075], 2, 'exact', 'whole number'),
    ([0.05, 0.0], 2, 'exact', 'whole number'),
    ([0.1] * 3, 3, 'euler', "'exact'")])
def test_a_schedule_that_is_not_whole_control_periods_is_rejected(schedule, horizon, method,
                                                                  why):
    errors = schedule_errors(schedule, horizon, DT, method)
    assert errors and any(why in error for error in errors)
    config = replace(PlannerConfig(), plan_step_schedule=schedule, horizon=horizon,
                     discretisation=method)
    with pytest.raises(ValueError, match='plan_step_schedule'):
        config.validate()
    assert schedule_errors([], 20, DT, 'exact') == []


WALL = Track(id=1, stamp=0.0, cx=2.5, cy=0.05, r1=0.3, r2=0.6, theta=0.4)


def drive(config: PlannerConfig, steps: int) -> tuple[np.ndarray, list, float]:
    """Run the planner's loop (the force held dt); return states, results, min clearance [m]."""
    planner = MpcPlanner(config)
    state, goal = np.zeros(4), np.array([5.0, 0.0])
    states, results, closest = [state], [], np.inf
    for step in range(steps):
        result = planner.solve(state, goal, [WALL], step * DT)
        results.append(result)
        for k in range(1, 11):
            sub = simulate_point_mass(state, result.force, DT * k / 10)
            closest = min(closest, float(signed_distance(
                sub[None, :2], WALL.cx, WALL.cy, WALL.r1, WALL.r2, WALL.theta)[0]))
        state = simulate_point_mass(state, result.force, DT)
        states.append(state)
    return np.array(states), results, closest - config.vehicle_radius


@pytest.mark.parametrize('solver', [{'solver': 'ipopt'},
                                    {'solver': 'scp', 'obstacle_slot_counts': [3, 6]}])
def test_a_coarse_plan_is_feasible_and_reaches_round_an_ellipse(solver):
    """10 steps of 0.1 s: plans on the dt grid meet the dynamics, end at rest, keep clear."""
    config = replace(PlannerConfig(), plan_step_schedule=[0.1] * 10, horizon=10, **solver)
    states, results, closest = drive(config, 70)
    assert all(result.ok for result in results)
    for result in results:
        assert result.trajectory.shape == (21, 4) and result.controls.shape == (20, 2)
        rolled = [simulate_point_mass(x, f, DT) for x, f in
                  zip(result.trajectory[:-1], result.controls)]
        assert_allclose(result.trajectory[1:], rolled, atol=1e-4)
        assert np.all(np.abs(result.controls) <= config.u_max + 1e-6)
        assert np.max(np.abs(result.trajectory[-1, 2:])) <= 1e-3     # the terminal set
    assert closest >= 0.5 * config.safety_margin                   # margin 0.1 m
    assert np.hypot(*(states[-1, :2] - [5.0, 0.0])) < config.goal_tolerance


def test_an_explicit_uniform_schedule_plans_as_the_default():
    """[dt] * horizon through the schedule's code is the default MPC, force by force."""
    default, _, _ = drive(replace(PlannerConfig(), horizon=10), 25)
    explicit, _, _ = drive(replace(PlannerConfig(), horizon=10,
                                   plan_step_schedule=[DT] * 10), 25)
    assert_allclose(explicit, default, atol=1e-4)


def test_after_a_failure_the_followed_plan_is_the_start_guess_at_the_stages():
    """The rest of the last plan (on the dt grid) is sampled at the schedule's stage times."""
    config = replace(PlannerConfig(), plan_step_schedule=[0.1] * 10, horizon=10, guide=False)
    planner = MpcPlanner(config)
    result = planner.solve(np.zeros(4), np.array([5.0, 0.0]), [WALL], 0.0)
    assert result.ok
    plan = planner.last_plan
    guess = planner._plan_guess(plan.trajectory[3], 3 * DT)          # 3 control periods on
    x = guess['x0'][:44].reshape(11, 4)
    u = guess['x0'][44:].reshape(10, 2)
    assert_allclose(x[1:5], plan.trajectory[5:13:2], atol=1e-9)      # t = 0.25, 0.35, ...
    assert_allclose(u[:4], plan.controls[3:11:2], atol=0.0)
    assert_allclose(x[-1, 2:], 0.0, atol=1e-3)                       # past the end: at rest
    assert planner._plan_guess(plan.trajectory[0], 1.5) is None      # the plan has run out
