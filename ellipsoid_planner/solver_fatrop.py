"""
The MPC's NLP solved by fatrop, the structure-exploiting interior-point solver in the wheel.

IPOPT factorises the whole KKT system with MUMPS; fatrop solves the same interior-point steps
with a Riccati recursion over the horizon, which needs the NLP in optimal-control form:
variables stage by stage ``x_0, u_0, x_1, u_1, ..., x_N`` and, per stage, the dynamics
``x_{k+1} - F(x_k, u_k) = 0`` and path constraints on ``(x_k, u_k)`` only. CasADi detects that
structure (``structure_detection: auto``) from the sparsity and the ``equality`` flags.

:class:`ellipsoid_planner.mpc.MpcPlanner` writes each stage's collision constraint on the
predicted state ``A_d x_k + B_d u_k`` (equal to ``x_{k+1}`` on the dynamics) with the stage's
forces and slacks as its controls, so the problem is the same as IPOPT's. :class:`FatropSolver`
keeps IPOPT's calling convention (variables ``X, U, S`` block by block, the same ``g``) by
permuting, so the planner's warm start and checks do not care which solver ran.

A result is only reported as solved when fatrop says so and, checked here, every bound and
constraint holds within ``feasibility_tol`` and every value is finite: a result the planner
cannot certify becomes a failed solve, and the supervisor's fallback applies. Nothing is
compiled: CasADi evaluates the SX functions in its virtual machine.
"""
from __future__ import annotations

import time
from typing import Sequence

import casadi as ca
import numpy as np

SOLVED = 'Solve_Succeeded'          # IPOPT's name, so the planner's status checks apply
CPU_CAP = 'Maximum_CpuTime_Exceeded'
INFEASIBLE = 'Infeasible_Result'
# Largest bound or constraint violation [m², m/s, N; the constraints are O(1)] a fatrop result
# may have to count as solved; IPOPT's own default constr_viol_tol is 1e-4.
FEASIBILITY_TOL = 1e-4


def stage_order(n_state: int, n_input: int, n_slack: int, horizon: int) -> np.ndarray:
    """
    Return the permutation from the planner's ``X, U, S`` layout to fatrop's stage order.

    ``w_stage = w_planner[order]``: stage ``k`` holds ``x_k`` (n_state), ``u_k`` (n_input) and
    the slacks ``s_k`` (n_slack) of its collision rows, then ``x_N`` alone.
    """
    n_x = n_state * (horizon + 1)
    n_u = n_input * horizon
    rows = []
    for k in range(horizon):
        rows.append(n_state * k + np.arange(n_state))
        rows.append(n_x + n_input * k + np.arange(n_input))
        rows.append(n_x + n_u + n_slack * k + np.arange(n_slack))
    rows.append(n_state * horizon + np.arange(n_state))
    return np.concatenate(rows)


def bound_violation(w: np.ndarray, g: np.ndarray, lbx, ubx, lbg, ubg) -> float:
    """Return the largest violation of ``lbx <= w <= ubx`` and ``lbg <= g <= ubg`` (0: none)."""
    parts = [np.asarray(lbx) - w, w - np.asarray(ubx), np.asarray(lbg) - g,
             g - np.asarray(ubg)]
    return float(max(np.max(part, initial=0.0) for part in parts))


class FatropSolver:
    """
    A fatrop ``nlpsol`` with IPOPT's interface: ``solver(x0=..., p=..., lbx=...)``, ``stats()``.

    :param nlp: ``{x, p, f, g}`` with ``x`` in the planner's layout and ``g`` stage-major
        (dynamics rows then path rows, per stage).
    :param order: :func:`stage_order` of ``x``.
    :param equality: per row of ``g``, whether it is a dynamics equality.
    :param options: fatrop options (``{'tol': ..., 'max_iter': ...}``).
    :param max_cpu_time: a solve that took longer than this CPU time [s] is reported as failed
        (fatrop has no cap of its own: the check comes after the solve).
    :param feasibility_tol: largest bound or constraint violation certified as feasible.
    """

    def __init__(self, name: str, nlp: dict, order: np.ndarray, equality: Sequence[bool],
                 options: dict, max_cpu_time: float, feasibility_tol: float):
        self._order = np.asarray(order)
        self._inverse = np.argsort(self._order)
        staged = {'x': nlp['x'][self._order.tolist()], 'p': nlp['p'], 'f': nlp['f'],
                  'g': nlp['g']}
        self._solver = ca.nlpsol(name, 'fatrop', staged, {
            'structure_detection': 'auto', 'equality': list(equality), 'print_time': False,
            'fatrop': {'print_level': 0, **options}})
        self._g = ca.Function(f'{name}_g', [nlp['x'], nlp['p']], [nlp['g']])
        self._max_cpu_time = max_cpu_time
        self._feasibility_tol = feasibility_tol
        self._stats: dict = {}

    def __call__(self, p, lbx, ubx, lbg, ubg, x0, lam_x0=None, lam_g0=None) -> dict:
        """Solve; return ``x, lam_x, lam_g, f`` in the planner's layout (raises like nlpsol)."""
        order = self._order
        args = {'p': p, 'lbg': lbg, 'ubg': ubg, 'x0': np.asarray(x0)[order],
                'lbx': np.asarray(lbx)[order], 'ubx': np.asarray(ubx)[order]}
        if lam_x0 is not None:
            args['lam_x0'] = np.asarray(lam_x0)[order]
        if lam_g0 is not None:
            args['lam_g0'] = lam_g0
        start = time.process_time()
        solution = self._solver(**args)
        cpu_s = time.process_time() - start
        w = np.asarray(solution['x'], dtype=float).ravel()[self._inverse]
        lam_x = np.asarray(solution['lam_x'], dtype=float).ravel()[self._inverse]
        stats = self._solver.stats()
        self._stats = {'iter_count': int(stats.get('iter_count', 0)), 'cpu_s': cpu_s,
                       'return_status': self._status(stats, cpu_s, w, p, lbx, ubx, lbg, ubg)}
        return {'x': w, 'lam_x': lam_x, 'lam_g': solution['lam_g'], 'f': solution['f']}

    def stats(self) -> dict:
        """Return the last solve's ``return_status``, ``iter_count`` and CPU time [s]."""
        return dict(self._stats)

    def violation(self, w: np.ndarray, p, lbx, ubx, lbg, ubg) -> float:
        """Return the largest bound or constraint violation of ``w`` (planner layout)."""
        return bound_violation(w, np.asarray(self._g(w, p), dtype=float).ravel(),
                               lbx, ubx, lbg, ubg)

    def _status(self, stats: dict, cpu_s: float, w: np.ndarray, p, lbx, ubx, lbg, ubg) -> str:
        """Return :data:`SOLVED` only for a finite, feasible, converged, in-time result."""
        if not stats.get('success', False):
            return f"fatrop_{stats.get('unified_return_status', stats.get('return_status'))}"
        if cpu_s > self._max_cpu_time:
            return CPU_CAP
        if not np.all(np.isfinite(w)) or self.violation(w, p, lbx, ubx, lbg, ubg) > \
                self._feasibility_tol:
            return INFEASIBLE
        return SOLVED
