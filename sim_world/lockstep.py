"""
When a synchronous (lockstep) simulation may take its next step.

Over DDS the closed loop is sim -> perception -> planner -> sim. Run free, a frame whose
perception or solve is late in wall time is late in sim time too, so the outcome depends on the
machine (a CI box that stalls 250 ms lets the obstacles move 0.25 m unseen). In lockstep the sim
waits for the loop instead: after publishing frame ``t`` it waits until perception answered that
frame, then releases ``/clock`` to ``t`` (so the planner's timer fires with frame ``t``'s
ellipses in hand), then waits for a force command stamped ``t`` or later, and only then steps.
This is the in-process loop of :func:`ellipsoid_tools.closed_loop.run_episode` (perceive, plan,
step) spread over processes. A stage that never answers is given up after a wall-clock timeout,
so a dead node slows the sim down but never freezes it.

Pure bookkeeping (no rclpy): the node passes times and calls the stages' events.
"""
from __future__ import annotations

from dataclasses import dataclass

STAMP_TOLERANCE_S = 1e-6   # stamps are exact sim times rounded to ns [s]

IDLE = 'idle'               # the frame is answered: the sim may step
PERCEPTION = 'perception'   # waiting for the perception answer to frame t
PLANNER = 'planner'         # waiting for a command stamped >= t


@dataclass
class LockstepGate:
    """
    The waiting state of one frame.

    :param timeout_s: wall time a stage may take before the sim steps anyway [s].
    :param wait_for_perception: wait for a perception answer first (needs a ready topic);
        when false only the command is awaited and ``/clock`` is never held.
    """

    timeout_s: float
    wait_for_perception: bool = True
    stage: str = IDLE
    frame_t: float = 0.0       # sim time of the frame being answered [s]
    since: float = 0.0         # wall (monotonic) time the stage began [s]
    timeouts: int = 0          # stages given up
    waited_s: float = 0.0      # wall time spent waiting for answers, all frames [s]

    def frame_published(self, t: float, now: float) -> None:
        """
        Frame ``t`` went out at wall time ``now``: start waiting for its answers.

        At ``t = 0`` no command is awaited: the planner's control timer (period dt from sim
        time 0) first fires at ``t = dt``.
        """
        self.frame_t, self.since = t, now
        if self.wait_for_perception:
            self.stage = PERCEPTION
        else:
            self.stage = PLANNER if t > 0.0 else IDLE

    def perception_answered(self, stamp_t: float | None, now: float) -> bool:
        """
        Perception published an answer; ``stamp_t`` is its sim-time stamp if it has one.

        Returns True when this answer completes the perception stage: the caller then
        publishes ``/clock`` = ``frame_t``. Answers to older frames (late ones after a timeout)
        are ignored.
        """
        if self.stage != PERCEPTION:
            return False
        if stamp_t is not None and stamp_t < self.frame_t - STAMP_TOLERANCE_S:
            return False
        self._advance(now)
        return True

    def command_arrived(self, stamp_t: float, now: float) -> bool:
        """Take a force command stamped ``stamp_t`` (sim time); True when it ends the wait."""
        if self.stage != PLANNER or stamp_t < self.frame_t - STAMP_TOLERANCE_S:
            return False
        self._advance(now)
        return True

    @property
    def ready(self) -> bool:
        """Tell whether the frame is answered and the sim may step."""
        return self.stage == IDLE

    def expired(self, now: float) -> bool:
        """Tell whether the current stage has waited longer than the timeout."""
        return self.stage != IDLE and now - self.since > self.timeout_s

    def give_up(self, now: float) -> str:
        """Stop waiting (timeout); return the stage that did not answer."""
        stage = self.stage
        if stage != IDLE:
            self.timeouts += 1
            self.waited_s += now - self.since
            self.stage = IDLE
        return stage

    def reset(self) -> None:
        """Forget the frame being waited for (a new episode starts); counters stay."""
        self.stage = IDLE

    def _advance(self, now: float) -> None:
        self.waited_s += now - self.since
        self.since = now
        if self.stage == PERCEPTION and self.frame_t > 0.0:
            self.stage = PLANNER
        else:
            self.stage = IDLE


def next_step_due(due: float, now: float, period_s: float, max_lag_s: float) -> float:
    """
    Return when the step after one taken at wall time ``now`` is due (monotonic [s]).

    One frame per ``period_s`` from the previous due time, so late frames are made up by
    stepping the next ones as soon as they are answered; never more than ``max_lag_s`` behind
    ``now`` (after a longer stall the schedule starts again from there, the sim does not race).

    :param due: when the step just taken was due [s].
    """
    return max(due + period_s, now - max_lag_s)
