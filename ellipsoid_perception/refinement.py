"""
Alg. 1 of the paper: merge ellipse pairs that fill their bounding box well.

A pair passes when ``(area_i + area_j) / area(OBB(E_i, E_j)) >= merge_threshold`` (eq. ratio,
``geometry.volume_ratio_pairs``: one vectorised evaluation for all pairs, no optimisation;
with ``pair_prefilter``, pairs whose cheap upper bound ``geometry.volume_ratio_upper_bounds``
is below the threshold are skipped, which never changes a merge).
Only passing pairs are replaced by the minimum-area ellipse covering their union, the SDP of
eq. (sdp2) (Boyd & Vandenberghe §8.4.1, S-procedure). With ``X = A^2`` and ``bt = A b`` of the
merged ellipse ``||A x + b|| <= 1`` and input quadratic forms ``(Aq_i, bq_i, cq_i)``::

    maximise  log det X      s.t.  tau_i >= 0,
              [[X - tau_i Aq_i,       bt - tau_i bq_i,  0  ],
               [(bt - tau_i bq_i)^T, -1 - tau_i cq_i,  bt^T],
               [0,                    bt,              -X  ]]  <= 0   (i = 1, 2)

and the merged ellipse is ``(x - c)^T X (x - c) <= 1`` with ``c = -X^-1 bt``.

Two solvers give the same optimum:

- ``'cvxpy'``: the problem written in cvxpy with ``log_det`` and solved by Clarabel, rebuilt per
  call (the readable reference, ~20 ms per merge);
- ``'clarabel'``: the same problem handed to Clarabel's own API as 8 variables
  ``[X11, X12, X22, bt1, bt2, tau1, tau2, t]``, maximising ``t <= sqrt(det X)`` (monotone in
  ``log det X``) through the 4-dimensional second-order cone
  ``((X11 + X22)/2, (X11 - X22)/2, X12, t)`` (i.e. ``X11 X22 >= X12^2 + t^2``), plus two 5x5
  PSD-triangle cones for the LMIs and a 2-dim nonnegative cone for ``tau`` (~1 ms per merge);
  with ``batch_solves`` all merges of one pass are one block-diagonal problem
  (``union_ellipses``, ~0.4 ms per merge).

Both solve in a frame centred on the pair and scaled to unit size. The result is then checked
against both inputs on their boundaries (``geometry.max_levels_on``) and inflated by the tiny
factor the solver tolerance needs; if a solver fails, the fallback is Khachiyan on boundary
samples of both inputs (also checked and inflated), logged as a warning.
"""
from __future__ import annotations

from dataclasses import dataclass
import logging

from ellipsoid_perception.config import MveeConfig, RefinementConfig
from ellipsoid_perception.free_space import Beams, free_depth
from ellipsoid_perception.geometry import (Ellipse, max_levels_on, volume_ratio_pairs,
                                           volume_ratio_upper_bounds)
from ellipsoid_perception.mvee import mvee
import numpy as np
from scipy import sparse

_LOG = logging.getLogger(__name__)
_CONTAIN_MARGIN = 1e-9           # relative inflation on top of the measured shortfall
_FALLBACK_TOLERANCE = 1e-3       # Khachiyan tolerance of the fallback (small sets: cheap)
# Relative: a pair is skipped only when its bound is this far below the threshold (rounding
# of the bound and of the OBB).
_BOUND_SLACK = 1e-9
SOLVERS = ('clarabel', 'cvxpy')


class UnionSolverError(RuntimeError):
    """The union SDP did not return a usable ellipse."""


# ---------------------------------------------------------------------- problem data
def _normalising_frame(e1: Ellipse, e2: Ellipse) -> tuple[np.ndarray, float]:
    """Return an origin [m] and scale [m] that map the pair to about the unit disc."""
    origin = 0.5 * (e1.center + e2.center)
    scale = max(float(np.linalg.norm(e.center - origin)) + e.r2 for e in (e1, e2))
    return origin, scale


def _in_frame(ellipse: Ellipse, origin: np.ndarray, scale: float) -> Ellipse:
    """Return ``ellipse`` in coordinates ``(x - origin) / scale``."""
    return Ellipse((ellipse.cx - origin[0]) / scale, (ellipse.cy - origin[1]) / scale,
                   ellipse.r1 / scale, ellipse.r2 / scale, ellipse.theta)


def _from_solution(x_matrix: np.ndarray, b_tilde: np.ndarray, origin: np.ndarray,
                   scale: float) -> Ellipse:
    """Map the SDP's ``(X, bt)`` in the unit frame back to a world ellipse."""
    if not (np.all(np.isfinite(x_matrix)) and np.all(np.isfinite(b_tilde))):
        raise UnionSolverError('non-finite solution')
    try:
        centre = -np.linalg.solve(x_matrix, b_tilde)
        unit = Ellipse.from_shape_matrix(centre, x_matrix)
    except (np.linalg.LinAlgError, ValueError) as error:
        raise UnionSolverError(f'solution is not an ellipse: {error}') from error
    return Ellipse(float(origin[0] + scale * unit.cx), float(origin[1] + scale * unit.cy),
                   unit.r1 * scale, unit.r2 * scale, unit.theta)


# ---------------------------------------------------------------------- Clarabel, direct
_N_VARS = 8                        # X11, X12, X22, bt1, bt2, tau1, tau2, t
_TAU = (5, 6)
_PSD_DIM = 5
_PSD_ROWS = _PSD_DIM * (_PSD_DIM + 1) // 2


def _svec_index(i: int, j: int) -> int:
    """
    Row of entry (i, j) of a 5x5 symmetric matrix in Clarabel's triangle vector.

    Clarabel stacks the upper triangle column by column, off-diagonals scaled by sqrt(2).
    """
    row, col = min(i, j), max(i, j)
    return col * (col + 1) // 2 + row


def _svec_add(vector: np.ndarray, i: int, j: int, value: float) -> None:
    """Add ``value`` at symmetric entries (i, j) and (j, i) of an svec'd matrix."""
    vector[_svec_index(i, j)] += value if i == j else np.sqrt(2.0) * value


def _lmi_static_columns() -> np.ndarray:
    """
    Return svec of ``dF/dx_k`` for the input-independent variables X and bt, (15, 8).

    ``F`` is the 5x5 LMI matrix of the module docstring (rows/cols: X block 0-1, scalar 2,
    the -X block 3-4); the constraint ``F <= 0`` is given to Clarabel as ``-F`` in the PSD cone,
    i.e. ``s = b - A x`` with ``A[:, k] = svec(dF/dx_k)`` and ``b = svec(-F_const)``.
    """
    columns = np.zeros((_PSD_ROWS, _N_VARS))
    for var, entries in ((0, [(0, 0, 1.0), (3, 3, -1.0)]),
                         (1, [(0, 1, 1.0), (3, 4, -1.0)]),
                         (2, [(1, 1, 1.0), (4, 4, -1.0)]),
                         (3, [(0, 2, 1.0), (2, 3, 1.0)]),
                         (4, [(1, 2, 1.0), (2, 4, 1.0)])):
        for i, j, value in entries:
            _svec_add(columns[:, var], i, j, value)
    return columns


_LMI_STATIC = _lmi_static_columns()
_LMI_CONST = np.zeros(_PSD_ROWS)
_svec_add(_LMI_CONST, 2, 2, 1.0)          # b = svec(-F_const), F_const has -1 at (2, 2)


def _cone_rows_head() -> np.ndarray:
    """Rows of ``A`` for tau >= 0 (nonnegative cone) and the sqrt-det SOC, (6, 8)."""
    head = np.zeros((6, _N_VARS))
    head[0, _TAU[0]] = -1.0
    head[1, _TAU[1]] = -1.0
    head[2, 0], head[2, 2] = -0.5, -0.5      # (X11 + X22) / 2
    head[3, 0], head[3, 2] = -0.5, 0.5       # (X11 - X22) / 2
    head[4, 1] = -1.0                        # X12
    head[5, 7] = -1.0                        # t
    return head


_HEAD = _cone_rows_head()


def _lmi_block(aq: np.ndarray, bq: np.ndarray, cq: float, tau_column: int) -> np.ndarray:
    """Return the (15, 8) rows of ``A`` for one input's LMI."""
    block = _LMI_STATIC.copy()
    column = np.zeros(_PSD_ROWS)
    _svec_add(column, 0, 0, -aq[0, 0])
    _svec_add(column, 0, 1, -aq[0, 1])
    _svec_add(column, 1, 1, -aq[1, 1])
    _svec_add(column, 0, 2, -bq[0])
    _svec_add(column, 1, 2, -bq[1])
    _svec_add(column, 2, 2, -cq)
    block[:, tau_column] = column
    return block


def _solve_clarabel(u1: Ellipse, u2: Ellipse) -> tuple[np.ndarray, np.ndarray]:
    """Solve the union SDP for two unit-frame ellipses with Clarabel's API; return (X, bt)."""
    import clarabel

    rows = [_HEAD]
    for ellipse, tau_column in zip((u1, u2), _TAU):
        rows.append(_lmi_block(*ellipse.quadratic_form(), tau_column))
    a_matrix = sparse.csc_matrix(np.vstack(rows))
    b_vector = np.concatenate((np.zeros(6), _LMI_CONST, _LMI_CONST))
    q_vector = np.zeros(_N_VARS)
    q_vector[7] = -1.0                                  # maximise t
    cones = [clarabel.NonnegativeConeT(2), clarabel.SecondOrderConeT(4),
             clarabel.PSDTriangleConeT(_PSD_DIM), clarabel.PSDTriangleConeT(_PSD_DIM)]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(sparse.csc_matrix((_N_VARS, _N_VARS)), q_vector,
                                    a_matrix, b_vector, cones, settings)
    solution = solver.solve()
    if solution.status not in (clarabel.SolverStatus.Solved,
                               clarabel.SolverStatus.AlmostSolved):
        raise UnionSolverError(f'Clarabel status {solution.status}')
    x = np.asarray(solution.x, dtype=float)
    return np.array([[x[0], x[1]], [x[1], x[2]]]), x[3:5].copy()


_TAU_ENTRIES = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))   # (Aq, bq, cq) entries
_TAU_ROWS = np.array([_svec_index(i, j) for i, j in _TAU_ENTRIES])
_TAU_SCALE = np.array([1.0 if i == j else np.sqrt(2.0) for i, j in _TAU_ENTRIES])
_ROWS_PER_PAIR = 6 + 2 * _PSD_ROWS


def _pair_rows(u1: Ellipse, u2: Ellipse) -> np.ndarray:
    """Return the dense (36, 8) rows of ``A`` of one pair: ``_HEAD`` and both LMI blocks."""
    rows = np.vstack((_HEAD, _LMI_STATIC, _LMI_STATIC))
    for block, (ellipse, tau_column) in enumerate(zip((u1, u2), _TAU)):
        aq, bq, cq = ellipse.quadratic_form()
        values = np.array([aq[0, 0], aq[0, 1], aq[1, 1], bq[0], bq[1], cq])
        rows[6 + block * _PSD_ROWS + _TAU_ROWS, tau_column] = -values * _TAU_SCALE
    return rows


def _solve_clarabel_many(unit_pairs: list[tuple[Ellipse, Ellipse]]
                         ) -> list[tuple[np.ndarray, np.ndarray]]:
    """
    Solve several union SDPs as one block-diagonal Clarabel problem; ``(X, bt)`` each.

    The problems share no variable, so maximising the sum of the ``t``s maximises each: the
    same optimum as ``_solve_clarabel`` per pair (to solver tolerance), for one solver set-up
    and one interior-point run per refinement pass instead of one per merge.
    """
    import clarabel

    count = len(unit_pairs)
    blocks = np.stack([_pair_rows(u1, u2) for u1, u2 in unit_pairs])      # (k, 36, 8)
    pair, row, col = np.nonzero(blocks)
    a_matrix = sparse.csc_matrix(
        (blocks[pair, row, col], (pair * _ROWS_PER_PAIR + row, pair * _N_VARS + col)),
        shape=(count * _ROWS_PER_PAIR, count * _N_VARS))
    b_vector = np.tile(np.concatenate((np.zeros(6), _LMI_CONST, _LMI_CONST)), count)
    q_vector = np.tile(np.eye(_N_VARS)[7] * -1.0, count)                  # maximise sum t
    cones = [clarabel.NonnegativeConeT(2), clarabel.SecondOrderConeT(4),
             clarabel.PSDTriangleConeT(_PSD_DIM), clarabel.PSDTriangleConeT(_PSD_DIM)] * count
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(sparse.csc_matrix((count * _N_VARS, count * _N_VARS)),
                                    q_vector, a_matrix, b_vector, cones, settings)
    solution = solver.solve()
    if solution.status not in (clarabel.SolverStatus.Solved,
                               clarabel.SolverStatus.AlmostSolved):
        raise UnionSolverError(f'Clarabel status {solution.status}')
    x = np.asarray(solution.x, dtype=float).reshape(count, _N_VARS)
    return [(np.array([[v[0], v[1]], [v[1], v[2]]]), v[3:5].copy()) for v in x]


# ---------------------------------------------------------------------- cvxpy reference
def _solve_cvxpy(u1: Ellipse, u2: Ellipse) -> tuple[np.ndarray, np.ndarray]:
    """Solve the union SDP as written in the paper, with cvxpy + Clarabel; return (X, bt)."""
    import cvxpy as cp

    x_matrix = cp.Variable((2, 2), symmetric=True)
    b_tilde = cp.Variable((2, 1))
    tau = cp.Variable(2, nonneg=True)
    constraints = []
    for index, ellipse in enumerate((u1, u2)):
        aq, bq, cq = ellipse.quadratic_form()
        offset = b_tilde - tau[index] * bq.reshape(2, 1)
        lmi = cp.bmat([
            [x_matrix - tau[index] * aq, offset, np.zeros((2, 2))],
            [offset.T, cp.reshape(-1.0 - tau[index] * cq, (1, 1), order='C'), b_tilde.T],
            [np.zeros((2, 2)), b_tilde, -x_matrix]])
        constraints.append(0.5 * (lmi + lmi.T) << 0)
    problem = cp.Problem(cp.Maximize(cp.log_det(x_matrix)), constraints)
    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as error:
        raise UnionSolverError(f'cvxpy: {error}') from error
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or x_matrix.value is None:
        raise UnionSolverError(f'cvxpy status {problem.status}')
    return np.asarray(x_matrix.value), np.asarray(b_tilde.value).reshape(2)


# ---------------------------------------------------------------------- public API
def ensure_contains(outer: Ellipse, inners: list[Ellipse], samples: int = 64) -> Ellipse:
    """
    Return ``outer`` grown about its centre just enough to contain every inner ellipse.

    Always grown by a tiny margin too: ``1e-9`` for the boundary search plus the rounding of
    levels computed at large coordinates (``1e-15 |c| / r1``, e.g. 2e-9 at 1e6 m).
    """
    return _inflated(outer, float(max_levels_on(inners, outer, samples).max()))


def _inflated(outer: Ellipse, worst: float) -> Ellipse:
    """Return ``outer`` grown so the inner ellipse whose largest level is ``worst`` fits."""
    if not np.isfinite(worst):
        raise UnionSolverError('containment check is not finite')
    margin = _CONTAIN_MARGIN + 1e-15 * float(np.abs(outer.center).max()) / outer.r1
    return outer.scaled(np.sqrt(max(worst, 1.0)) * (1.0 + margin))


def fallback_union(e1: Ellipse, e2: Ellipse, samples: int = 64,
                   tolerance: float = _FALLBACK_TOLERANCE) -> Ellipse:
    """
    Return Khachiyan's ellipse of boundary samples of both inputs, inflated to contain them.

    :param samples: boundary samples per ellipse.
    :param tolerance: Khachiyan tolerance (small point set, so a tight one is cheap).
    """
    points = np.vstack((e1.boundary(samples), e2.boundary(samples)))
    config = MveeConfig(tolerance=tolerance, max_iter=10000, hull_directions=0,
                        min_semi_axis=min(e1.r1, e2.r1))
    return ensure_contains(mvee(points, config), [e1, e2], samples)


def union_ellipse(e1: Ellipse, e2: Ellipse, solver: str = 'clarabel',
                  samples: int = 64) -> Ellipse:
    """
    Return the minimum-area ellipse containing both ellipses (eq. sdp2).

    Falls back to ``fallback_union`` (with a logged warning) if the solver fails.

    :param solver: ``'clarabel'`` (direct API) or ``'cvxpy'`` (reference).
    :param samples: boundary samples per input for the containment check.
    """
    if solver not in SOLVERS:
        raise ValueError(f'solver must be one of {SOLVERS}, got {solver!r}')
    origin, scale = _normalising_frame(e1, e2)
    u1, u2 = _in_frame(e1, origin, scale), _in_frame(e2, origin, scale)
    try:
        solve = _solve_clarabel if solver == 'clarabel' else _solve_cvxpy
        merged = _from_solution(*solve(u1, u2), origin, scale)
        return ensure_contains(merged, [e1, e2], samples)
    except (UnionSolverError, ValueError, ArithmeticError) as error:
        _LOG.warning('union SDP (%s) failed: %s; using Khachiyan on boundary samples',
                     solver, error)
        return fallback_union(e1, e2, samples)


def candidate_pairs(ellipses: list[Ellipse], config: RefinementConfig
                    ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the index pairs whose ratio can reach the threshold.

    The pairs are ``(first, second)``, ``first < second`` in ``np.triu_indices`` order.
    With ``config.pair_prefilter`` the pairs whose ``volume_ratio_upper_bounds`` is below
    the threshold are left out: they cannot pass, so the merges are the same.
    """
    first, second = np.triu_indices(len(ellipses), k=1)
    if config.pair_prefilter and first.size:
        bounds = volume_ratio_upper_bounds(ellipses, first, second)
        keep = bounds >= config.merge_threshold * (1.0 - _BOUND_SLACK)
        first, second = first[keep], second[keep]
    return first, second


def _raw_unions(pairs: list[tuple[Ellipse, Ellipse]], solver: str, batch: bool
                ) -> list[Ellipse | None]:
    """
    Return each pair's SDP optimum, not yet checked for containment.

    None: no usable solution. With ``batch`` and Clarabel, one block-diagonal solve for all
    pairs; if that fails as a whole, the pairs are solved one by one.
    """
    frames = [_normalising_frame(e1, e2) for e1, e2 in pairs]
    units = [(_in_frame(e1, *frame), _in_frame(e2, *frame))
             for (e1, e2), frame in zip(pairs, frames)]
    solutions: list[tuple[np.ndarray, np.ndarray] | None] | None = None
    if batch and solver == 'clarabel' and len(pairs) > 1:
        try:
            solutions = list(_solve_clarabel_many(units))
        except (UnionSolverError, ValueError, ArithmeticError) as error:
            _LOG.warning('batched union SDP of %d pairs failed: %s; solving them one by one',
                         len(pairs), error)
    if solutions is None:
        solve = _solve_clarabel if solver == 'clarabel' else _solve_cvxpy
        solutions = []
        for u1, u2 in units:
            try:
                solutions.append(solve(u1, u2))
            except (UnionSolverError, ValueError, ArithmeticError) as error:
                _LOG.warning('union SDP (%s) failed: %s', solver, error)
                solutions.append(None)
    merged: list[Ellipse | None] = []
    for (origin, scale), solution in zip(frames, solutions):
        try:
            merged.append(None if solution is None
                          else _from_solution(*solution, origin, scale))
        except (UnionSolverError, ValueError, ArithmeticError):
            merged.append(None)
    return merged


def union_ellipses(pairs: list[tuple[Ellipse, Ellipse]], solver: str = 'clarabel',
                   samples: int = 64, batch: bool = True, cache: 'UnionCache | None' = None
                   ) -> list[Ellipse]:
    """
    Return ``union_ellipse`` of each pair; with ``batch`` and Clarabel, one solve for all.

    With a ``cache``, a pair congruent to one merged in the previous frame takes that frame's
    optimum moved rigidly instead of a solve (:class:`UnionCache`). Every result, solved or
    reused, is checked against both inputs and inflated as needed (boundary searches in one
    go). A pair without a usable solution is redone with ``union_ellipse`` (which has its own
    Khachiyan fallback).
    """
    if solver not in SOLVERS:
        raise ValueError(f'solver must be one of {SOLVERS}, got {solver!r}')
    raw: list[Ellipse | None] = [cache.lookup(e1, e2) if cache is not None else None
                                 for e1, e2 in pairs]
    todo = [k for k, ellipse in enumerate(raw) if ellipse is None]
    if todo:
        for k, ellipse in zip(todo, _raw_unions([pairs[k] for k in todo], solver, batch)):
            raw[k] = ellipse
    if cache is not None:
        for pair, ellipse in zip(pairs, raw):
            if ellipse is not None:
                cache.store(*pair, ellipse)
    merged: list[Ellipse | None] = list(raw)
    solved = [k for k, ellipse in enumerate(raw) if ellipse is not None]
    if solved:
        inners = [e for k in solved for e in pairs[k]]
        worst = max_levels_on(inners, [raw[k] for k in solved for _ in range(2)],
                              samples).reshape(-1, 2).max(axis=1)
        for k, level in zip(solved, worst):
            try:
                merged[k] = _inflated(raw[k], float(level))
            except UnionSolverError:
                merged[k] = None
    return [ellipse if ellipse is not None else union_ellipse(*pair, solver, samples)
            for ellipse, pair in zip(merged, pairs)]


class UnionCache:
    """
    The previous frame's union optima, reused when a pair comes back congruent.

    The union SDP commutes with rigid motions: if two input ellipses have the same semi-axes
    and the same pose relative to each other as a pair merged one frame earlier (a rigid
    obstacle seen again with the same partition into clusters, which the warm-started VB-GMM
    and the equivariant Khachiyan iteration produce), the optimum is that frame's optimum moved
    along. Shapes and relative poses must agree to ``tolerance`` (relative; a partition that
    differs by one point changes them by ~1e-2, rounding by ~1e-12), and the moved optimum is
    checked for containment like a solved one. Entries live one frame: call
    :meth:`next_frame` between frames.

    The key is taken in the first ellipse's frame (origin at its centre, x along its major
    axis). A pair whose angle wrapped at 0/pi, or a near-circular first ellipse, simply misses.
    """

    def __init__(self, tolerance: float = 1e-6) -> None:
        self.tolerance = tolerance
        self.hits = 0
        self.misses = 0
        self.clear()

    @staticmethod
    def _in_frame_of(e1: Ellipse, x: float, y: float) -> tuple[float, float]:
        """World point (x, y) [m] in ``e1``'s frame (origin its centre, x its major axis)."""
        c, s = np.cos(e1.theta), np.sin(e1.theta)
        dx, dy = x - e1.cx, y - e1.cy
        return c * dx + s * dy, -s * dx + c * dy

    @classmethod
    def _key(cls, e1: Ellipse, e2: Ellipse) -> np.ndarray:
        return np.array([e1.r1, e1.r2, e2.r1, e2.r2, *cls._in_frame_of(e1, e2.cx, e2.cy),
                         (e2.theta - e1.theta) % np.pi])

    def lookup(self, e1: Ellipse, e2: Ellipse) -> Ellipse | None:
        """Return the moved optimum of a congruent pair of the previous frame, or None."""
        keys, values = self._previous
        if keys.shape[0]:
            for first, second in ((e1, e2), (e2, e1)):
                key = self._key(first, second)
                error = np.abs(keys - key) / (1.0 + np.abs(key))
                match = np.flatnonzero(error.max(axis=1) <= self.tolerance)
                if match.size:
                    self.hits += 1
                    return self._moved(first, values[match[0]])
        self.misses += 1
        return None

    def store(self, e1: Ellipse, e2: Ellipse, union: Ellipse) -> None:
        """Remember ``union`` (the raw optimum) of the pair for the next frame."""
        self._keys.append(self._key(e1, e2))
        self._values.append(np.array([*self._in_frame_of(e1, union.cx, union.cy), union.r1,
                                      union.r2, union.theta - e1.theta]))

    def next_frame(self) -> None:
        """Make this frame's unions the ones to reuse; forget older ones."""
        if self._keys:
            self._previous = (np.array(self._keys), np.array(self._values))
        else:
            self._previous = (np.zeros((0, 7)), np.zeros((0, 5)))
        self._keys, self._values = [], []

    def clear(self) -> None:
        """Forget everything (the tracker was reset, time jumped)."""
        self._keys, self._values = [], []
        self.next_frame()

    @staticmethod
    def _moved(first: Ellipse, value: np.ndarray) -> Ellipse:
        c, s = np.cos(first.theta), np.sin(first.theta)
        x, y, r1, r2, theta = value
        return Ellipse(float(first.cx + c * x - s * y), float(first.cy + s * x + c * y),
                       float(r1), float(r2), float((theta + first.theta) % np.pi))


def _group_key(first: list[int], second: list[int]) -> frozenset[int]:
    return frozenset(first) | frozenset(second)


@dataclass
class RefinementResult:
    """Refined ellipses and, for each, the indices of the input ellipses it covers."""

    ellipses: list[Ellipse]
    groups: list[list[int]]
    n_merges: int = 0
    n_passes: int = 0
    n_rejected: int = 0     # merges undone by the union-fill or the free-space check
    n_free_space_rejected: int = 0   # of those, by the free-space check (beams crossed it)


def refine_groups(ellipses: list[Ellipse], config: RefinementConfig | None = None,
                  cache: UnionCache | None = None, beams: Beams | None = None
                  ) -> RefinementResult:
    """
    Run Alg. 1 and keep track of which inputs each output covers.

    One pass evaluates the ratio of every candidate pair at once and merges passing pairs best
    ratio first, each ellipse at most once per pass (Alg. 1 walks pairs in index order, but
    cluster indices are arbitrary; the best-first order makes the result independent of them).
    Passes
    repeat until the count stops changing or ``max_passes``. ``cache`` (kept by the caller
    across frames) lets congruent pairs of the previous frame skip their SDP. ``beams`` (the
    frame's laser beams) enable the free-space check (:func:`_bridges_free_space`).
    """
    config = config if config is not None else RefinementConfig()
    current = list(ellipses)
    groups = [[index] for index in range(len(current))]
    rejected: set[frozenset[int]] = set()
    result = RefinementResult(current, groups)
    if not config.enabled:
        return result
    for _ in range(int(config.max_passes)):
        if len(current) < 2:
            break
        result.n_passes += 1
        first, second = candidate_pairs(current, config)
        values = volume_ratio_pairs(current, first, second)
        passing = np.flatnonzero(values >= config.merge_threshold)
        if passing.size == 0:
            break
        used: set[int] = set()
        chosen_index: list[tuple[int, int]] = []
        for pair in passing[np.argsort(-values[passing], kind='stable')]:
            i, j = int(first[pair]), int(second[pair])
            if i in used or j in used or _group_key(groups[i], groups[j]) in rejected:
                continue
            used.update((i, j))
            chosen_index.append((i, j))
        if not chosen_index:
            break
        chosen = [(current[i], current[j]) for i, j in chosen_index]
        merged_ellipses = union_ellipses(chosen, config.solver, config.boundary_samples,
                                         config.batch_solves, cache)
        accepted = []
        for (e1, e2), (i, j), merged in zip(chosen, chosen_index, merged_ellipses):
            fill = (e1.area + e2.area) / merged.area
            bridges = _bridges_free_space(merged, beams, config)
            if fill < config.union_fill_threshold or bridges:
                rejected.add(_group_key(groups[i], groups[j]))
                used.difference_update((i, j))
                result.n_rejected += 1
                result.n_free_space_rejected += int(bridges)
            else:
                accepted.append((merged, groups[i] + groups[j]))
        keep = [k for k in range(len(current)) if k not in used]
        current = [current[k] for k in keep] + [m for m, _ in accepted]
        groups = [groups[k] for k in keep] + [g for _, g in accepted]
        result.n_merges += len(accepted)
    result.ellipses, result.groups = current, groups
    return result


def _bridges_free_space(union: Ellipse, beams: Beams | None, config: RefinementConfig
                        ) -> bool:
    """
    Tell whether a merged ellipse covers free space the beams saw this frame.

    The beams' free space reaches deeper than ``free_space_depth_m`` into it
    (:func:`~ellipsoid_perception.free_space.free_depth`); never without beams or with the
    check off.
    """
    limit = config.free_space_depth_m
    return beams is not None and limit > 0.0 and free_depth(union, beams) > limit


def refine(ellipses: list[Ellipse], config: RefinementConfig | None = None) -> list[Ellipse]:
    """Return the ellipses after Alg. 1 (merging pairs whose volume ratio passes)."""
    return refine_groups(ellipses, config).ellipses
