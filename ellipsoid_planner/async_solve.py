"""
Asynchronous MPC (``solve_mode: async``): the control tick never waits for a solve.

Inline, ``planner_node`` solves inside its timer, so on loaded cores (a solve of 30-100 ms wall)
it ticked every 100-400 ms instead of every ``dt`` and the base held one force all that time
(docs/design.md §5, the free-running loop). Here each tick, in this order:

1. collects a finished solve: a successful one's plan becomes the newest plan;
2. applies the rules that need no solve at once (:func:`ellipsoid_planner.supervisor.decide`:
   no or stale odometry -> zero force, no goal, goal reached, stale ellipses -> brake);
3. to plan, starts a solve in a worker thread on the (latency-compensated) inputs of this
   tick when none is running (CasADi's solve releases the GIL, so the timer keeps its period);
4. sends the force of the step of the newest successful plan that acts now
   (:func:`ellipsoid_planner.supervisor.follow_step`: the time since its solve in steps; a
   plan that ran out, is for another goal or that the vehicle left by more than
   ``failure_drift_tolerance`` is not followed: the brake). After a failed solve the plan is
   followed as inline control follows it after a failure (``failure_action``; the collision
   slack limit), until a solve succeeds again.

Thread safety: the planner is touched by one thread at a time (the worker while a solve runs;
the tick only between solves, e.g. a rebuild waits for the solve), the worker gets copies of
its inputs, and it never calls rclpy: it hands its result over under a lock and the tick
publishes. Nothing here needs ROS (the tests use a planner whose solve sleeps).
"""
from __future__ import annotations

import dataclasses
import math
import threading
from typing import Sequence

from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerNodeConfig
from ellipsoid_planner.point_mass import brake_command
from ellipsoid_planner.supervisor import (BRAKE, Command, decide, Decision, FAILURE_THROTTLE_S,
                                          FOLLOW, FOLLOW_MAX_SLACK, follow_step,
                                          free_space_tracks, Planner, PlannerInputs, ZERO)
import numpy as np


class AsyncSolver:
    """
    The worker thread of one solve at a time and the newest plan it produced.

    :param planner: an ``MpcPlanner`` (or anything with its ``config``, ``solve`` and
        ``last_plan``); only the worker uses it while a solve runs.
    """

    def __init__(self, planner: Planner):
        self.planner = planner
        self._lock = threading.Lock()
        self._worker: threading.Thread | None = None
        self._finished: tuple | None = None    # (result, plan, error) handed over by the worker
        self._plan = None                      # the newest successful plan (LastPlan)
        self._result = None                    # the newest finished solve's MpcResult
        self.started = 0                       # solves started (diagnostics, tests)

    @property
    def busy(self) -> bool:
        """Tell whether a solve is running."""
        return self._worker is not None and self._worker.is_alive()

    def replace_planner(self, planner: Planner) -> None:
        """Wait for a running solve (its result is dropped), then use ``planner`` from now on."""
        self.wait()
        self._finished = self._plan = self._result = None
        self.planner = planner

    def wait(self, timeout_s: float | None = None) -> None:
        """Wait until no solve is running (``timeout_s`` [s] at most; None = as long as it takes)."""
        if self._worker is not None:
            self._worker.join(timeout_s)

    def step(self, inputs: PlannerInputs, rules: PlannerNodeConfig) -> tuple[Command, object]:
        """
        Return this tick's command and the solve that finished since the last tick (or None).

        The command's ``result``, when it follows a plan, is the newest solve's result with the
        force of the present step and the rest of the plan as its trajectory (what is sent and
        published); the finished solve is for the solve statistics.
        """
        finished = self._collect()
        config = self.planner.config
        target = inputs.goal
        if inputs.path is not None and inputs.state is not None:
            target = inputs.path.follow(inputs.state[0:2], config.path_lookahead)
        decision = decide(inputs, config, rules)
        if decision.action == ZERO:
            return Command(np.zeros(2), decision), finished
        if decision.action == BRAKE:
            return Command(self._brake(inputs.state), decision), finished
        tracks, bridged = free_space_tracks(inputs.tracks, inputs.state[0:2],
                                            rules.bridged_ellipse_depth)
        if not self.busy:
            self._start(inputs.state, target, tracks, inputs.now)
        command = self._follow(inputs, decision)
        return dataclasses.replace(command, bridged_ellipses=bridged), finished

    # ------------------------------------------------------------ the worker
    def _start(self, state: np.ndarray, target: np.ndarray, tracks: Sequence[Track],
               t_now: float) -> None:
        """Start one solve in a new worker thread on copies of the inputs."""
        args = (np.array(state, dtype=float), np.array(target, dtype=float), tuple(tracks),
                float(t_now))
        self._worker = threading.Thread(target=self._solve, args=args, daemon=True,
                                        name='mpc_solve')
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

    def _collect(self):
        """Take over a finished solve (its plan, when it succeeded); return its result or None."""
        with self._lock:
            finished, self._finished = self._finished, None
        if finished is None:
            return None
        result, plan, error = finished
        if error is not None:
            raise error
        self._result = result
        if result.ok:
            self._plan = plan
        return result

    # ------------------------------------------------------------ the command of a tick
    def _brake(self, state: np.ndarray) -> np.ndarray:
        """Return the planner's brake force [N] (from its config: no planner state touched)."""
        config = self.planner.config
        return brake_command(state, config.dt, config.mass, config.u_max)

    def _follow(self, inputs: PlannerInputs, decision: Decision) -> Command:
        """Return the force of the newest plan's present step, or the brake when none fits."""
        config, result = self.planner.config, self._result
        failed = result is not None and not result.ok
        if failed and config.failure_action != 'follow_last_plan':
            step, why = -1, 'failure_action brake'
        else:    # the newest solve's own plan is sent whatever its slack, as inline control does
            step, why = follow_step(self._plan, inputs, config,
                                    FOLLOW_MAX_SLACK if failed else math.inf)
        if step < 0:
            return self._no_plan(inputs.state, result, failed, why)
        plan = self._plan
        force = np.clip(plan.controls[step], -config.u_max, config.u_max)
        note = f'step {step} of {len(plan.controls)}'
        followed = dataclasses.replace(
            result, force=force, trajectory=plan.trajectory[step:].copy(),
            controls=plan.controls[step:].copy(),
            status=f'following the newest plan, {note} ({result.status})')
        if not failed:
            return Command(force, decision, followed)
        return Command(force, Decision(
            FOLLOW, 'solver_failed_following_plan', f'MPC {result.status}: following the '
            f'last plan ({note})', True, FAILURE_THROTTLE_S), followed)

    def _no_plan(self, state: np.ndarray, result, failed: bool, why: str) -> Command:
        """Return the brake when no plan can be followed: after a failure, or before a plan."""
        if failed:     # no result: its force was for when it was solved, the brake is for now
            return Command(self._brake(state), Decision(
                BRAKE, 'solver_failed_brake', f'MPC {result.status}: braking ({why})', True,
                FAILURE_THROTTLE_S))
        return Command(self._brake(state), Decision(
            BRAKE, 'waiting_for_plan', f'no plan to follow ({why}): braking until a solve '
            'finishes', False, FAILURE_THROTTLE_S))
