"""
Latency compensation: plan from the state the vehicle will be in when the command acts.

A free-running loop (a robot, ``ellipsoid-nav demo --free-run``) does not wait for the planner.
The odometry it plans from was measured at its stamp ``t_odom``; the solve takes its time; the
command acts only once it arrives, and until then the vehicle keeps moving under the commands
sent before. At 10 m/s each 50 ms between the odometry stamp and the moment the command acts
is 0.5 m the plan's first state is off (measured on Map-5, 2 cores shared by four processes:
odometry 0-0.25 s old, solves 30-150 ms of wall time, the first force then meant for a
state the vehicle had already left; docs/design.md §5).

:class:`LatencyCompensator` keeps the commands sent (with the node-clock time each starts to
act: planned at ``now``, published its measured latency later; a base holds the last command)
and the measured command latencies (period start -> publish), and :meth:`LatencyCompensator.
compensate` moves the inputs of one control period to ``t_act = now + latency``:

- the vehicle state is predicted from ``t_odom`` to ``t_act`` under the commands that act in
  between (:func:`predict_state`: the point mass, exact zero-order hold per command);
- ``now`` becomes ``t_act``, so the MPC extrapolates every ellipse from its own stamp to the
  time the plan starts (:mod:`ellipsoid_planner.obstacles`), and the last plan is followed at
  the step that acts then.

The latency is ``latency_compensation``: ``'auto'`` the median of the last ``latency_window``
measured latencies, ``'fixed'`` ``latency_compensation_s``, ``'none'`` nothing (the inputs as
they are); the prediction spans at most ``max_prediction_s``. A lockstep sim waits for each
command before it steps, so nothing is late there: run it with ``'none'`` (``ellipsoid-nav
demo`` does); the in-process closed loop (:mod:`ellipsoid_tools.closed_loop`) does not use it at
all. This is the input-delay compensation of MPC controllers on real vehicles (a buffer of the
inputs sent, the state predicted over the delay, e.g. Autoware's MPC lateral controller).
"""
from __future__ import annotations

from collections import deque
import dataclasses
from dataclasses import dataclass
import math
from typing import Sequence

from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.point_mass import brake_command, simulate_point_mass
from ellipsoid_planner.supervisor import BRAKE, Command, FOLLOW, PLAN, PlannerInputs
import numpy as np

COMMAND_HISTORY = 64   # sent commands kept (3 s at 20 Hz: more than max_prediction_s needs)
MAX_CLOCK_RATE = 10.0   # the fastest node clock (sim time per steady second) believed
HOLD_TOLERANCE = 1.2    # a median period this many dt or less counts as every period on time


@dataclass(frozen=True)
class SentCommand:
    """A force [N] that acts from ``t`` [s] (node clock: planned then + its latency)."""

    t: float
    force: np.ndarray


def _force_segments(commands: Sequence[SentCommand], t_from: float, t_to: float
                    ) -> list[tuple[float, np.ndarray]]:
    """
    Return ``(duration [s], force [N])`` pieces covering ``[t_from, t_to]`` in time order.

    The force at time ``s`` is the latest command sent at or before ``s``; before the first
    command known, zero (a vehicle nothing has been sent to holds no force).
    """
    force = np.zeros(2)
    start, pieces = t_from, []
    for command in sorted(commands, key=lambda c: c.t):
        if command.t <= t_from:
            force = np.asarray(command.force, dtype=float)
            continue
        if command.t >= t_to:
            break
        pieces.append((command.t - start, force))
        start, force = command.t, np.asarray(command.force, dtype=float)
    pieces.append((t_to - start, force))
    return [(duration, f) for duration, f in pieces if duration > 0.0]


def predict_state(state: np.ndarray, t_from: float, t_to: float,
                  commands: Sequence[SentCommand], mass: float) -> np.ndarray:
    """
    Return ``[px, py, vx, vy]`` at ``t_to`` of a point mass at ``state`` at ``t_from``.

    Each command's force acts, exactly integrated, from its time to the next command's
    (:func:`_force_segments`); ``t_to <= t_from`` returns the state unchanged.
    """
    predicted = np.asarray(state, dtype=float).copy()
    for duration, force in _force_segments(commands, t_from, t_to):
        predicted = simulate_point_mass(predicted, force, duration, mass)
    return predicted


def held_force(controls: np.ndarray, dt: float, hold_s: float) -> np.ndarray:
    """
    Return the mean force [N] of a plan's ``controls`` (N, 2) over its first ``hold_s`` [s].

    Step ``i`` holds ``controls[i]`` over ``[i dt, (i + 1) dt)``; past the plan's end the force
    is zero (the plan ends at rest). The mean gives the vehicle the plan's velocity change
    over the hold, ``hold_s`` <= ``dt`` the first force itself.
    """
    controls = np.asarray(controls, dtype=float).reshape(-1, 2)
    if not hold_s > dt or not len(controls):
        return controls[0] if len(controls) else np.zeros(2)
    starts = np.arange(len(controls)) * dt
    weights = np.clip(hold_s - starts, 0.0, dt)
    return weights @ controls / hold_s


class LatencyCompensator:
    """
    The commands sent, the measured latencies, and the inputs moved to when a command acts.

    Latencies are measured on the steady clock: under ``use_sim_time`` a single-threaded node
    does not see ``/clock`` move while it solves, so its own clock would say every command
    left at once. They are turned into node-clock seconds by the rate of the node clock
    against the steady one over the recent ticks (1 on a robot, the real-time factor in a
    free-running sim).

    :param rules: the node config (``latency_compensation``, ``latency_compensation_s``,
        ``latency_window``, ``max_prediction_s``); the node replaces it on a parameter change.
    :param vehicle: the MPC's config: ``mass`` [kg] of the prediction, ``dt`` [s] (the plan's
        control period), ``u_max`` [N per axis] a held mean is clipped to (as the first
        force); the node replaces it when it rebuilds the MPC.
    """

    def __init__(self, rules: PlannerNodeConfig, vehicle: PlannerConfig):
        self.rules, self.vehicle = rules, vehicle
        self._commands: deque[SentCommand] = deque(maxlen=COMMAND_HISTORY)
        self._latencies: deque[float] = deque(maxlen=max(rules.latency_window, 1))
        self._ticks: deque[tuple[float, float]] = deque(maxlen=max(rules.latency_window, 2))
        self.last_lead_s = 0.0     # how far the last compensated inputs were moved [s]

    def clock_rate(self) -> float:
        """Return node-clock seconds per steady second over the recent ticks (1 until known)."""
        if len(self._ticks) < 2:
            return 1.0
        (steady_0, node_0), (steady_1, node_1) = self._ticks[0], self._ticks[-1]
        if not steady_1 > steady_0:
            return 1.0
        return min(max((node_1 - node_0) / (steady_1 - steady_0), 0.0), MAX_CLOCK_RATE)

    def record_command(self, now: float, tick_steady_s: float, sent_steady_s: float,
                       force: np.ndarray) -> None:
        """
        Record a force [N] planned at ``now`` (node clock) and published after its solve.

        :param tick_steady_s: the steady clock when the period began [s].
        :param sent_steady_s: the steady clock once it was published [s].
        """
        self._ticks.append((float(tick_steady_s), float(now)))
        latency = max(float(sent_steady_s) - float(tick_steady_s), 0.0)
        if math.isfinite(latency):
            self._latencies.append(latency)
        acts = now + latency * self.clock_rate()
        self._commands.append(SentCommand(acts, np.asarray(force, dtype=float).copy()))

    def latency_s(self) -> float:
        """Return the command latency assumed now [s of the node clock] (module docstring)."""
        rules = self.rules
        if rules.latency_compensation == 'fixed':
            return rules.latency_compensation_s
        if rules.latency_compensation != 'auto' or not self._latencies:
            return 0.0
        window = list(self._latencies)[-rules.latency_window:]
        return float(np.median(window)) * self.clock_rate()

    def hold_s(self) -> float:
        """Return how long a command is expected to be held [s, node clock]: the median period."""
        periods = np.diff([node for _, node in self._ticks])
        return float(np.median(periods)) if len(periods) else 0.0

    def held(self, command: Command, state: np.ndarray | None = None) -> Command:
        """
        Return ``command`` as it should be sent to be held for the expected hold.

        ``hold_average`` (on by default): a planner that ticks less often than ``dt`` (a starved
        free run: every 150-200 ms) has each force held for several planned steps, and the fast
        profile's first force is often a full push that the plan takes back a step later
        (:func:`held_force`); a planned command becomes the plan's mean force over the hold. A
        brake (``-m v / dt``: to rest in one step) held that long would reverse the vehicle, so
        with the vehicle ``state`` it becomes the brake to rest over the hold. Commands come
        every ``dt`` (the MPC step) in lockstep, so there both are as planned; zero force and
        plans without controls are left alone.
        """
        result, hold, vehicle = command.result, self.hold_s(), self.vehicle
        if not self.rules.hold_average or not hold > vehicle.dt * HOLD_TOLERANCE:
            return command
        if command.decision.action == BRAKE and state is not None:
            force = brake_command(state, hold, vehicle.mass, vehicle.u_max)
        elif command.decision.action in (PLAN, FOLLOW) and result is not None and len(
                result.controls):
            force = np.clip(held_force(result.controls, vehicle.dt, hold), -vehicle.u_max,
                            vehicle.u_max)
        else:
            return command
        return dataclasses.replace(command, force=force, result=None if result is None
                                   else dataclasses.replace(result, force=force))

    def diagnostics(self) -> dict[str, object]:
        """Return the mode, the latency assumed and the last prediction span for /diagnostics."""
        return {'latency_compensation': self.rules.latency_compensation,
                'command_hold_ms': round(self.hold_s() * 1e3, 1),
                'command_latency_ms': round(self.latency_s() * 1e3, 1),
                'prediction_ahead_ms': round(self.last_lead_s * 1e3, 1)}

    def compensate(self, inputs: PlannerInputs) -> PlannerInputs:
        """
        Return ``inputs`` at the time the command will act: state predicted, ``now`` moved.

        Unchanged when off, without odometry or its stamp, with a stamp that is not within
        ``max_prediction_s`` before ``now`` (an unset stamp, another clock: the plan would start
        far from the vehicle and ``now`` move back), or with nothing to predict. The prediction
        starts at the odometry stamp and spans its age plus the latency, at most
        ``max_prediction_s``; the ages (timeouts) stay those of the present.
        """
        self.last_lead_s = 0.0
        stamp = inputs.odom_stamp
        if (self.rules.latency_compensation == 'none' or inputs.state is None or stamp is None
                or not math.isfinite(stamp)):
            return inputs
        if not -self.vehicle.dt <= inputs.now - stamp <= self.rules.max_prediction_s:
            return inputs       # a stamp on another clock, or too old to predict from
        t_act = inputs.now + self.latency_s()
        span = min(max(t_act - stamp, 0.0), self.rules.max_prediction_s)
        if span <= 0.0:
            return inputs
        state = predict_state(inputs.state, stamp, stamp + span, tuple(self._commands),
                              self.vehicle.mass)
        self.last_lead_s = stamp + span - inputs.now
        return dataclasses.replace(inputs, now=stamp + span, state=state)
