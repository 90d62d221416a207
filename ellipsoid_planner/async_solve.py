"""
Asynchronous MPC (``solve_mode: async``): the control tick never waits for a solve.

Inline, ``planner_node`` solves inside its timer, so on loaded cores (a solve of 30-100 ms wall)
it ticked every 100-400 ms instead of every ``dt`` and the base held one force all that time
(docs/design.md §5, the free-running loop). Here each tick, in this order:

1. collects a finished solve: a successful one's plan becomes the newest plan;
2. applies the rules that need no solve at once (:func:`ellipsoid_planner.supervisor.rules_first`,
   as inline control does:
   no or stale odometry -> zero force, no goal, goal reached, stale ellipses -> brake);
3. sends the force of the step of the active plan that acts now
   (:func:`ellipsoid_planner.supervisor.follow_step`: the time since its start in steps; a
   plan that ran out, is for another goal or that the vehicle left by more than
   ``async_drift_tolerance`` over the time until a newer plan takes over, ``lead + 1``
   ticks, is not followed: the brake). After a failed solve the plan is followed as inline
   control follows it after a failure (``failure_action``; the collision slack limit; the
   drift over the plan's rest), until a solve succeeds again;
4. (:meth:`AsyncSolver.plan_next`, after the node shaped and sent the force) to plan, when no
   solve is running and no plan waits for its start, starts one in a worker thread (CasADi's
   solve releases the GIL, so the timer keeps its period) for the time the plan will take
   over: ``lead`` ticks ahead, the 90th percentile of how many ticks the recent solves took to
   come back (:data:`LEAD_WINDOW`), at least one; from the state predicted to then under the
   force just sent and the plan's next ones (:func:`predict_ahead`). A solved plan waits
   until its start time, then becomes the active one.

Measured on the Map-5 free-run demo, the first tries: solved for the state it was handed (its
step 0 already past when it came back), the first plan after a brake asked for a velocity the
vehicle never had; and with the drift checked over the plan's whole rest (up to 1 s), a tick
10 ms late under a full 20 N push (0.2 m/s) already exceeded the 0.1 m tolerance: both braked
at almost every tick.

Thread safety: the planner is touched by one thread at a time (the worker while a solve runs;
the tick only between solves, e.g. a rebuild waits for the solve), the worker gets copies of
its inputs, and it never calls rclpy: it hands its result over under a lock and the tick
publishes. Nothing here needs ROS (the tests use a planner whose solve sleeps).
"""
from __future__ import annotations

from collections import Counter, deque
import dataclasses
from dataclasses import dataclass
import math
import threading
from typing import Sequence

from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerNodeConfig
from ellipsoid_planner.mpc_plan import LastPlan
from ellipsoid_planner.point_mass import brake_command, simulate_point_mass
from ellipsoid_planner.supervisor import (BRAKE, Command, Decision, FAILURE_THROTTLE_S, FOLLOW,
                                          follow_step, Planner, PlannerInputs, rules_first,
                                          supervise)
import numpy as np


LEAD_WINDOW = 20        # solves whose return time (in ticks) sets the lead
LEAD_QUANTILE = 0.9     # the lead covers this share of the recent solves' return times


@dataclass(frozen=True)
class Solved:
    """A successful solve: its plan (starting at ``plan.t_solved``) and its result."""

    plan: LastPlan
    result: object     # MpcResult


def predict_ahead(state: np.ndarray, forces: Sequence[np.ndarray], dt: float, mass: float
                  ) -> np.ndarray:
    """Return the state [px, py, vx, vy] after holding each of ``forces`` [N] for ``dt`` [s]."""
    predicted = np.asarray(state, dtype=float).copy()
    for force in forces:
        predicted = simulate_point_mass(predicted, force, dt, mass)
    return predicted


def lead_steps(returns: Sequence[int]) -> int:
    """Return the ticks to plan ahead: :data:`LEAD_QUANTILE` of ``returns`` (ticks), >= 1."""
    if not len(returns):
        return 1
    ordered = sorted(returns)
    return max(1, int(ordered[min(len(ordered) - 1, int(LEAD_QUANTILE * len(ordered)))]))


class AsyncSolver:
    """
    The worker thread of one solve at a time, the active plan and the one waiting to start.

    :param planner: an ``MpcPlanner`` (or anything with its ``config``, ``solve`` and
        ``last_plan``); only the worker uses it while a solve runs. None: set it with
        :meth:`replace_planner` before the first tick.
    """

    def __init__(self, planner: Planner | None):
        self.planner = planner
        self._lock = threading.Lock()
        self._worker: threading.Thread | None = None
        self._finished: tuple | None = None    # (result, plan, error) handed over by the worker
        self._forget()
        self.started = 0                       # solves started (diagnostics, tests)
        self.reasons: Counter[str] = Counter()   # planning ticks by decision reason

    def _forget(self) -> None:
        """Drop the plans and the solve history (a new planner starts afresh)."""
        self._active: Solved | None = None     # the plan followed now
        self._pending: Solved | None = None    # solved, starting later
        self._failed_result = None             # the newest solve's result when it failed
        self._started_at = 0.0                 # the tick time of the running solve's start [s]
        self._returns: deque[int] = deque(maxlen=LEAD_WINDOW)   # ticks each solve took
        self._tick: tuple | None = None        # a planning tick's (inputs, target, tracks, step)

    @property
    def busy(self) -> bool:
        """Tell whether a solve is running."""
        return self._worker is not None and self._worker.is_alive()

    @property
    def lead(self) -> int:
        """Return how many ticks ahead the next solve plans (from the recent solves)."""
        return lead_steps(self._returns)

    def diagnostics(self) -> dict[str, object]:
        """Return the lead and how the planning ticks went, for ``/diagnostics``."""
        with self._lock:     # another timer may call this (a multi-threaded executor)
            reasons = sorted(self.reasons.items())
        return {'solve_mode': 'async', 'async_lead_ticks': self.lead,
                'async_solves_started': self.started,
                **{f'async_{reason}': count for reason, count in reasons}}

    def replace_planner(self, planner: Planner) -> None:
        """Wait for a running solve (its result is dropped), then use ``planner`` from now on."""
        self.wait()
        self._finished = None
        self._forget()
        self.planner = planner

    def wait(self, timeout_s: float | None = None) -> None:
        """Wait until no solve is running (at most ``timeout_s`` [s]; None: no limit)."""
        if self._worker is not None:
            self._worker.join(timeout_s)

    def step(self, inputs: PlannerInputs, rules: PlannerNodeConfig) -> tuple[Command, object]:
        """
        Return this tick's command and the solve that finished since the last tick (or None).

        The command's ``result``, when it follows a plan, is that solve's result with the
        force of the present step and the rest of the plan as its trajectory (what is sent and
        published); the finished solve is for the solve statistics. No solve starts here:
        :meth:`plan_next` does, once the force sent is known.
        """
        finished = self._collect(inputs.now)
        self._activate(inputs.now)
        self._tick = None
        tick = rules_first(inputs, self.planner.config, rules, self._brake)
        if isinstance(tick, Command):
            return tick, finished
        command, step = self._follow(inputs, tick.decision, rules)
        with self._lock:
            self.reasons[command.decision.reason] += 1
        self._tick = (inputs, tick.target, tick.tracks, step)
        return dataclasses.replace(command, bridged_ellipses=tick.bridged), finished

    def plan_next(self, sent_force: np.ndarray) -> bool:
        """
        Start the next solve after a planning tick, unless one runs or a plan waits to start.

        :param sent_force: the force [N] this tick sent, after the node's hold averaging and
            speed governor (the solve's start state is predicted under it).
        :return: whether a solve was started.
        """
        if self._tick is None or self.busy or self._pending is not None:
            return False
        inputs, target, tracks, step = self._tick
        config, lead = self.planner.config, self.lead
        forces = self._forces_ahead(sent_force, step, inputs.state, lead)
        ahead = predict_ahead(inputs.state, forces, config.dt, config.mass)
        self._start(ahead, target, tracks, inputs.now, inputs.now + lead * config.dt)
        return True

    # ------------------------------------------------------------ the worker
    def _start(self, state: np.ndarray, target: np.ndarray, tracks: Sequence[Track],
               now: float, t_start: float) -> None:
        """Start one solve in a new worker thread, for ``t_start`` [s], on copies of the inputs."""
        args = (np.array(state, dtype=float), np.array(target, dtype=float), tuple(tracks),
                float(t_start))
        self._worker = threading.Thread(target=self._solve, args=args, daemon=True,
                                        name='mpc_solve')
        self._started_at = now
        self.started += 1
        self._worker.start()

    def _solve(self, state: np.ndarray, target: np.ndarray, tracks: tuple[Track, ...],
               t_now: float) -> None:
        """Run in the worker: solve, then hand the result and the planner's last plan over."""
        result = plan = error = None
        try:
            result = self.planner.solve(state, target, tracks, t_now)
            plan = self.planner.last_plan
        except Exception as caught:      # raised again in the tick's thread (_collect)
            error = caught
        with self._lock:
            self._finished = (result, plan, error)

    def _collect(self, now: float):
        """Take over a finished solve (a successful one's plan waits); return its result."""
        with self._lock:
            finished, self._finished = self._finished, None
        if finished is None:
            return None
        result, plan, error = finished
        if error is not None:
            raise error
        self._returns.append(int(round((now - self._started_at) / self.planner.config.dt)))
        if result.ok:
            self._pending, self._failed_result = Solved(plan, result), None
        else:
            self._failed_result = result
        return result

    def _activate(self, now: float) -> None:
        """Make the waiting plan the active one once its first step acts (rounded to steps)."""
        pending = self._pending
        if pending is not None and now - pending.plan.t_solved >= -0.5 * pending.plan.dt:
            self._active, self._pending = pending, None

    # ------------------------------------------------------------ the command of a tick
    def _brake(self, state: np.ndarray) -> np.ndarray:
        """Return the planner's brake force [N] (from its config: no planner state touched)."""
        config = self.planner.config
        return brake_command(state, config.dt, config.mass, config.u_max)

    def _forces_ahead(self, sent_force: np.ndarray, step: int, state: np.ndarray, lead: int
                      ) -> list[np.ndarray]:
        """
        Return the forces [N] of this tick and the next ``lead - 1`` (until the plan starts).

        Following a plan: its next steps (the brake past its end); braking: the brake of the
        state predicted so far.
        """
        config = self.planner.config
        forces = [np.asarray(sent_force, dtype=float)]
        state = predict_ahead(state, forces, config.dt, config.mass)
        controls = self._active.plan.controls if step >= 0 else np.zeros((0, 2))
        for ahead in range(1, lead):
            index = step + ahead
            force = (np.clip(controls[index], -config.u_max, config.u_max)
                     if step >= 0 and index < len(controls) else self._brake(state))
            forces.append(force)
            state = simulate_point_mass(state, force, config.dt, config.mass)
        return forces

    def _follow_step(self, inputs: PlannerInputs, failed: bool, rules: PlannerNodeConfig
                     ) -> tuple[int, str]:
        """
        Return the active plan's step to follow now (-1 and why: none), by the drift rules.

        After a failed solve as inline control: the slack limit, ``failure_drift_tolerance``
        over the plan's rest. Otherwise a newer plan takes over within ``lead`` ticks: the drift
        over ``lead + 1`` ticks within ``async_drift_tolerance``.
        """
        config, active = self.planner.config, self._active
        plan = None if active is None else active.plan
        if failed:
            return follow_step(plan, inputs, config)
        bridging = dataclasses.replace(config,
                                       failure_drift_tolerance=rules.async_drift_tolerance)
        return follow_step(plan, inputs, bridging, math.inf, (self.lead + 1) * config.dt)

    def _follow(self, inputs: PlannerInputs, decision: Decision, rules: PlannerNodeConfig
                ) -> tuple[Command, int]:
        """Return the force of the active plan's present step and the step (-1: the brake)."""
        config, failed = self.planner.config, self._failed_result is not None
        active = self._active
        if failed and config.failure_action != 'follow_last_plan':
            step, why = -1, 'failure_action brake'
        else:    # a successful solve's plan is sent whatever its slack, as inline control does
            step, why = self._follow_step(inputs, failed, rules)
        if step < 0:
            return self._no_plan(inputs.state, failed, why), -1
        plan = active.plan
        force = np.clip(plan.controls[step], -config.u_max, config.u_max)
        note = f'step {step} of {len(plan.controls)}'
        followed = dataclasses.replace(
            active.result, force=force, trajectory=plan.trajectory[step:].copy(),
            controls=plan.controls[step:].copy(),
            status=f'following the newest plan, {note} ({active.result.status})')
        if not failed:
            return Command(force, decision, followed), step
        return Command(force, Decision(
            FOLLOW, 'solver_failed_following_plan', f'MPC {self._failed_result.status}: '
            f'following the last plan ({note})', True, FAILURE_THROTTLE_S), followed), step

    def _no_plan(self, state: np.ndarray, failed: bool, why: str) -> Command:
        """Return the brake when no plan can be followed: after a failure, or before a plan."""
        if failed:
            return Command(self._brake(state), Decision(
                BRAKE, 'solver_failed_brake', f'MPC {self._failed_result.status}: braking '
                f'({why})', True, FAILURE_THROTTLE_S))
        return Command(self._brake(state), Decision(
            BRAKE, 'waiting_for_plan', f'no plan to follow ({why}): braking until a solve '
            'finishes', False, FAILURE_THROTTLE_S))


class InlineSolver:
    """``solve_mode: inline``: each tick solves (:func:`supervise`); the same face as async."""

    def __init__(self, planner: Planner | None):
        self.planner = planner

    def step(self, inputs: PlannerInputs, rules: PlannerNodeConfig) -> tuple[Command, object]:
        """Return the supervisor's command and its solve's result (None: no solve)."""
        command = supervise(self.planner, inputs, rules)
        return command, command.result

    def plan_next(self, sent_force: np.ndarray) -> bool:
        """Start nothing: the next tick solves (the method async control needs)."""
        return False

    def replace_planner(self, planner: Planner) -> None:
        """Use ``planner`` from the next tick on."""
        self.planner = planner

    def diagnostics(self) -> dict[str, object]:
        """Return the mode for ``/diagnostics``."""
        return {'solve_mode': 'inline'}


def tick_solver(solve_mode: str, planner: Planner | None) -> InlineSolver | AsyncSolver:
    """Return the solver of ``solve_mode`` ('inline' or 'async') around ``planner``."""
    return AsyncSolver(planner) if solve_mode == 'async' else InlineSolver(planner)
