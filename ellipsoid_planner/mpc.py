"""
The paper's MPC (§V, eq. (mpc)): a point mass avoiding moving, rotating ellipses, via IPOPT.

Built once (CasADi SX → ``nlpsol('ipopt')``) for ``max_ellipses`` obstacle slots and for each
smaller count of ``obstacle_slot_counts``; each solve only sets parameters, bounds and a warm
start, so nothing is rebuilt while the loop runs. A solve uses the smallest NLP that holds the
ellipses near its start guess and checks its plan against all the others, adding any it breaks
(:mod:`ellipsoid_planner.obstacle_slots`).

Decision variables, stage-major: states ``X`` (4 × N+1), forces ``U`` (2 × N), slacks ``S``
(M × N, one per stage i = 1..N and slot j). Constraints ``g`` (4 + M) × N, stage-major: the
dynamics ``X_{i+1} = A_d X_i + B_d U_i`` and the relaxed collision constraint of Brito et al.
2019 ``c_ij + ψ s_ij >= 1`` with ``c_ij`` the quadratic form of the enlarged ellipse
(:func:`ellipsoid_common.ellipse.ellipse_level` on CasADi symbols; semi-axes ``r1' <= r2'``
grown by vehicle radius + margin, :func:`enlarged_semi_axes`, angle ``θ_ij`` of ``r2'``). An unused
slot has ``active = 0``: its constraint reads ``2 + ψ s >= 1`` (always slack) and its slacks are
fixed to 0 through their bounds. The initial state is fixed through the bounds of ``X_0``, the
terminal set (``terminal_speed``; 0: the plan ends at rest) through those of ``X_N``'s velocity.
With ``swept_collision`` the constraint reads ``c_ij - ℓ_ij² / 4 + ψ s_ij >= 1``
(:func:`swept_term`): the whole step between two samples stays off the ellipse, not only the
samples (both forms: :func:`ellipsoid_planner.obstacles.collision_level`).
Stage cost: :func:`ellipsoid_planner.costs.state_cost` plus ``u' P u``.

Obstacle prediction: an ellipse stamped ``t_s`` is first extrapolated to ``t_now`` (centre with
its velocity, angle with ω), then over the horizon: ``c_ij = c_j + v_j t_i``,
``θ_ij = θ_j + ω_j t_i``, with ``t_i = i dt``, or with ``plan_step_schedule`` the sums of its
steps (each step discretised exactly; the plan is returned on the ``dt`` grid:
:mod:`ellipsoid_planner.step_schedule`).
"""
from __future__ import annotations

import math
import time
from typing import Sequence

import casadi as ca
from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.costs import state_cost
from ellipsoid_planner.detour_guess import detour_guess
from ellipsoid_planner.ellipse_geometry import (enlarged_semi_axes, grown_track_axes, right_of,
                                                signed_distance_local)
from ellipsoid_planner.guide import path_guess, window_goal
from ellipsoid_planner.guide_memory import GuideMemory
from ellipsoid_planner.mpc_plan import Attempt, LastPlan, MpcResult, shift_plan, shift_rows
from ellipsoid_planner.obstacle_slots import (grow_layout, relevance_order, ROW_FIELDS,
                                              slot_count, violated)
from ellipsoid_planner.obstacles import (collision_level, extrapolate_track, finite_track,
                                         swept_term)
from ellipsoid_planner.point_mass import brake_command, discrete_matrices, N_INPUT, N_STATE
from ellipsoid_planner.solver_options import make_solver
from ellipsoid_planner.step_schedule import sample_plan, StepSchedule
import numpy as np

# r1, r2: the enlarged semi-axes (minor, major); theta: angle of r2 (ellipsoid_common.ellipse)
SLOT_FIELDS = ('cx', 'cy', 'r1', 'r2', 'theta', 'vx', 'vy', 'omega', 'active')
N_SLOT = len(SLOT_FIELDS)
_INACTIVE_VALUE = 2.0   # what an unused slot's constraint evaluates to (>= 1 always)
_SUCCESS = ('Solve_Succeeded',)
_ACCEPTABLE = ('Solved_To_Acceptable_Level',)
STAGED_SOLVERS = ('fatrop', 'scp')   # they take the NLP stage by stage


# swept_term lives in ellipsoid_planner.obstacles with the constraint it belongs to
__all__ = ['LastPlan', 'MpcPlanner', 'MpcResult', 'N_SLOT', 'SLOT_FIELDS', 'swept_term']


class MpcPlanner:
    """
    Point-mass MPC with soft constraints for up to ``max_ellipses`` moving ellipses.

    :param config: the planner configuration (validated here).
    :param solver_options: extra ``nlpsol`` options (e.g. ``{'ipopt.mu_init': 1e-3}``; with
        ``solver: fatrop`` fatrop's own, e.g. ``{'mu_init': 1e-3}``) for
        experiments; they override the ones derived from the config.
    """

    def __init__(self, config: PlannerConfig | None = None,
                 solver_options: dict | None = None):
        self.config = config if config is not None else PlannerConfig()
        self._extra_options = dict(solver_options or {})
        self.config.validate()
        cfg = self.config
        self.horizon = cfg.horizon
        self.n_slots = cfg.max_ellipses
        self._radius = cfg.vehicle_radius + cfg.safety_margin   # [m]
        self._a_d, self._b_d = discrete_matrices(cfg.dt, cfg.mass, cfg.discretisation)
        # plan steps (plan_step_schedule; None: horizon steps of dt, the code paths as before)
        self._schedule = (StepSchedule(cfg.plan_step_schedule, cfg.dt, cfg.mass)
                          if cfg.plan_step_schedule else None)
        self._steps = self._schedule or StepSchedule.uniform(cfg.horizon, cfg.dt, cfg.mass)
        self._times = self._steps.times                  # (N+1,) stage times [s]
        self._n_x = N_STATE * (self.horizon + 1)
        self._n_u = N_INPUT * self.horizon
        # obstacle slot count -> (cold solver, warm solver or None); the largest holds them all.
        # fatrop (opt-in) keeps one NLP; the SCP certifies each NLP's results by itself.
        smaller = cfg.obstacle_slot_counts if cfg.solver != 'fatrop' else []
        self.slot_counts = sorted({c for c in smaller if c < self.n_slots} | {self.n_slots})
        self._solvers = {count: self._make_solvers(count) for count in self.slot_counts}
        self._cold_solver, self._warm_solver = self._solvers[self.n_slots]
        self._bounds = {count: self._static_bounds(count) for count in self.slot_counts}
        self._side = np.zeros(2)
        self._detour_until = -np.inf     # [s] detour reward on until then
        self._detour_sign = 1.0          # +1 right of the way to the goal, -1 left
        self._guide_path: np.ndarray | None = None   # (k, 2) [m] when the guide is engaged
        self.guide = GuideMemory(resolution=cfg.guide_resolution, padding=cfg.guide_padding,
                                 lookahead=cfg.guide_lookahead, window=cfg.guide_window,
                                 escape_radius=cfg.guide_escape_radius,
                                 reuse_solves=cfg.guide_reuse_solves)
        self.reset()

    # ------------------------------------------------------------ build once
    def _build_nlp(self, n_slots: int) -> dict[str, ca.SX]:
        """Return the symbolic NLP ``{x, p, f, g}`` of eq. (mpc) with ``n_slots`` obstacles."""
        cfg = self.config
        n, m = self.horizon, n_slots
        x = ca.SX.sym('X', N_STATE, n + 1)
        u = ca.SX.sym('U', N_INPUT, n)
        s = ca.SX.sym('S', m, n)
        goal = ca.SX.sym('goal', 2)
        side = ca.SX.sym('side', 2)   # sideways reward [1/m]: tie-break or detour
        obs = ca.SX.sym('obs', N_SLOT, m)
        x_goal = ca.vertcat(goal, 0.0, 0.0)
        q = ca.diag(ca.DM(cfg.q_diag))
        p = ca.diag(ca.DM(cfg.p_diag))
        cost = 0.0
        constraints = []
        for i in range(n):
            a_d, b_d = (ca.DM(m) for m in (self._steps.matrices(i) if self._schedule
                                           else (self._a_d, self._b_d)))
            error = x[:, i + 1] - x_goal
            weight = cfg.terminal_weight if i == n - 1 else 1.0
            cost += weight * state_cost(error, q, cfg.position_cost, cfg.distance_smoothing)
            cost += ca.mtimes([u[:, i].T, p, u[:, i]])
            cost -= ca.dot(side, x[0:2, i + 1])
            predicted = ca.mtimes(a_d, x[:, i]) + ca.mtimes(b_d, u[:, i])
            # fatrop, SCP: path constraints on the stage's (x_i, u_i), x_{i+1} = predicted
            at = predicted if cfg.solver in STAGED_SOLVERS else x[:, i + 1]
            constraints.append(ca.vertcat(x[:, i + 1] - predicted, self._collision(
                at, obs, s[:, i], self._times[i + 1], self._steps.swept_step(i))))
        if cfg.slack_cost == 'linear':
            cost += cfg.slack_weight * ca.sum1(ca.vec(s))
        else:
            cost += cfg.slack_weight * ca.sumsqr(s)
        nlp = {'x': ca.vertcat(ca.vec(x), ca.vec(u), ca.vec(s)),
               'p': ca.vertcat(goal, side, ca.vec(obs)),
               'f': cost, 'g': ca.vertcat(*constraints)}
        return nlp

    def _make_solvers(self, n_slots: int) -> tuple:
        """
        Return the cold and the warm solver (None without ``warm_start``) of ``n_slots``.

        Built per planner, not shared: a reused nlpsol gave the deterministic seed-1001 loop
        another path (3.74 vs 3.58 s), its solves differing in the last bits.
        """
        nlp = self._build_nlp(n_slots)
        warm = self._make_solver(nlp, True, n_slots) if self.config.warm_start else None
        return self._make_solver(nlp, False, n_slots), warm

    def _make_solver(self, nlp: dict[str, ca.SX], warm: bool, n_slots: int):
        """Return the config's ``solver`` (IPOPT, fatrop, SCP); ``warm`` takes start duals."""
        name = f'mpc_{n_slots}_warm' if warm else f'mpc_{n_slots}_cold'
        return make_solver(self.config, name, nlp, warm, n_slots, self._extra_options)

    def _collision(self, state: ca.SX, obs: ca.SX, slack: ca.SX, t: float,
                   step: float | None = None) -> ca.SX:
        """
        Return ``active (c_ij - sweep_ij) + (1 - active) 2 + ψ s_ij`` for every slot at ``t`` [s].

        ``state`` is the stage's ``(px, py, vx, vy)``; ``c_ij - sweep_ij`` is
        :func:`collision_level` (``sweep_ij`` is 0 unless ``swept_collision``; over ``step``
        [s], default ``dt``). ``obs`` has a column per slot.
        """
        step = self.config.dt if step is None else step
        rows = []
        for j in range(obs.size2()):
            fields = ca.vertsplit(obs[:, j])
            c = collision_level(ca.vertsplit(state), fields[:-1], t, step,
                                self.config.swept_collision, cos=ca.cos, sin=ca.sin)
            active = fields[-1]
            rows.append(active * c + (1.0 - active) * _INACTIVE_VALUE
                        + self.config.psi * slack[j])
        return ca.vertcat(*rows) if rows else ca.SX(0, 1)

    def _static_bounds(self, n_slots: int) -> tuple[np.ndarray, np.ndarray]:
        """Return ``lbx, ubx`` of the NLP with ``n_slots`` (the initial state set per solve)."""
        cfg = self.config
        x_lb = np.tile([-np.inf, -np.inf, -cfg.v_max, -cfg.v_max], self.horizon + 1)
        u_lb = np.full(self._n_u, -cfg.u_max)
        s_lb = np.zeros(n_slots * self.horizon)
        s_ub = np.full(n_slots * self.horizon, np.inf if cfg.allow_slack else 0.0)
        lbx = np.concatenate([x_lb, u_lb, s_lb])
        ubx = np.concatenate([-x_lb, -u_lb, s_ub])
        # The terminal set: the plan must end (nearly) at rest, so it never outruns the horizon.
        last = slice(N_STATE * self.horizon + 2, N_STATE * (self.horizon + 1))
        lbx[last] = np.maximum(lbx[last], -cfg.terminal_speed)
        ubx[last] = np.minimum(ubx[last], cfg.terminal_speed)
        return lbx, ubx

    # ------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the last solution (the next solve starts cold), plan and guide path."""
        self._previous: dict | None = None
        self.last_plan: LastPlan | None = None
        self.guide.reset()

    def brake_command(self, state: np.ndarray) -> np.ndarray:
        """Return the safe brake force [N] for ``state`` (see :func:`brake_command`)."""
        cfg = self.config
        return brake_command(state, cfg.dt, cfg.mass, cfg.u_max)

    def enlarged_axes(self, r1: float, r2: float) -> tuple[float, float]:
        """
        Return the enlarged ``(r1, r2)`` [m] the constraint uses for semi-axes ``r1 <= r2``.

        The ellipse is grown by vehicle radius + margin (:func:`enlarged_semi_axes`).
        """
        return enlarged_semi_axes(r1, r2, self._radius, self.config.enlargement)

    # ------------------------------------------------------------ obstacles → parameters
    def select_tracks(self, state: np.ndarray, tracks: Sequence[Track], t_now: float
                      ) -> list[tuple[Track, tuple[float, float, float]]]:
        """
        Return the tracks to use, nearest surface first, with their pose at ``t_now``.

        Tracks with non-finite values or farther than ``max_obstacle_range`` are dropped; when
        more remain than slots, the exact distance from the vehicle to each ellipse decides.
        """
        cfg = self.config
        candidates = [(t, extrapolate_track(t, t_now, cfg.max_extrapolation))
                      for t in tracks if finite_track(t)]
        if not candidates:
            return []
        poses = np.array([pose for _, pose in candidates])
        r1 = np.array([t.r1 for t, _ in candidates])
        r2 = np.array([t.r2 for t, _ in candidates])
        delta = state[0:2] - poses[:, 0:2]
        # The centre distance minus the major semi-axis is a lower bound on the true distance.
        lower_bound = np.hypot(delta[:, 0], delta[:, 1]) - r2
        keep = lower_bound <= cfg.max_obstacle_range
        candidates = [c for c, k in zip(candidates, keep) if k]
        if len(candidates) <= self.n_slots:
            return candidates
        delta, poses, r1, r2 = delta[keep], poses[keep], r1[keep], r2[keep]
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        local = np.stack([c * delta[:, 0] + s * delta[:, 1], -s * delta[:, 0] + c * delta[:, 1]],
                         axis=-1)
        distance = signed_distance_local(local, r1, r2)
        order = np.argsort(distance, kind='stable')[:self.n_slots]
        return [candidates[k] for k in order]

    def _obstacle_rows(self, selected: list[tuple[Track, tuple[float, float, float]]]
                       ) -> np.ndarray:
        """Return the (k, 8) enlarged ellipses at the present (:data:`ROW_FIELDS`)."""
        rows = np.zeros((len(selected), len(ROW_FIELDS)))
        if selected:
            grown = grown_track_axes(selected, self._radius, self.config.enlargement)
            for k, ((track, (cx, cy, theta)), (r1, r2)) in enumerate(zip(selected, grown)):
                rows[k] = (cx, cy, r1, r2, theta, track.vx, track.vy, track.omega)
        return rows

    def _slot_parameters(self, goal: np.ndarray, rows: np.ndarray, layout: Sequence[int],
                         n_slots: int) -> tuple[np.ndarray, np.ndarray]:
        """Return the NLP's ``p`` and its (n_slots, N_SLOT) slot table for ``layout``."""
        obs = np.zeros((n_slots, N_SLOT))
        obs[:, 2:4] = 1.0   # harmless semi-axes for unused slots
        if len(layout):
            obs[:len(layout), :-1] = rows[list(layout)]
            obs[:len(layout), -1] = 1.0
        return np.concatenate([goal, self._side, obs.ravel()]), obs

    def _guided_goal(self, state: np.ndarray, goal: np.ndarray,
                     selected: list[tuple[Track, tuple[float, float, float]]], rows: np.ndarray
                     ) -> tuple[np.ndarray, bool]:
        """
        Return the goal the NLP tracks: ``goal``, or the guide's virtual goal.

        See :mod:`ellipsoid_planner.guide`; the ellipses are the selected ones where they are
        now, grown by vehicle radius + safety margin + ``guide_margin``; a reused path must
        keep off ``rows``, the NLP's (:mod:`ellipsoid_planner.guide_memory`).
        """
        cfg = self.config
        self._guide_path = None
        if not cfg.guide or not selected:
            return goal, False
        radius = self._radius + cfg.guide_margin
        grown = grown_track_axes(selected, radius, self.config.enlargement)
        ellipses = np.array([(cx, cy, r1, r2, theta)
                             for (_, (cx, cy, theta)), (r1, r2) in zip(selected, grown)])
        guided = self.guide.goal(state[0:2], goal, ellipses, keep_out=rows[:, 0:5])
        if guided.engaged:
            self._guide_path = guided.path
        return np.asarray(guided.goal, dtype=float), guided.engaged

    def _path_guess(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Return a cold start along the guide path (no duals), at ``guess_speed`` at most."""
        cfg = self.config
        path = self._guide_path
        length = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
        speed = max(min(cfg.guess_speed, length / self._times[-1]), 1e-3)
        x = path_guess(path, speed, self._times)
        x[0] = state
        return {'x0': np.concatenate([x.ravel(), np.zeros(self._n_u)])}

    # ------------------------------------------------------------ warm start
    # A guess is layout-free: 'x0' holds the states and forces only; a warm one adds their
    # bound multipliers 'lam_x0', the dynamics multipliers 'lam_g_dyn' (N, 4) and per track id
    # 'slots' its (slack, slack multiplier, constraint multiplier), each (N,). _pack lays it
    # out for one NLP's slots (a track new to the NLP starts at zero).
    def _plan_guess(self, state: np.ndarray, t_now: float) -> dict[str, np.ndarray] | None:
        """
        Return the rest of :attr:`last_plan` from ``t_now`` as a primal guess, or None.

        After failed solves with ``failure_action: follow_last_plan`` the vehicle has been
        following that plan, so its rest (padded at its end state, at rest with the terminal
        set, zero force and slack) is a nearly feasible start. A cold detour guess from a
        vehicle at 8 m/s next to an ellipse led IPOPT to plans with slacks of 1-7 that drove
        into it (random seeds 1007, 1015 with injected failure bursts).
        """
        plan = self.last_plan
        if plan is None or self.config.failure_action != 'follow_last_plan':
            return None
        if self._schedule is not None:
            return self._scheduled_plan_guess(plan, state, t_now)
        step = int(round((t_now - plan.t_solved) / plan.dt))
        if not 0 < step < self.horizon:
            return None
        x = np.concatenate([plan.trajectory[step:], np.repeat(plan.trajectory[-1:], step, 0)])
        u = np.concatenate([plan.controls[step:], np.zeros((step, N_INPUT))])
        x[0] = state
        return {'x0': np.concatenate([x.ravel(), u.ravel()])}

    def _scheduled_plan_guess(self, plan: LastPlan, state: np.ndarray, t_now: float
                              ) -> dict[str, np.ndarray] | None:
        """Return :meth:`_plan_guess` for a ``plan_step_schedule``: the plan at its stages."""
        age = t_now - plan.t_solved
        if not 0.0 < age < len(plan.controls) * plan.dt:
            return None
        x, u = sample_plan(np.arange(len(plan.trajectory)) * plan.dt, plan.trajectory,
                           plan.controls, age + self._times, self.config.mass)
        x[0] = state
        return {'x0': np.concatenate([x.ravel(), u[:-1].ravel()])}

    def _initial_guess(self, state: np.ndarray, goal: np.ndarray, rows: np.ndarray
                       ) -> dict:
        """
        Return the shifted previous solution (primal and dual), or a cold guess.

        The cold guess (the guide path, else the straight line to the goal pushed out of
        obstacles, no duals) is used on the first solve and after a failure (unless the rest
        of the last plan is, :meth:`_plan_guess`); the cold solver then runs. The shift
        (``warm_start_shift: zero_force``) ends with a step of zero force from the last state
        (:func:`~ellipsoid_planner.mpc_plan.shift_plan`), so the guess
        meets the dynamics and, with ``terminal_speed`` 0, the terminal set: repeating the
        last force broke the last step by ``u dt / m`` (1 m/s after a full brake), and the
        Map-5 loop's failed solves (CPU cap) went 2-4 -> 0 (replayed solves).
        """
        n = self.horizon
        prev = self._previous if self.config.warm_start else None
        if prev is None and self._guide_path is not None:
            return self._path_guess(state)
        if prev is None:
            x = detour_guess(state, goal, rows, self._times, self.config.guess_speed)
            return {'x0': np.concatenate([x.ravel(), np.zeros(self._n_u)])}
        solution = prev['guess']
        states = solution['x0'][:self._n_x].reshape(n + 1, N_STATE)
        forces = solution['x0'][self._n_x:].reshape(n, N_INPUT)
        shift_x = shift_u = shift_rows
        if self._schedule is not None:   # one control period on, inside a plan step
            x, u, x_rows, u_rows = self._schedule.shifted(states, forces, self.config.dt)
            shift_x, shift_u = (lambda r: r[x_rows]), (lambda r: r[u_rows])
        elif self.config.warm_start_shift == 'zero_force':
            x, u = shift_plan(states, forces, self._a_d)
        else:
            x, u = shift_rows(states), shift_rows(forces)
        x[0] = state
        lam_x_x = shift_x(solution['lam_x0'][:self._n_x].reshape(n + 1, N_STATE))
        lam_x_u = shift_u(solution['lam_x0'][self._n_x:].reshape(n, N_INPUT))
        lam_x_u[-1] = 0.0                  # the zero force of the last step is off its bounds
        slots = {key: tuple(shift_u(values) for values in arrays)
                 for key, arrays in solution['slots'].items()}
        return {'x0': np.concatenate([x.ravel(), u.ravel()]),
                'lam_x0': np.concatenate([lam_x_x.ravel(), lam_x_u.ravel()]),
                'lam_g_dyn': shift_u(solution['lam_g_dyn']), 'slots': slots}

    def _pack(self, guess: dict, keys: Sequence, n_slots: int) -> dict[str, np.ndarray]:
        """Return the ``x0`` (and with duals ``lam_x0``, ``lam_g0``) of an ``n_slots`` NLP."""
        n = self.horizon
        slack, slack_dual, row_dual = (np.zeros((n, n_slots)) for _ in range(3))
        if 'lam_x0' not in guess:
            return {'x0': np.concatenate([guess['x0'], slack.ravel()])}
        for j, key in enumerate(keys):
            if key in guess['slots']:
                slack[:, j], slack_dual[:, j], row_dual[:, j] = guess['slots'][key]
        return {'x0': np.concatenate([guess['x0'], slack.ravel()]),
                'lam_x0': np.concatenate([guess['lam_x0'], slack_dual.ravel()]),
                'lam_g0': np.hstack([guess['lam_g_dyn'], row_dual]).ravel()}

    def _solution_guess(self, attempt: 'Attempt', keys: Sequence) -> dict:
        """Return an attempt's solution as a (warm, unshifted) guess; ``keys`` per ellipse."""
        n, m = self.horizon, attempt.n_slots
        head = self._n_x + self._n_u
        slack = attempt.w[head:].reshape(n, m)
        slack_dual = attempt.lam_x[head:].reshape(n, m)
        row_dual = attempt.lam_g.reshape(n, N_STATE + m)
        slots = {keys[k]: (slack[:, j].copy(), slack_dual[:, j].copy(),
                           row_dual[:, N_STATE + j].copy())
                 for j, k in enumerate(attempt.layout)}
        return {'x0': attempt.w[:head].copy(), 'lam_x0': attempt.lam_x[:head].copy(),
                'lam_g_dyn': row_dual[:, :N_STATE].copy(), 'slots': slots}

    def _stalled(self, prev: dict, state: np.ndarray, goal: np.ndarray) -> bool:
        """Tell whether the last plan makes almost no progress while far from the goal."""
        cfg = self.config
        plan = prev['guess']['x0'][:self._n_x].reshape(self.horizon + 1, N_STATE)
        distance = float(np.hypot(*(goal - state[0:2])))
        progress = distance - float(np.hypot(*(goal - plan[-1, 0:2])))
        return (distance > 4.0 * cfg.goal_tolerance and progress < cfg.stall_progress
                and bool(np.any(np.abs(prev['blocked']) > cfg.stall_multiplier)))

    def _sideways_reward(self, state: np.ndarray, goal: np.ndarray, t_now: float
                         ) -> np.ndarray:
        """
        Return the ``side`` parameter: a linear reward on lateral position [1/m].

        Normally ``tie_break_weight`` to the right of the way to the goal (faded within 1 m of
        it), which only breaks exact symmetry. When the last plan stalled in front of an
        obstacle — a local minimum of a 1 s horizon that tracks the goal directly, since
        going sideways first increases the distance — ``detour_weight`` is applied for
        ``detour_hold`` seconds on the side the vehicle already leans to.
        """
        cfg = self.config
        heading = goal - state[0:2]
        distance = float(np.hypot(*heading))
        right = right_of(heading)
        prev = self._previous
        if prev is not None and self._stalled(prev, state, goal):
            if t_now >= self._detour_until:
                self._detour_sign = self._lean(prev, state, right)
            self._detour_until = t_now + cfg.detour_hold
        if t_now < self._detour_until:
            return self._detour_sign * cfg.detour_weight * right
        return cfg.tie_break_weight * min(1.0, distance) * right

    def _lean(self, prev: dict, state: np.ndarray, right: np.ndarray) -> float:
        """+1 when the vehicle is right of the most blocking obstacle's centre (or level)."""
        blocked = np.abs(prev['blocked'])
        if blocked.shape[1] == 0:
            return 1.0
        slot = int(np.argmax(blocked.sum(axis=0)))
        centre = prev['obs'][slot, 0:2]
        offset = float(np.dot(state[0:2] - centre, right))
        return -1.0 if offset < -1e-3 else 1.0

    # ------------------------------------------------------------ solve
    def solve(self, state: np.ndarray, goal: np.ndarray, tracks: Sequence[Track],
              t_now: float) -> MpcResult:
        """
        Plan from ``state`` to ``goal`` around ``tracks``; return the first force and the plan.

        Never raises on bad numbers and never returns NaN: non-finite input, a solver failure or
        a timeout gives the brake command with ``ok=False`` and a status saying why; the last
        successful plan stays in :attr:`last_plan` (the supervisor may follow it instead). An
        IPOPT result that is only 'acceptable' is used when all its values are finite.

        :param state: ``[px, py, vx, vy]`` [m, m/s] in the fixed frame.
        :param goal: ``[x, y]`` [m]; a goal outside the ``guide_window`` round the vehicle is
            tracked through the window's edge (:func:`window_goal`), so a far goal neither
            swamps the collision slacks nor sizes the guide's grid.
        :param tracks: ellipses with motion estimates; each is extrapolated from its stamp.
        :param t_now: the present [s], on the same clock as the track stamps.
        """
        start = time.perf_counter()
        state = np.asarray(state, dtype=float).reshape(-1)
        goal = np.asarray(goal, dtype=float).reshape(-1)
        if state.shape != (N_STATE,) or not np.all(np.isfinite(state)):
            return self._brake(state, start, 'brake: non-finite or malformed state')
        if goal.shape != (2,) or not np.all(np.isfinite(goal)):
            return self._brake(state, start, 'brake: non-finite or malformed goal')
        if not math.isfinite(t_now):
            return self._brake(state, start, 'brake: non-finite time')
        requested_goal = goal.copy()
        goal = window_goal(state[0:2], goal, self.config.guide_window)
        if not np.all(np.isfinite(goal)):
            return self._brake(state, start, 'brake: goal out of range')
        selected = self.select_tracks(state, tracks, t_now)
        rows = self._obstacle_rows(selected)
        goal, engaged = self._guided_goal(state, goal, selected, rows)
        self._side = self._sideways_reward(state, goal, t_now)
        keys = [track.id for track, _ in selected]
        # after a failure (no previous solution) the rest of the followed plan, if any
        plan_guess = self._plan_guess(state, t_now) if self._previous is None else None
        guess = plan_guess or self._initial_guess(state, goal, rows)
        attempt = self._solve_covering(state, goal, rows, keys, guess)
        if self._guide_path is not None and ('lam_x0' in guess or plan_guess) and (
                not attempt.usable or attempt.max_slack > self.config.guide_retry_slack):
            # A failed solve, or a plan that cuts through an ellipse: also try the local
            # minimum that goes the guide's way round, keep the cheaper usable one.
            retry = self._solve_covering(state, goal, rows, keys, self._path_guess(state))
            if retry.usable and (not attempt.usable or retry.cost < attempt.cost):
                attempt = retry
        if attempt.error:
            self._previous = None
            return self._brake(state, start, f'brake: solver error ({attempt.error})'[:200],
                               n_used=len(selected))
        solver_status, iterations = attempt.solver_status, attempt.iterations
        if not attempt.usable:
            self._previous = None
            why = solver_status if attempt.finite else f'{solver_status}, non-finite solution'
            return self._brake(state, start, f'brake: solver failed ({why})',
                               n_used=len(selected), iterations=iterations,
                               solver_status=solver_status)
        self._remember(attempt, rows, keys)
        trajectory, controls = self._on_grid(attempt.w)
        force = np.clip(controls[0], -self.config.u_max, self.config.u_max)
        self.last_plan = LastPlan(t_now, requested_goal, trajectory.copy(), controls.copy(),
                                  self.config.dt, attempt.max_slack)
        return MpcResult(force=force, trajectory=trajectory.copy(), status='ok', ok=True,
                         solve_ms=1e3 * (time.perf_counter() - start), iterations=iterations,
                         n_obstacles_used=len(selected), solver_status=solver_status,
                         max_slack=attempt.max_slack, controls=controls.copy(),
                         goal_used=goal.copy(), guide_engaged=engaged,
                         nlp_slots=attempt.n_slots, resolves=attempt.resolves)

    def _on_grid(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the plan of ``w`` on the control grid: states (M+1, 4), forces (M, 2)."""
        x = w[:self._n_x].reshape(self.horizon + 1, N_STATE)
        u = w[self._n_x:self._n_x + self._n_u].reshape(self.horizon, N_INPUT)
        return self._schedule.to_grid(x, u) if self._schedule else (x, u)

    def _remember(self, attempt: 'Attempt', rows: np.ndarray, keys: Sequence) -> None:
        """Keep a usable attempt for the next warm start, the stall test and the detour side."""
        n, m = self.horizon, attempt.n_slots
        blocked = attempt.lam_g.reshape(n, N_STATE + m)[:, N_STATE:N_STATE + len(attempt.layout)]
        self._previous = {'guess': self._solution_guess(attempt, keys), 'blocked': blocked,
                          'obs': rows[attempt.layout]}

    def _solve_covering(self, state: np.ndarray, goal: np.ndarray, rows: np.ndarray,
                        keys: Sequence, guess: dict) -> 'Attempt':
        """
        Solve the smallest NLP that holds the ellipses near ``guess``, then every one it breaks.

        :mod:`ellipsoid_planner.obstacle_slots`: the ellipses within ``relevance_distance`` of
        the guess's trajectory go in the smallest NLP that holds them (free slots take the
        tracks of the warm start first, whose multipliers it has: 8 -> 7 iterations median on
        Map-5, then the next nearest); a usable plan is checked against every ellipse left
        out, and while it breaks one the NLP is solved again, warm from that plan, with them
        added, up to the NLP that holds all ``rows``. With one NLP (no
        ``obstacle_slot_counts``) all go in, in the selection's order. The returned attempt
        counts the iterations of every run.
        """
        cfg = self.config
        if len(self.slot_counts) == 1:
            # one NLP holds them all, in the selection's (perception's) order: as before
            return self._run_layout(state, goal, rows, keys, list(range(len(rows))),
                                    self.n_slots, guess)
        order, needed = relevance_order(self._on_grid(guess['x0'])[0], rows, cfg.dt,
                                        cfg.relevance_distance)
        count = slot_count(needed, self.slot_counts, self.n_slots)
        # free slots: first the tracks the warm start has duals for, then the nearest others
        warm = [int(k) for k in order[needed:] if keys[k] in guess.get('slots', {})]
        layout = grow_layout([int(k) for k in order[:needed]], warm, order, count)[:count]
        iterations, resolves = 0, 0
        while True:
            attempt = self._run_layout(state, goal, rows, keys, layout, count, guess)
            iterations += attempt.iterations
            if not attempt.usable or len(layout) >= len(rows):
                break
            left_out = [k for k in range(len(rows)) if k not in layout]
            broken = violated(self._on_grid(attempt.w)[0], rows[left_out], cfg.dt,
                              cfg.swept_collision)
            if not np.any(broken):
                break
            missed = [left_out[i] for i in np.flatnonzero(broken)]
            count = slot_count(len(layout) + len(missed), self.slot_counts, self.n_slots)
            layout = grow_layout(layout, missed, order, count)
            guess = self._solution_guess(attempt, keys)
            resolves += 1
        attempt.iterations, attempt.resolves = iterations, resolves
        return attempt

    def _run_layout(self, state: np.ndarray, goal: np.ndarray, rows: np.ndarray,
                    keys: Sequence, layout: list[int], n_slots: int, guess: dict
                    ) -> 'Attempt':
        """Solve the ``n_slots`` NLP with the ellipses ``layout`` (indices into ``rows``)."""
        n = self.horizon
        params, _ = self._slot_parameters(goal, rows, layout, n_slots)
        lbx, ubx = (bound.copy() for bound in self._bounds[n_slots])
        lbx[:N_STATE] = ubx[:N_STATE] = state
        slack_ub = ubx[self._n_x + self._n_u:].reshape(n, n_slots)
        slack_ub[:, len(layout):] = 0.0          # unused slots: no slack
        lbg = np.zeros((n, N_STATE + n_slots))
        lbg[:, N_STATE:] = 1.0
        ubg = np.zeros_like(lbg)
        ubg[:, N_STATE:] = np.inf
        cold, warm = self._solvers[n_slots]
        packed = self._pack(guess, [keys[k] for k in layout], n_slots)
        if warm is None or 'lam_g0' not in packed:
            solver, packed = cold, {'x0': packed['x0']}
        else:
            solver = warm
        bounds = {'p': params, 'lbx': lbx, 'ubx': ubx, 'lbg': lbg.ravel(), 'ubg': ubg.ravel()}
        attempt = self._run_solver(solver, bounds, packed, n_slots)
        attempt.layout, attempt.n_slots = list(layout), n_slots
        return attempt

    def _run_solver(self, solver, bounds: dict[str, np.ndarray], guess: dict[str, np.ndarray],
                    n_slots: int) -> 'Attempt':
        """Run IPOPT (or fatrop) once on the ``n_slots`` NLP; never raises."""
        try:
            solution = solver(**bounds, **guess)
            stats = solver.stats()
        except RuntimeError as error:   # CasADi raises on evaluation errors
            return Attempt(error=str(error))
        n_g = (N_STATE + n_slots) * self.horizon
        solver_status = str(stats.get('return_status', 'unknown'))
        w = np.asarray(solution['x'], dtype=float).ravel()
        lam_x = np.asarray(solution['lam_x'], dtype=float).ravel()
        lam_g = np.asarray(solution['lam_g'], dtype=float).ravel()
        finite = bool(np.all(np.isfinite(w)) and np.all(np.isfinite(lam_x))
                      and np.all(np.isfinite(lam_g)) and lam_g.size == n_g)
        slack = w[self._n_x + self._n_u:]
        return Attempt(
            solver_status=solver_status, iterations=int(stats.get('iter_count', 0)), w=w,
            lam_x=lam_x, lam_g=lam_g, finite=finite,
            usable=finite and solver_status in _SUCCESS + _ACCEPTABLE,
            cost=float(np.asarray(solution['f']).ravel()[0]),
            max_slack=float(slack.max()) if slack.size and finite else 0.0)

    def _brake(self, state: np.ndarray, start: float, status: str, n_used: int = 0,
               iterations: int = 0, solver_status: str = '') -> MpcResult:
        """Return the brake result: the brake force and a constant-deceleration rollout."""
        state = state if state.shape == (N_STATE,) else np.zeros(N_STATE)
        safe_state = np.where(np.isfinite(state), state, 0.0)
        force = self.brake_command(safe_state)
        n_grid = len(self._steps.grid_times) - 1   # the control grid's steps (= N uniform)
        trajectory = np.empty((n_grid + 1, N_STATE))
        trajectory[0] = safe_state
        controls = np.zeros((n_grid, N_INPUT))
        for i in range(n_grid):
            controls[i] = self.brake_command(trajectory[i])
            trajectory[i + 1] = self._a_d @ trajectory[i] + self._b_d @ controls[i]
        return MpcResult(force=force, trajectory=trajectory, status=status, ok=False,
                         solve_ms=1e3 * (time.perf_counter() - start), iterations=iterations,
                         n_obstacles_used=n_used, solver_status=solver_status,
                         controls=controls)
