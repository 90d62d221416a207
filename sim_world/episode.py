"""
The sim's episode: its phases, the command watchdog and the lockstep stepping, without ROS.

Phases: ``waiting`` (for perception and planner to connect; the vehicle is shown at rest) ->
``delay`` (``start_delay_s`` of wall time) -> ``running`` (the world steps) -> ``done`` (the
outcome is out; after ``exit_linger_s`` the run exits or a new episode starts). With
``ready_topic`` and ``wait_for_subscribers`` the t = 0 frame is published while waiting, until
perception answered it, so its first (cold, slow) frame is not paid while the obstacles move.

Inputs are only stored (:meth:`Episode.command`, :meth:`Episode.answer`); all the work happens
in :meth:`Episode.tick`, called by a timer, which returns what to publish as an ordered list of
:class:`Output`. In lockstep (:mod:`sim_world.lockstep`) a tick applies the stored answers to
the gate in their arrival order and steps once the frame is answered and its slot on the
real-time schedule has come. Every time is passed in (``now``: monotonic wall time [s]), so
the machine is testable without clocks and the node only maps outputs to publishers.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable

import numpy as np

from sim_world.config import COMMAND_TIMEOUT_ACTIONS, SimConfig
from sim_world.lockstep import LockstepGate, next_step_due, PERCEPTION
from sim_world.scenario import Scenario
from sim_world.world import Observation, SimWorld

WARN_PERIOD_S = 2.0              # throttle of repeated warnings, per kind [s]
WAITING_FRAME_PERIOD_S = 1.0     # resend period of the t = 0 frame while holding t = 0 [s]

WAITING, DELAY, RUNNING, DONE = 'waiting', 'delay', 'running', 'done'

# Output kinds, published by the node in list order
CLOCK = 'clock'       # value: sim time [s] for /clock
REST = 'rest'         # value: vehicle state at rest, before t starts (odometry, wall stamp)
FRAME = 'frame'       # value: an Observation (odom, cloud, scan, obstacle states, truth)
STARTED = 'started'   # value: scenario name; the stamp epoch restarts, the goal goes out again
OUTCOME = 'outcome'   # value: the outcome payload (dict, JSON-friendly)
INFO = 'info'         # value: a log line
WARNING = 'warning'   # value: a log line (already throttled per kind)


@dataclass(frozen=True)
class Output:
    """One thing a tick asks the node to publish or log."""

    kind: str
    value: Any


class Episode:
    """
    Phases, watchdog and lockstep of the simulated runs of one scenario.

    :param scenario: the scenario (a new ``SimWorld`` is built per episode).
    :param config: the sim configuration (rates, waiting, lockstep, watchdog).
    :param now: monotonic wall time of construction [s] (the waiting phase starts then).
    :raises ValueError: for an unknown ``command_timeout_action``.
    """

    def __init__(self, scenario: Scenario, config: SimConfig, now: float = 0.0) -> None:
        self.scenario = scenario
        if config.command_timeout_action not in COMMAND_TIMEOUT_ACTIONS:
            raise ValueError(f'command_timeout_action must be one of {COMMAND_TIMEOUT_ACTIONS}, '
                             f'got {config.command_timeout_action!r}')
        self.config = config
        self.world = SimWorld(scenario, config)
        self.phase = WAITING
        self.finished = False            # the run should exit (exit_on_outcome)
        self.period_s = config.sensor_dt / config.real_time_factor   # wall per frame [s]
        # sim time one world step holds a force: whole physics steps, as SimWorld.step rounds
        self._step_s = max(1, round(config.sensor_dt / config.physics_dt)) * config.physics_dt
        self.gate = (LockstepGate(config.lockstep_timeout_s,
                                  wait_for_perception=bool(config.ready_topic))
                     if config.lockstep else None)
        self.ready_seen = not config.ready_topic   # perception answered at least once
        self._command: tuple[np.ndarray, float] | None = None   # (force [N], sim t [s])
        # free run, command_timing 'arrival': (wall arrival [s], the force acting before it)
        self._arrivals: list[tuple[float, np.ndarray]] = []
        self._last_step_wall = 0.0
        self._events: list[tuple[str, float | None, float]] = []   # (kind, stamp_t, now)
        self._phase_since = now
        self._done_since = 0.0
        self._wall_start = 0.0
        self._next_step_wall = math.inf
        self._rest_published = -math.inf
        self._waiting_frame_sent = False
        self._waiting_frame_time = -math.inf
        self._warned: dict[str, float] = {}

    def describe(self) -> str:
        """Return the start-up log line: scenario, sensing, rates and waiting mode."""
        cfg, scenario = self.config, self.scenario
        return (f'{scenario.name}: {len(scenario.obstacles)} obstacles, '
                f'{scenario.n_points} points, sensing {cfg.sensing_mode}, '
                f'{cfg.sensor_rate_hz:g} Hz x rtf {cfg.real_time_factor:g}, '
                f'start {scenario.start} goal {scenario.goal}'
                + (', lockstep' if self.gate is not None else '')
                + (', waiting for perception and planner' if cfg.wait_for_subscribers else ''))

    # ------------------------------------------------------------------ inputs: store only
    def command(self, force: np.ndarray, stamp_t: float | None = None,
                now: float = 0.0) -> None:
        """Store a valid force [N] with the sim time it arrived; ``stamp_t``: its stamp (sim)."""
        if self._times_arrivals:
            self._arrivals.append((now, self.current_force()))
        self._command = (np.asarray(force, dtype=float), self.world.t)
        if self.gate is not None and self.phase == RUNNING and stamp_t is not None:
            self._events.append(('command', stamp_t, now))

    def answer(self, stamp_t: float | None, now: float = 0.0) -> None:
        """Store that perception answered (``stamp_t``: its newest stamp, sim time, or None)."""
        self.ready_seen = True
        if self.gate is not None and self.phase == RUNNING:
            self._events.append(('answer', stamp_t, now))

    @property
    def holds_clock(self) -> bool:
        """Tell whether ``/clock`` waits for perception's answer instead of going with a frame."""
        return (self.gate is not None and self.gate.wait_for_perception
                and self.phase == RUNNING)

    def current_force(self, now: float = 0.0, out: list[Output] | None = None) -> np.ndarray:
        """
        Return the latest command, or the timeout action's force when it is stale (watchdog).

        Stale: older than ``command_timeout_s`` of sim time. ``'brake'`` then stops the vehicle
        as a real base does (:meth:`sim_world.vehicle.PointMass.brake_force`, recomputed every
        frame; a unicycle is commanded ``v = omega = 0``); ``'coast'`` applies zero force (a
        unicycle keeps its ``v, omega``). Before the first command the vehicle is at rest and
        gets a zero command either way. A command is a force [N] or, for a unicycle base,
        ``[v, omega]``.
        """
        if self._command is None:
            return np.zeros(2)
        force, received_t = self._command
        if self.world.t - received_t > self.config.command_timeout_s:
            braking = self.config.command_timeout_action == 'brake'
            if out is not None:
                unicycle = self.world.base_state is not None
                coasting = 'coasting (v, omega held)' if unicycle else 'zero force (coasting)'
                self._warn(out, 'watchdog', now, f'no {"/cmd_vel" if unicycle else "/cmd_force"}'
                           f' for {self.world.t - received_t:.2f} s (sim): '
                           + ('braking to a stop' if braking else coasting))
            if braking:
                return self.world.brake_command(self._step_s)
            return self.world.coast_command()
        return force

    # ------------------------------------------------------------------ in-process use
    def begin(self, now: float = 0.0) -> Observation:
        """Start at once (no peers to wait for) and return the t = 0 observation."""
        self.phase, self._wall_start = RUNNING, now
        return self.world.observe()

    def apply(self, force: np.ndarray) -> Observation:
        """Store ``force`` and step the world with it (through the watchdog), in-process."""
        self.command(force)
        return self.world.step(self.current_force())

    # ------------------------------------------------------------------ the timer
    def tick(self, now: float, connected: Callable[[], bool]) -> list[Output]:
        """
        Advance the episode at wall time ``now`` [s]; return what to publish, in order.

        :param connected: whether perception and planner are connected (asked only while
            waiting: the cloud has a subscriber and ``/cmd_force`` a publisher).
        """
        out: list[Output] = []
        if self.phase == WAITING:
            self._publish_waiting(now, connected, out)
            if self._may_start(now, connected, out):
                self.phase, self._phase_since = DELAY, now
        elif self.phase == DELAY:
            self._publish_waiting(now, connected, out)
            if now - self._phase_since >= self.config.start_delay_s:
                self._start(now, out)
        elif self.phase == RUNNING:
            self._run(now, out)
        else:
            self._after_outcome(now, out)
        return out

    def _may_start(self, now: float, connected: Callable[[], bool], out: list[Output]) -> bool:
        waited = now - self._phase_since
        timed_out = 0.0 < self.config.wait_timeout_s <= waited
        if not self.config.wait_for_subscribers:
            return True
        ready = self._peers_ready(connected)
        if timed_out and not ready:
            out.append(Output(WARNING, f'peers not connected after {waited:.1f} s: '
                                       'starting anyway'))
        return ready or timed_out

    def _peers_ready(self, connected: Callable[[], bool]) -> bool:
        # Not "a /cmd_force arrived": under use_sim_time the planner's timer only ticks once
        # /clock moves (its solver is built and warmed up on the steady clock instead).
        return connected() and self.ready_seen

    def _publish_waiting(self, now: float, connected: Callable[[], bool],
                         out: list[Output]) -> None:
        """
        Before t starts: the vehicle at rest (and /clock at 0), once per frame period.

        While holding for perception, also the t = 0 frame, once the planner is up (a recorder
        started before it, the demo's order, then hears the answer too), resent if lost.
        """
        if now - self._rest_published < 0.99 * self.period_s:
            return
        self._rest_published = now
        out.append(Output(CLOCK, 0.0))
        out.append(Output(REST, self.world.state.copy()))
        holding = self.config.wait_for_subscribers and bool(self.config.ready_topic)
        if not holding or self.ready_seen or not connected():
            return
        if now - self._waiting_frame_time >= WAITING_FRAME_PERIOD_S:
            self._frame(self.world.observe(), out)
            self._waiting_frame_sent, self._waiting_frame_time = True, now

    def _start(self, now: float, out: list[Output]) -> None:
        self.phase = RUNNING
        self._wall_start = self._last_step_wall = now
        self._next_step_wall = now + self.period_s
        out.append(Output(STARTED, self.scenario.name))
        out.append(Output(INFO, f'episode started: {self.scenario.name}'))
        if not self._waiting_frame_sent:    # else perception has this very frame already
            self._frame(self.world.observe(), out)
            if self.gate is not None:
                self.gate.frame_published(0.0, now)

    def _run(self, now: float, out: list[Output]) -> None:
        """Apply the stored answers, then step if the frame is answered and due."""
        gate = self.gate
        if gate is not None:
            for kind, stamp_t, at in self._events:
                if kind == 'answer' and gate.perception_answered(stamp_t, at):
                    out.append(Output(CLOCK, self.world.t))
                elif kind == 'command':
                    gate.command_arrived(stamp_t, at)
            self._events.clear()
            if not gate.ready:
                if not gate.expired(now):
                    return
                self._give_up(now, out)
            if now < self._next_step_wall:
                return
            self._next_step_wall = next_step_due(self._next_step_wall, now, self.period_s,
                                                 self.config.lockstep_max_lag_s)
        observation = self._step(now, out)
        self._frame(observation, out)
        if gate is not None:
            gate.frame_published(observation.t, now)
        if observation.outcome is not None:
            self._finish(observation, now, out)

    @property
    def _times_arrivals(self) -> bool:
        """Tell whether commands act from their arrival (a running free run, 'arrival')."""
        return (self.gate is None and self.phase == RUNNING
                and self.config.command_timing == 'arrival')

    def _step(self, now: float, out: list[Output]) -> Observation:
        """
        Step the world one frame; with arrival timing each command from when it arrived.

        The frame's sim time stands for the wall time since the last step: a command that
        arrived a fraction ``f`` into it acts from ``f`` of the frame (rounded to physics
        steps), the force before it until then.
        """
        force = self.current_force(now, out)
        arrivals, self._arrivals = self._arrivals, []
        span, start = now - self._last_step_wall, self._last_step_wall
        self._last_step_wall = now
        if not arrivals or not span > 0.0:
            return self.world.step(force)
        n_steps = max(1, round(self.config.sensor_dt / self.config.physics_dt))
        pieces, done = [], 0
        for arrived, before in arrivals:
            upto = min(max(round((arrived - start) / span * n_steps), done), n_steps)
            pieces.append((upto - done, before))
            done = upto
        pieces.append((n_steps - done, force))
        for steps, piece_force in pieces[:-1]:
            if steps > 0:
                self.world.advance(piece_force, steps * self.config.physics_dt)
        steps, last_force = pieces[-1]
        if steps > 0:
            return self.world.step(last_force, steps * self.config.physics_dt)
        return self.world.observe()

    def _give_up(self, now: float, out: list[Output]) -> None:
        stage = self.gate.give_up(now)
        what = ('perception answer on ' + self.config.ready_topic if stage == PERCEPTION
                else '/cmd_force (is the planner running at sensor_rate_hz?)')
        self._warn(out, 'lockstep', now,
                   f'lockstep: no {what} for frame t = {self.world.t:.2f} s within '
                   f'{self.config.lockstep_timeout_s:g} s: stepping anyway '
                   f'({self.gate.timeouts} timeouts so far)')
        if stage == PERCEPTION:
            out.append(Output(CLOCK, self.world.t))

    def _frame(self, observation: Observation, out: list[Output]) -> None:
        """Publish a frame; its /clock goes with it unless lockstep holds it for perception."""
        if not self.holds_clock:
            out.append(Output(CLOCK, observation.t))
        out.append(Output(FRAME, observation))

    def _finish(self, observation: Observation, now: float, out: list[Output]) -> None:
        outcome = observation.outcome
        payload = outcome.to_dict()
        payload['wall_s'] = now - self._wall_start
        payload['lockstep'] = self.gate is not None
        if self.gate is not None:
            payload['lockstep_timeouts'] = self.gate.timeouts
            payload['lockstep_wait_s'] = self.gate.waited_s
        out.append(Output(OUTCOME, payload))
        ttg = outcome.time_to_goal_s
        out.append(Output(INFO, f'episode {outcome.status} at t = {outcome.t:.2f} s'
                          + (f', time to goal {ttg:.2f} s' if ttg is not None else '')
                          + f', min clearance {outcome.min_clearance_m:.3f} m, '
                          f'path {outcome.path_length_m:.2f} m'))
        self.phase, self._done_since = DONE, now

    def _after_outcome(self, now: float, out: list[Output]) -> None:
        """Frozen world: exit or restart once the outcome has had time to reach readers."""
        if now - self._done_since < self.config.exit_linger_s:
            return
        if self.config.exit_on_outcome:
            self.finished = True
        elif not self.config.stop_on_outcome:
            self.world = SimWorld(self.scenario, self.config)
            self._command = None
            self._events.clear()
            self._waiting_frame_sent = False     # the new episode's t = 0 frame goes out
            if self.gate is not None:
                self.gate.reset()
            self._start(now, out)

    def _warn(self, out: list[Output], key: str, now: float, text: str) -> None:
        """Append a warning unless one of this kind went out less than WARN_PERIOD_S ago."""
        if now - self._warned.get(key, -math.inf) >= WARN_PERIOD_S:
            self._warned[key] = now
            out.append(Output(WARNING, text))
