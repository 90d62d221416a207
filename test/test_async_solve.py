"""
``solve_mode: async`` without ROS: a fake planner whose solve blocks until the test lets it go.

Every tick must give a command at once while a solve runs, follow the newest plan's steps in
time, and fall back to the supervisor's follow / brake rules; rules that need no solve (stale
odometry, stale ellipses) act at once. No timing: the solves are gated by events.
"""
import dataclasses
import threading

from ellipsoid_planner.async_solve import AsyncSolver, lead_steps, predict_ahead, tick_solver
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.mpc_plan import LastPlan, MpcResult
from ellipsoid_planner.point_mass import brake_command, simulate_point_mass
from ellipsoid_planner.supervisor import PlannerInputs
import numpy as np
import pytest

GOAL = np.array([10.0, 0.0])
RULES = PlannerNodeConfig()
WAIT_S = 10.0    # [s] a safety net for a broken gate, never reached when the code works


class GatedPlanner:
    """A planner whose ``solve`` waits for ``release()``; its step i pushes (1 + i) N along x."""

    def __init__(self, config: PlannerConfig | None = None):
        self.config = config or PlannerConfig()
        self.last_plan = None
        self.fail_next = False
        self.raise_next = False
        self.calls: list[float] = []          # t_now of each solve
        self.states: list[np.ndarray] = []    # the state of each solve
        self.running = 0                      # solves inside solve() now (one thread at a time)
        self.max_running = 0
        self._gate = threading.Semaphore(0)

    def release(self) -> None:
        """Let one (running or next) solve finish."""
        self._gate.release()

    def solve(self, state, goal, tracks, t_now):
        self.running += 1
        self.max_running = max(self.max_running, self.running)
        self.calls.append(t_now)
        self.states.append(np.array(state))
        assert self._gate.acquire(timeout=WAIT_S)
        self.running -= 1
        if self.raise_next:
            raise RuntimeError('solver exploded')
        cfg = self.config
        steps = cfg.horizon
        if self.fail_next:
            return MpcResult(brake_command(state, cfg.dt, cfg.mass, cfg.u_max),
                             np.tile(state, (steps + 1, 1)), 'brake: cpu cap', False, 40.0)
        controls = np.column_stack([1.0 + np.arange(steps, dtype=float), np.zeros(steps)])
        trajectory = [np.asarray(state, dtype=float)]
        for force in controls:
            trajectory.append(simulate_point_mass(trajectory[-1], force, cfg.dt, cfg.mass))
        self.last_plan = LastPlan(t_now, np.asarray(goal, dtype=float), np.array(trajectory),
                                  controls, cfg.dt)
        return MpcResult(controls[0], self.last_plan.trajectory, 'ok', True, 30.0,
                         controls=controls)


def inputs_at(now, state=(0.0, 0.0, 0.0, 0.0), odom_age=0.0, ellipses_age=0.0):
    """Return the inputs of one tick: odometry and ellipses fresh unless told, goal ahead."""
    return PlannerInputs(now, np.array(state, dtype=float), odom_age, GOAL, (), ellipses_age)


def tick(solver, inputs):
    """Run one tick as the node does: the command, then the next solve under its force."""
    command, finished = solver.step(inputs, RULES)
    solver.plan_next(command.force)
    return command, finished


def solved(solver, planner):
    """Let the running solve finish and wait until its thread is done."""
    planner.release()
    solver.wait(WAIT_S)
    assert not solver.busy


def first_plan(solver, planner):
    """Solve the first plan (for t = dt, one tick ahead) and start following it at t = dt."""
    dt = planner.config.dt
    tick(solver, inputs_at(0.0))
    solved(solver, planner)
    plan = planner.last_plan
    command, finished = tick(solver, inputs_at(dt))
    assert finished.ok and command.decision.reason == 'ok'
    return plan, command


@pytest.fixture
def setup():
    planner = GatedPlanner()
    return planner, AsyncSolver(planner)


def test_lead_is_the_90th_percentile_of_the_return_ticks_and_at_least_one():
    assert lead_steps([]) == 1
    assert lead_steps([0, 0]) == 1
    assert lead_steps([1] * 18 + [3, 3]) == 3
    assert lead_steps([1] * 19 + [4]) == 1


def test_predict_ahead_holds_each_force_for_one_step():
    state = np.array([0.0, 0.0, 1.0, 0.0])
    forces = [np.array([2.0, 0.0]), np.array([0.0, -2.0])]
    expected = simulate_point_mass(simulate_point_mass(state, forces[0], 0.05, 2.0),
                                   forces[1], 0.05, 2.0)
    np.testing.assert_allclose(predict_ahead(state, forces, 0.05, 2.0), expected)


def test_every_tick_commands_while_the_first_solve_runs(setup):
    planner, solver = setup
    dt = planner.config.dt
    reasons = []
    for k in range(6):
        command, finished = tick(solver, inputs_at(k * dt))
        reasons.append(command.decision.reason)
        assert finished is None
        np.testing.assert_allclose(command.force, [0.0, 0.0], atol=1e-9)   # brake at rest
    assert reasons == ['waiting_for_plan'] * 6
    assert planner.calls == [pytest.approx(dt)]      # one solve, planned one tick ahead
    solved(solver, planner)


def test_ticks_follow_the_newest_plan_in_time_while_the_next_solves(setup):
    planner, solver = setup
    dt = planner.config.dt
    plan1, command = first_plan(solver, planner)
    assert command.force[0] == pytest.approx(1.0)                     # plan 1, step 0
    # solve 2 started at tick 1 for t = 2 dt from the state after step 0 of plan 1
    assert planner.calls[-1] == pytest.approx(2 * dt)
    np.testing.assert_allclose(planner.states[-1], plan1.trajectory[1], atol=1e-12)
    forces, reasons = [], []
    for k in range(2, 6):                   # solve 2 stays blocked: plan 1 goes on in time
        command, finished = tick(solver, inputs_at(k * dt, plan1.trajectory[k - 1]))
        assert finished is None
        forces.append(command.force[0])
        reasons.append(command.decision.reason)
        assert command.result.trajectory.shape[0] == planner.config.horizon + 2 - k
    np.testing.assert_allclose(forces, [2.0, 3.0, 4.0, 5.0])          # step k - 1 of plan 1
    assert set(reasons) == {'ok'} and planner.max_running == 1
    solved(solver, planner)                  # plan 2 (for 2 dt) comes back at tick 6: 5 ticks
    plan2 = planner.last_plan
    command, finished = tick(solver, inputs_at(6 * dt, plan2.trajectory[4]))
    assert finished.ok and command.force[0] == pytest.approx(5.0)      # plan 2, step 4
    # the lead grew to 5 ticks: solve 3 is for 11 dt, from plan 2's state there
    assert solver.lead == 5 and planner.calls[-1] == pytest.approx(11 * dt)
    np.testing.assert_allclose(planner.states[-1], plan2.trajectory[9], atol=1e-9)
    solved(solver, planner)                  # plan 3 is back early: it waits for 11 dt
    command, finished = tick(solver, inputs_at(7 * dt, plan2.trajectory[5]))
    assert finished.ok and command.force[0] == pytest.approx(6.0)      # still plan 2
    assert len(planner.calls) == 3           # no solve while a plan waits to start
    plan3 = planner.last_plan
    command, _ = tick(solver, inputs_at(11 * dt, plan3.trajectory[0]))
    assert command.force[0] == pytest.approx(1.0)                      # plan 3, step 0
    assert len(planner.calls) == 4
    solved(solver, planner)


def test_a_failed_solve_follows_the_last_plan_then_brakes_when_the_vehicle_left_it(setup):
    planner, solver = setup
    dt = planner.config.dt
    plan1, _ = first_plan(solver, planner)    # solve 2 started at tick 1: it fails
    planner.fail_next = True
    solved(solver, planner)
    command, finished = tick(solver, inputs_at(2 * dt, plan1.trajectory[1]))
    assert not finished.ok
    assert command.decision.reason == 'solver_failed_following_plan'
    assert command.force[0] == pytest.approx(2.0)                     # plan 1, step 1
    assert len(planner.calls) == 3            # a new solve at once
    off = plan1.trajectory[2] + np.array([0.5, 0.0, 0.0, 0.0])
    command, _ = tick(solver, inputs_at(3 * dt, off))
    assert command.decision.reason == 'solver_failed_brake'
    assert command.result is None
    solved(solver, planner)


def test_failure_action_brake_brakes_after_a_failed_solve():
    planner = GatedPlanner(dataclasses.replace(PlannerConfig(), failure_action='brake'))
    solver = AsyncSolver(planner)
    dt = planner.config.dt
    plan1, _ = first_plan(solver, planner)
    planner.fail_next = True
    solved(solver, planner)
    state = plan1.trajectory[1]
    command, _ = tick(solver, inputs_at(2 * dt, state))
    assert command.decision.reason == 'solver_failed_brake'
    np.testing.assert_allclose(command.force, brake_command(state, dt, planner.config.mass,
                                                            planner.config.u_max))
    solved(solver, planner)


def test_a_plan_that_ran_out_is_not_followed(setup):
    planner, solver = setup
    dt = planner.config.dt
    tick(solver, inputs_at(0.0))
    solved(solver, planner)
    plan = planner.last_plan
    late = (planner.config.horizon + 2) * dt
    command, _ = tick(solver, inputs_at(late, plan.trajectory[-1]))
    assert command.decision.reason == 'waiting_for_plan'
    solved(solver, planner)


def test_stale_odometry_gives_zero_force_at_once_while_a_solve_runs(setup):
    planner, solver = setup
    dt = planner.config.dt
    plan1, _ = first_plan(solver, planner)    # solve 2 running
    moving = plan1.trajectory[1]
    command, _ = tick(solver, inputs_at(2 * dt, moving, odom_age=RULES.odom_timeout + 0.1))
    assert command.decision.reason == 'stale_odom'
    np.testing.assert_array_equal(command.force, [0.0, 0.0])
    command, _ = tick(solver, inputs_at(3 * dt, moving,
                                        ellipses_age=RULES.ellipses_timeout + 0.1))
    assert command.decision.reason == 'stale_ellipses'
    assert command.force[0] < 0.0                   # the brake against the motion
    solved(solver, planner)


def test_ticks_that_need_no_solve_start_none(setup):
    planner, solver = setup
    dt = planner.config.dt
    for k in range(3):
        command, _ = tick(solver, inputs_at(k * dt, ellipses_age=RULES.ellipses_timeout + 0.1))
        assert command.decision.reason == 'stale_ellipses'
        command, _ = tick(solver, inputs_at(k * dt, odom_age=RULES.odom_timeout + 0.1))
        assert command.decision.reason == 'stale_odom'
    assert solver.started == 0 and not solver.busy


def test_the_next_solve_starts_from_the_state_under_the_force_sent(setup):
    planner, solver = setup
    dt = planner.config.dt
    state = np.array([0.0, 0.0, 1.0, 0.0])
    command, _ = solver.step(inputs_at(0.0, state), RULES)
    sent = np.array([-3.0, 2.0])                    # e.g. the speed governor's brake
    assert solver.plan_next(sent)
    np.testing.assert_allclose(planner.states[-1],
                               simulate_point_mass(state, sent, dt, planner.config.mass))
    assert not solver.plan_next(sent)               # one solve at a time
    solved(solver, planner)


def test_a_new_plan_is_followed_through_a_velocity_error_a_failed_one_is_not(setup):
    planner, solver = setup
    dt = planner.config.dt
    plan1, _ = first_plan(solver, planner)
    slow = plan1.trajectory[1] - np.array([0.0, 0.0, 0.3, 0.0])   # 0.3 m/s behind the plan
    command, _ = tick(solver, inputs_at(2 * dt, slow))          # 0.3 x 2 dt = 0.03 m drift
    assert command.decision.reason == 'ok' and command.force[0] == pytest.approx(2.0)
    planner.fail_next = True
    solved(solver, planner)                                      # solve 2 failed
    command, _ = tick(solver, inputs_at(3 * dt, plan1.trajectory[2] - [0.0, 0.0, 0.3, 0.0]))
    assert command.decision.reason == 'solver_failed_brake'      # 0.3 x 0.85 s = 0.26 m
    solved(solver, planner)


def test_a_solver_exception_reaches_the_tick(setup):
    planner, solver = setup
    planner.raise_next = True
    tick(solver, inputs_at(0.0))
    solved(solver, planner)
    with pytest.raises(RuntimeError, match='exploded'):
        tick(solver, inputs_at(planner.config.dt))


def test_replace_planner_waits_for_the_running_solve_and_forgets_its_plan(setup):
    planner, solver = setup
    tick(solver, inputs_at(0.0))
    planner.release()                              # let it finish while replace waits
    fresh = GatedPlanner()
    solver.replace_planner(fresh)
    assert not solver.busy and solver.planner is fresh
    command, finished = tick(solver, inputs_at(planner.config.dt))
    assert finished is None and command.decision.reason == 'waiting_for_plan'
    assert fresh.calls == [pytest.approx(2 * planner.config.dt)]
    solved(solver, fresh)


def test_tick_solver_inline_solves_in_the_tick_and_async_does_not():
    inline = tick_solver('inline', None)
    planner = GatedPlanner()
    inline.replace_planner(planner)
    planner.release()                               # the inline solve runs in this thread
    command, finished = inline.step(inputs_at(0.0), RULES)
    assert finished.ok and command.decision.reason == 'ok' and planner.calls == [0.0]
    assert not inline.plan_next(command.force)
    assert inline.diagnostics() == {'solve_mode': 'inline'}
    assert isinstance(tick_solver('async', planner), AsyncSolver)
