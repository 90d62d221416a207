"""The lockstep gate's bookkeeping: which answer releases the clock and the step, timeouts."""
import pytest
from sim_world.lockstep import IDLE, LockstepGate, next_step_due, PERCEPTION, PLANNER


def test_frame_waits_for_perception_then_a_fresh_command():
    gate = LockstepGate(timeout_s=1.0)
    gate.frame_published(0.5, now=10.0)
    assert gate.stage == PERCEPTION and not gate.ready
    assert not gate.command_arrived(0.5, now=10.01)          # the planner cannot answer first
    assert gate.perception_answered(0.5, now=10.02)          # -> caller publishes /clock 0.5
    assert gate.stage == PLANNER
    assert not gate.command_arrived(0.45, now=10.03)         # last frame's command: stale
    assert gate.command_arrived(0.5, now=10.04)
    assert gate.ready and gate.timeouts == 0
    assert abs(gate.waited_s - 0.04) < 1e-9


def test_late_answers_to_older_frames_are_ignored():
    gate = LockstepGate(timeout_s=1.0)
    gate.frame_published(1.0, now=0.0)
    assert not gate.perception_answered(0.95, now=0.1)      # stamped for the frame before
    assert gate.stage == PERCEPTION
    assert gate.perception_answered(None, now=0.2)          # an empty world has no stamp


def test_t0_needs_no_command_and_perception_can_be_skipped():
    gate = LockstepGate(timeout_s=1.0)
    gate.frame_published(0.0, now=0.0)
    assert gate.perception_answered(0.0, now=0.1) and gate.ready   # planner first ticks at dt
    no_perception = LockstepGate(timeout_s=1.0, wait_for_perception=False)
    no_perception.frame_published(0.0, now=0.0)
    assert no_perception.ready
    no_perception.frame_published(0.05, now=0.0)
    assert no_perception.stage == PLANNER


def test_a_silent_stage_expires_and_is_counted():
    gate = LockstepGate(timeout_s=0.5)
    gate.frame_published(0.5, now=0.0)
    assert not gate.expired(now=0.4)
    assert gate.expired(now=0.6)
    assert gate.give_up(now=0.6) == PERCEPTION
    assert gate.ready and gate.timeouts == 1
    assert gate.give_up(now=0.7) == IDLE and gate.timeouts == 1    # nothing left to give up
    gate.frame_published(0.55, now=1.0)
    gate.reset()
    assert gate.ready and gate.timeouts == 1


def test_the_schedule_makes_up_late_frames_but_never_races_after_a_stall():
    period, lag = 0.05, 0.25
    # On time: the next step is one period after this one was due.
    assert next_step_due(1.0, 1.01, period, lag) == pytest.approx(1.05)
    # A 120 ms frame: the schedule is kept, so the next frames step as soon as answered ...
    due, now, steps = 1.0, 1.12, 0
    while due < now:                     # frames answered instantly after the slow one
        due = next_step_due(due, now, period, lag)
        steps += 1
    assert steps == 3                    # 1.05, 1.10, then back on the schedule at 1.15
    # ... but after a 2 s stall only lag's worth is made up.
    assert next_step_due(1.0, 3.0, period, lag) == pytest.approx(3.0 - lag)
    # lag 0: never catch up (every late frame is lost time)
    assert next_step_due(1.0, 1.12, period, 0.0) == pytest.approx(1.12)
