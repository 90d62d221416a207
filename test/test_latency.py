"""
Latency compensation and the speed governor (the real-time side of the planner node).

A vehicle moving at ``v`` whose odometry is ``dt`` old when the command acts must be planned
from ``p + v dt`` (plus what the forces sent meanwhile do), and the MPC's plan must start
there; 'none' (a lockstep sim), fresh odometry without latencies and missing stamps change
nothing. Above budget / age of the obstacle view the governor brakes the push along v.
"""
import dataclasses
import math

from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.latency import (held_force, LatencyCompensator, predict_state,
                                       SentCommand)
from ellipsoid_planner.mpc import MpcPlanner, MpcResult
from ellipsoid_planner.point_mass import brake_command
from ellipsoid_planner.speed_governor import govern, governed_force, speed_limit, view_age_s
from ellipsoid_planner.supervisor import (BRAKE, Command, Decision, PLAN, PlannerInputs,
                                          supervise)
import numpy as np
import pytest

RULES = PlannerNodeConfig()
VEHICLE = PlannerConfig()     # mass 1 kg, dt 0.05 s, u_max 20 N
MOVING = np.array([1.0, 2.0, 8.0, -3.0])   # [m, m, m/s, m/s]


def inputs(now, stamp, state=MOVING):
    """Return inputs at ``now`` with odometry ``state`` stamped ``stamp`` and a far goal."""
    return PlannerInputs(now, state, now - stamp, np.array([20.0, 0.0]), (), 0.0,
                         odom_stamp=stamp)


def test_prediction_without_force_is_constant_velocity():
    ahead = predict_state(MOVING, 3.0, 3.05, (), 1.0)
    np.testing.assert_allclose(ahead, [1.0 + 8.0 * 0.05, 2.0 - 3.0 * 0.05, 8.0, -3.0])


def test_prediction_uses_each_command_from_when_it_was_sent():
    older = SentCommand(2.9, np.array([4.0, 0.0]))      # acting when the odometry was taken
    newer = SentCommand(3.02, np.array([0.0, -10.0]))   # sent during the span
    ahead = predict_state(MOVING, 3.0, 3.05, (newer, older), 2.0)
    # 0.02 s of 4 N in x, then 0.03 s of -10 N in y (mass 2 kg), exact integration
    vx = 8.0 + 4.0 / 2.0 * 0.02
    x = 1.0 + 8.0 * 0.02 + 0.5 * 2.0 * 0.02 ** 2 + vx * 0.03
    y = 2.0 - 3.0 * 0.05 + 0.5 * -5.0 * 0.03 ** 2
    np.testing.assert_allclose(ahead, [x, y, vx, -3.0 - 5.0 * 0.03], atol=1e-12)


def record(comp, latencies, period_s=0.05, rate=1.0):
    """Record one command per latency [s of the steady clock], ticks ``period_s`` apart."""
    for k, latency in enumerate(latencies):
        comp.record_command(k * period_s * rate, k * period_s, k * period_s + latency,
                            np.zeros(2))


def test_auto_takes_the_median_latency_on_the_node_clock():
    comp = LatencyCompensator(dataclasses.replace(RULES, latency_window=5), VEHICLE)
    assert comp.latency_s() == 0.0
    record(comp, (0.0, 0.05, 0.05, 0.05, 0.25, 0.03, 0.06))    # window: the last five
    assert comp.latency_s() == pytest.approx(0.05)
    half_speed = LatencyCompensator(RULES, VEHICLE)     # a sim at real_time_factor 0.5
    record(half_speed, (0.04,) * 10, rate=0.5)
    assert half_speed.clock_rate() == pytest.approx(0.5)
    assert half_speed.latency_s() == pytest.approx(0.02)


def test_each_command_acts_from_its_measured_publish_time():
    comp = LatencyCompensator(RULES, VEHICLE)
    comp.record_command(1.0, 10.0, 10.03, np.array([0.0, 10.0]))
    moved = comp.compensate(inputs(now=1.05, stamp=1.0))     # 0.05 s old, latency 0.03 s
    # zero force from the stamp to 1.03 s, then 10 N in y to the act time 1.08 s
    expected = predict_state(MOVING, 1.0, 1.08, (SentCommand(1.03, np.array([0.0, 10.0])),),
                             1.0)
    assert moved.now == pytest.approx(1.08)
    np.testing.assert_allclose(moved.state, expected)
    assert moved.state[3] == pytest.approx(-3.0 + 10.0 * 0.05)


def test_compensate_moves_state_and_time_by_age_plus_latency():
    comp = LatencyCompensator(dataclasses.replace(RULES, latency_compensation='fixed',
                                                  latency_compensation_s=0.05), VEHICLE)
    moved = comp.compensate(inputs(now=1.05, stamp=1.0))
    assert moved.now == pytest.approx(1.10)
    np.testing.assert_allclose(moved.state[0:2], MOVING[0:2] + MOVING[2:4] * 0.10)
    assert moved.odom_age == pytest.approx(0.05)      # the timeouts still see the present
    assert comp.diagnostics()['prediction_ahead_ms'] == pytest.approx(50.0)


@pytest.mark.parametrize('mode, now, stamp', [
    ('none', 1.1, 1.0),          # switched off (a lockstep sim)
    ('auto', 2.0, 2.0),          # fresh odometry, no latency measured yet
])
def test_nothing_to_compensate_leaves_inputs_alone(mode, now, stamp):
    comp = LatencyCompensator(dataclasses.replace(RULES, latency_compensation=mode), VEHICLE)
    original = inputs(now, stamp)
    assert comp.compensate(original) is original
    no_stamp = dataclasses.replace(original, odom_stamp=None)
    assert comp.compensate(no_stamp) is no_stamp


def test_prediction_is_bounded_by_max_prediction_s():
    rules = dataclasses.replace(RULES, max_prediction_s=0.1, latency_compensation='fixed',
                                latency_compensation_s=0.1)
    comp = LatencyCompensator(rules, VEHICLE)
    moved = comp.compensate(inputs(now=1.05, stamp=1.0))     # 0.05 s old + 0.1 s latency
    assert moved.now == pytest.approx(1.1)


@pytest.mark.parametrize('stamp', [0.0, 1.4, 1000.0])
def test_a_stamp_on_another_clock_or_too_old_is_not_predicted_from(stamp):
    comp = LatencyCompensator(dataclasses.replace(RULES, max_prediction_s=0.1), VEHICLE)
    original = inputs(now=1.6, stamp=stamp)     # unset, 0.2 s old (cap 0.1), in the future
    assert comp.compensate(original) is original
    assert comp.last_lead_s == 0.0


def test_plan_starts_from_the_predicted_state():
    planner = MpcPlanner(PlannerConfig())
    comp = LatencyCompensator(dataclasses.replace(RULES, latency_compensation='fixed',
                                                  latency_compensation_s=0.05), VEHICLE)
    comp.record_command(0.9, 0.0, 0.0, np.array([0.0, 6.0]))   # the command acting meanwhile
    moved = comp.compensate(inputs(now=1.0, stamp=1.0))
    command = supervise(planner, moved, RULES)
    expected = predict_state(MOVING, 1.0, 1.05, (SentCommand(0.9, np.array([0.0, 6.0])),), 1.0)
    assert command.result is not None and command.result.ok
    np.testing.assert_allclose(command.result.trajectory[0], expected, atol=1e-6)
    assert planner.last_plan.t_solved == pytest.approx(1.05)
    assert np.hypot(*(expected[0:2] - MOVING[0:2])) > 0.4   # 0.4 m the plan would be off


def test_the_governor_brakes_back_to_budget_over_age_and_keeps_the_sideways_push():
    view = (Track(id=1, stamp=0.75, cx=5.0, cy=0.0, r1=0.5, r2=1.0, theta=0.0),)
    fast = PlannerInputs(1.0, np.array([0.0, 0.0, 8.0, 0.0]), 0.0, np.array([9.0, 0.0]), view,
                         0.2)
    limit = speed_limit(view_age_s(1.0, view, 0.2), 1.0)
    assert limit == pytest.approx(4.0)                  # 1 m on a view 0.25 s old
    pushing = Command(np.array([15.0, 5.0]), Decision(PLAN, 'ok'))
    governed, used, limited = govern(pushing, fast, 1.0, PlannerConfig())
    assert limited and used == pytest.approx(4.0)
    # along v: brake 4 m/s off in one 0.05 s period = -80 N, clipped to u_max; sideways kept
    np.testing.assert_allclose(governed.force, [-20.0, 5.0])
    slow = dataclasses.replace(fast, state=np.array([0.0, 0.0, 3.0, 0.0]))
    same, _, limited = govern(pushing, slow, 1.0, PlannerConfig())
    assert not limited and same is pushing                # below the limit: untouched
    off, _, limited = govern(pushing, fast, 0.0, PlannerConfig())
    assert not limited and off is pushing                 # budget 0: no governor


def test_just_above_the_limit_the_governor_brakes_only_the_excess():
    force = governed_force(np.array([10.0, 0.0]), np.array([0.0, 4.1]), 4.0, 0.05, 1.0, 20.0)
    np.testing.assert_allclose(force, [10.0, -2.0])       # -1 kg x 0.1 m/s / 0.05 s along v


def test_a_brake_held_several_steps_is_sized_for_the_hold_and_does_not_reverse():
    view = (Track(id=1, stamp=0.6, cx=5.0, cy=0.0, r1=0.5, r2=1.0, theta=0.0),)
    fast = PlannerInputs(1.0, np.array([0.0, 0.0, 3.5, 0.0]), 0.0, np.array([9.0, 0.0]), view,
                         0.2)
    pushing = Command(np.array([15.0, 0.0]), Decision(PLAN, 'ok'))
    governed, limit, limited = govern(pushing, fast, 1.0, PlannerConfig(), period_s=0.2)
    assert limited and limit == pytest.approx(2.5)          # 1 m on a view 0.4 s old
    speed_after_hold = 3.5 + governed.force[0] / 1.0 * 0.2
    assert speed_after_hold == pytest.approx(2.5)           # not -0.5 m/s: sized for 0.2 s


def test_a_held_command_is_the_mean_of_the_plan_over_the_hold():
    push_then_brake = np.array([[20.0, 0.0], [-20.0, 0.0], [-20.0, 4.0], [0.0, 4.0]])
    np.testing.assert_allclose(held_force(push_then_brake, 0.05, 0.05), [20.0, 0.0])
    np.testing.assert_allclose(held_force(push_then_brake, 0.05, 0.15), [-20.0 / 3, 4.0 / 3])
    np.testing.assert_allclose(held_force(push_then_brake, 0.05, 0.4), [-2.5, 1.0])   # 0 after


@pytest.mark.parametrize('period_s, expected', [(0.05, [20.0, 0.0]), (0.15, [-20.0 / 3, 0.0])])
def test_the_command_is_held_as_long_as_the_planner_takes(period_s, expected):
    comp = LatencyCompensator(RULES, VEHICLE)
    for k in range(5):                  # the planner ticked every period_s (node clock)
        comp.record_command(k * period_s, k * 0.1, k * 0.1, np.zeros(2))
    plan = MpcResult(np.array([20.0, 0.0]), np.zeros((4, 4)), 'ok', True, 1.0,
                     controls=np.array([[20.0, 0.0], [-20.0, 0.0], [-20.0, 0.0], [0.0, 0.0]]))
    held = comp.held(Command(plan.force, Decision(PLAN, 'ok'), plan))
    np.testing.assert_allclose(held.force, expected, atol=1e-12)
    np.testing.assert_allclose(held.result.force, expected, atol=1e-12)
    brake = Command(np.array([-3.0, 0.0]), Decision(BRAKE, 'stale_ellipses'))
    assert comp.held(brake) is brake


def test_a_held_mean_is_clipped_to_u_max_as_the_first_force_is():
    comp = LatencyCompensator(RULES, VEHICLE)
    for k in range(5):                  # the planner ticked every 0.15 s
        comp.record_command(k * 0.15, k * 0.1, k * 0.1, np.zeros(2))
    over = np.array([[26.0, -30.0]] * 4)     # a result out of the solver's bounds
    plan = MpcResult(over[0], np.zeros((4, 4)), 'ok', True, 1.0, controls=over)
    held = comp.held(Command(plan.force, Decision(PLAN, 'ok'), plan))
    np.testing.assert_allclose(held.force, [20.0, -20.0])


@pytest.mark.parametrize('period_s', [0.05, 0.2])
def test_a_brake_held_for_the_hold_stops_the_vehicle_and_does_not_reverse_it(period_s):
    comp = LatencyCompensator(RULES, VEHICLE)
    for k in range(5):                  # the planner ticked every period_s (node clock)
        comp.record_command(k * period_s, k * 0.1, k * 0.1, np.zeros(2))
    state = np.array([0.0, 0.0, 3.0, -0.5])
    one_step = brake_command(state, VEHICLE.dt, VEHICLE.mass, VEHICLE.u_max)
    brake = Command(one_step, Decision(BRAKE, 'stale_ellipses'))
    held = comp.held(brake, state)
    if period_s == VEHICLE.dt:
        assert held is brake                                  # lockstep: as computed
    else:
        np.testing.assert_allclose(state[2:4] + held.force / VEHICLE.mass * period_s, 0.0,
                                   atol=1e-12)                # at rest after the hold
        assert np.all(np.abs(held.force) <= VEHICLE.u_max)


def test_no_view_at_all_is_left_to_wait_for_ellipses_not_a_zero_speed_limit():
    assert speed_limit(view_age_s(1.0, (), None), 1.0) == math.inf    # no ellipse message yet
    assert speed_limit(view_age_s(1.0, (), 0.5), 1.0) == pytest.approx(2.0)   # free space
