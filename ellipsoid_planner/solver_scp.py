"""
The MPC's NLP solved by sequential convex programming (``solver: scp``), one QP per iteration.

The cost (:mod:`ellipsoid_planner.costs`: smoothed distance, quadratic forces, linear slack
penalty) is convex; the collision rows ``c(p) - ℓ²/4 + ψ s >= 1`` are not linear. Newton's step
on the Lagrangian adds ``-λ ∇²c`` (concave: IPOPT's exact Hessian, an indefinite QP for an
SQP). Here each iteration solves the convex QP of the cost's own Hessian (plus a small
proximal term ``ρ I`` that keeps it strictly convex) and the linearised rows and dynamics, a
Gauss-Newton / SCP step from the shifted warm start (after :data:`FULL_STEPS` full steps
halved until the l1 merit decreases, ``scp_line_search``), until the largest step component
is below ``scp_step_tol``. The QP keeps the NLP's stage structure (the planner writes each
collision row on the stage's predicted state, as for fatrop, and the variables are reordered
stage by stage, :func:`ellipsoid_planner.solver_fatrop.stage_order`), so HPIPM's Riccati
interior point solves it (``conic('hpipm')``, structure detected by casadi). From IPOPT's
start it can end in another local minimum (another way round an ellipse: Map-1 replay), so
closed loops differ.

:class:`ScpSolver` keeps IPOPT's calling convention and statuses, and certifies what it
returns: converged, finite, every bound and row of the *nonlinear* problem within
``feasibility_tol``, inside ``max_cpu_time`` -> ``Solve_Succeeded``; the iteration cap reached
with all of that and a largest slack of at most ``unconverged_max_slack`` ->
``Solved_To_Acceptable_Level`` (a real-time-iteration plan: feasible, not yet optimal);
anything else (a QP failure, the CPU cap, a violation) is a failed solve, so the supervisor's
fallback applies.
"""
from __future__ import annotations

import time
from typing import Sequence

import casadi as ca
from ellipsoid_planner.compiled import compiled
from ellipsoid_planner.solver_fatrop import bound_violation, CPU_CAP, INFEASIBLE, SOLVED
import numpy as np

ACCEPTABLE = 'Solved_To_Acceptable_Level'     # IPOPT's name: the planner uses such a result
QP_FAILED = 'scp_qp_failed'
SLACK_UNCONVERGED = 'scp_unconverged_slack'
# HPIPM misreads infinite bounds (every QP of the first Map-5 solve hit its iteration cap);
# a bound this far out [m, m/s, N, slack] is never active.
FAR_BOUND = 1e6
# The first QP steps are taken in full, the later ones line searched: a merit evaluation costs
# ~0.4 ms and most Map-5 solves converge in 4 full steps (line search from the first step:
# median 16.5 -> 19.4 ms); the bouncing it stops shows in the solves that need more.
FULL_STEPS = 3
QP_OPTIONS = {
    'hpipm': {'hpipm': {'mode': 'robust', 'iter_max': 50}},
    'qpoases': {'printLevel': 'none'},
    'osqp': {'osqp': {'verbose': False, 'eps_abs': 1e-6, 'eps_rel': 1e-6, 'polish': True}},
}


class ScpSolver:
    """
    An SCP solve with IPOPT's interface: ``solver(x0=..., p=..., lbx=...)``, ``stats()``.

    :param nlp: ``{x, p, f, g}`` in the planner's layout (collision rows on predicted states).
    :param order: :func:`~ellipsoid_planner.solver_fatrop.stage_order` of ``x``.
    :param slacks: the planner-layout indices of the collision slacks.
    :param options: ``qpsol`` (a :data:`QP_OPTIONS` key), ``max_iter``, ``step_tol``,
        ``proximal_weight`` (ρ), ``line_search`` and ``unconverged_max_slack``.
    :param max_cpu_time: a solve that takes longer [s] is reported as failed (checked after
        each iteration).
    :param feasibility_tol: largest bound or row violation certified as feasible.
    :param compiler: a C compiler: the derivative and merit functions are compiled and cached
        (:func:`ellipsoid_planner.compiled.compiled`); '' = casadi's virtual machine.
    """

    def __init__(self, name: str, nlp: dict, order: np.ndarray, slacks: Sequence[int],
                 options: dict, max_cpu_time: float, feasibility_tol: float,
                 compiler: str = ''):
        self._order = np.asarray(order)
        self._inverse = np.argsort(self._order)
        self._slacks = np.asarray(slacks, dtype=int)
        self._options = dict(options)
        self._max_cpu_time = max_cpu_time
        self._feasibility_tol = feasibility_tol
        x = nlp['x'][self._order.tolist()]
        hessian = ca.hessian(nlp['f'], x)[0] + options['proximal_weight'] * ca.SX.eye(x.numel())
        jacobian = ca.jacobian(nlp['g'], x)
        self._qp_data = ca.Function(f'{name}_qp_data', [x, nlp['p']], [
            nlp['f'], ca.gradient(nlp['f'], x), nlp['g'], jacobian, hessian])
        self._values = ca.Function(f'{name}_values', [x, nlp['p']], [nlp['g'], nlp['f']])
        if compiler:
            self._qp_data = compiled(self._qp_data, compiler)
            self._values = compiled(self._values, compiler)
        qpsol = options['qpsol']
        self._qp = ca.conic(f'{name}_qp', qpsol,
                            {'h': hessian.sparsity(), 'a': jacobian.sparsity()},
                            {'error_on_fail': False, **QP_OPTIONS[qpsol]})
        self._n_g = nlp['g'].numel()
        self._stats: dict = {}

    def __call__(self, p, lbx, ubx, lbg, ubg, x0, lam_x0=None, lam_g0=None) -> dict:
        """
        Solve from the primal start ``x0``; return ``x, lam_x, lam_g, f`` (planner layout).

        The duals of a start are not used: the QP's own multipliers of the last iteration are
        returned (at convergence the NLP's).
        """
        start = time.process_time()
        order = self._order
        w = np.asarray(x0, dtype=float)[order].copy()
        lbx_in, ubx_in = np.asarray(lbx, dtype=float), np.asarray(ubx, dtype=float)
        lbx, ubx = lbx_in[order], ubx_in[order]
        lbg, ubg = np.asarray(lbg, dtype=float), np.asarray(ubg, dtype=float)
        lam_x, lam_g = np.zeros_like(w), np.zeros(self._n_g)
        status, iterations = ACCEPTABLE, 0
        for iterations in range(1, self._options['max_iter'] + 1):
            step, lam_x, lam_g, here = self._qp_step(w, p, lbx, ubx, lbg, ubg)
            if step is None:
                status = QP_FAILED
                break
            length = 1.0
            if iterations > FULL_STEPS:
                length = self._step_length(w, step, p, lbg, ubg, lam_g, here)
            w = w + length * step
            if time.process_time() - start > self._max_cpu_time:
                status = CPU_CAP
                break
            # the QP's full step, not the halved one: a short step is no sign of convergence
            if np.max(np.abs(step), initial=0.0) <= self._options['step_tol']:
                status = SOLVED
                break
        g, f = (_vector(value) for value in self._values(w, p))
        result = {'x': w[self._inverse], 'lam_x': lam_x[self._inverse], 'lam_g': lam_g,
                  'f': float(f[0])}
        self._stats = {'iter_count': iterations, 'cpu_s': time.process_time() - start,
                       'return_status': self._certify(status, result['x'], g, lbx_in, ubx_in,
                                                      lbg, ubg)}
        return result

    def stats(self) -> dict:
        """Return the last solve's ``return_status``, ``iter_count`` and CPU time [s]."""
        return dict(self._stats)

    def _qp_step(self, w: np.ndarray, p, lbx, ubx, lbg, ubg) -> tuple:
        """
        Return the QP's step and multipliers at ``w`` (stage order) and ``(f, grad f, g)`` there.

        A ``None`` step: the QP failed.
        """
        f, gradient, g, jacobian, hessian = self._qp_data(w, p)
        g = _vector(g)
        here = (float(f), _vector(gradient), g)
        solution = self._qp(h=hessian, g=gradient, a=jacobian,
                            lba=np.clip(lbg - g, -FAR_BOUND, FAR_BOUND),
                            uba=np.clip(ubg - g, -FAR_BOUND, FAR_BOUND),
                            lbx=np.clip(lbx - w, -FAR_BOUND, FAR_BOUND),
                            ubx=np.clip(ubx - w, -FAR_BOUND, FAR_BOUND))
        step, lam_x, lam_g = (_vector(solution[key]) for key in ('x', 'lam_x', 'lam_a'))
        if not self._qp.stats().get('success', False) or not np.all(np.isfinite(step)):
            return None, lam_x, lam_g, here
        return step, lam_x, lam_g, here

    @staticmethod
    def _row_violation(g: np.ndarray, lbg, ubg) -> float:
        """Return the sum of the row violations of ``g`` (0: every row holds)."""
        return float(np.sum(np.maximum(lbg - g, 0.0) + np.maximum(g - ubg, 0.0)))

    def _merit(self, w: np.ndarray, p, lbg, ubg, weight: float) -> float:
        """Return the l1 merit ``f + weight * sum(row violations)`` of ``w``."""
        g, f = (_vector(value) for value in self._values(w, p))
        return float(f[0]) + weight * self._row_violation(g, lbg, ubg)

    def _step_length(self, w: np.ndarray, step: np.ndarray, p, lbg, ubg,
                     lam_g: np.ndarray, here: tuple) -> float:
        """
        Return the largest of 1, 1/2, ... whose step lowers the l1 merit enough (Armijo).

        Full steps of the linearised rows can bounce between two sides of a curved row (Map-1
        replay: 30 QPs without converging); the l1 merit with a weight above the QP's
        multipliers decreases along a strictly convex QP's step, so halving it until it does
        makes the iteration converge. ``line_search`` halvings at most (0: full steps);
        ``here`` is ``(f, grad f, g)`` at ``w``.
        """
        halvings = self._options['line_search']
        if halvings <= 0:
            return 1.0
        weight = 1.5 * float(np.max(np.abs(lam_g), initial=0.0)) + 1.0
        f, gradient, g = here
        violation = self._row_violation(g, lbg, ubg)
        merit = f + weight * violation
        slope = float(gradient @ step) - weight * violation   # directional derivative bound
        length = 1.0
        for _ in range(halvings):
            trial = self._merit(w + length * step, p, lbg, ubg, weight)
            if trial <= merit + 1e-4 * length * min(slope, 0.0):
                return length
            length *= 0.5
        return length

    def _certify(self, status: str, w: np.ndarray, g: np.ndarray, lbx: np.ndarray,
                 ubx: np.ndarray, lbg, ubg) -> str:
        """Return the status the planner sees: a success only for a certified result."""
        if status not in (SOLVED, ACCEPTABLE):
            return status
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(g))) or \
                bound_violation(w, g, lbx, ubx, lbg, ubg) > self._feasibility_tol:
            return INFEASIBLE
        slack = w[self._slacks]
        if status == ACCEPTABLE and np.max(slack, initial=0.0) > \
                self._options['unconverged_max_slack']:
            return SLACK_UNCONVERGED
        return status


def _vector(value: ca.DM) -> np.ndarray:
    """
    Return a casadi column as a flat float array, the same numbers as ``np.asarray``.

    A dense column's nonzeros are its elements, and reading them skips the dense-matrix copy
    ``np.asarray`` makes (~10 us of ~27 per vector, ~30 vectors per solve).
    """
    if value.is_dense() and value.size2() == 1:
        return np.array(value.nonzeros(), dtype=float)
    return np.asarray(value, dtype=float).ravel()
