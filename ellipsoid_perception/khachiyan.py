"""
Khachiyan's algorithm for the minimum-volume enclosing ellipse of a point set (eq. (sdp)).

The paper solves its eq. (sdp), ``min_{A, b} (det A)^(1/n)`` subject to ``||A v + b|| <= 1`` for
every point ``v`` of a cluster, with Khachiyan's algorithm (Khachiyan 1996) to the tolerance
``e_khachiyan`` = 0.05 of Table I. It works on weights ``u`` over the points lifted to
``q = [x; 1]``; each step moves weight towards the point farthest in the metric of the current
weighted scatter ``X(u) = sum_i u_i q_i q_i^T``, and the ellipse is read off the final weights.

Three implementations of the same iterates, checked against each other in the tests:

- :func:`khachiyan`: the plain loop on one point set, written to be read against the
  algorithm (Moshtagh's ``MinVolEllipse`` form, the usual reading of the paper's tolerance);
- :func:`khachiyan_batch`: many sets in lock-step, the lifted distances in closed-form 2x2
  algebra (the per-cluster pipeline of :mod:`ellipsoid_perception.mvee` uses it);
- :func:`khachiyan_rank_one`: the same lock-step loop updating ``X(u)^-1`` by rank one
  (Sherman-Morrison) instead of recomputing it (the default, vectorised pipeline).

Each takes the ``'plain'`` stopping rule (weight update ``||u_new - u|| < tol``) or
``'away-steps'`` (Wolfe-Atwood away steps, Todd & Yildirim 2007: stop when every lifted distance
is ``<= (d + 1)(1 + tol)``, which bounds the area of the rescaled ellipse by ``(1 + tol)^((d +
1) / 2)`` times the optimum).
"""
from __future__ import annotations

from ellipsoid_perception.numpy_direct import einsum
import numpy as np

_DIM = 2                       # d: the points are 2-D, lifted to d + 1 = 3
_ANY, _ALL = np.logical_or.reduce, np.logical_and.reduce   # .any() / .all() without wrappers
_REFRESH_EVERY = 50            # rank-one Khachiyan: exact distances every this many steps
_VARIANTS = ('plain', 'away-steps')


def _check_variant(variant: str) -> None:
    if variant not in _VARIANTS:
        raise ValueError(f"variant must be 'plain' or 'away-steps', got {variant!r}")


def khachiyan(points: np.ndarray, tol: float = 0.05, max_iter: int = 1000,
              variant: str = 'plain') -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``(centre, M)`` of Khachiyan's approximate MVEE ``(x - c)^T M (x - c) <= 1``.

    The plain loop, with ``d = 2``, ``n`` points ``p_i`` and ``Q = [p_1 .. p_n; 1 .. 1]``:

    1. ``u_i = 1 / n``;
    2. ``X = Q diag(u) Q^T`` and ``g_i = q_i^T X^-1 q_i`` (the lifted distances);
    3. ``j = argmax_i g_i`` and the step ``s = (g_j - d - 1) / ((d + 1)(g_j - 1))``;
    4. ``u_new = (1 - s) u + s e_j``; repeat from 2 until ``||u_new - u|| < tol``;
    5. ``c = P u`` and ``M = (P diag(u) P^T - c c^T)^-1 / d`` (``P`` the points, 2 x n).

    With ``variant='away-steps'`` step 3 may instead take weight off the nearest point that has
    some (``s < 0``, when that gains more), and the loop stops before a step once every
    ``g_i <= (d + 1)(1 + tol)``. Not rescaled: at a loose ``tol`` some points lie outside
    (``mvee`` fixes that).

    :param points: (n, 2) points spanning the plane, ideally centred and whitened.
    :param tol: the stopping tolerance, see ``variant``.
    :param max_iter: iteration cap.
    :param variant: ``'plain'`` or ``'away-steps'`` (module docstring).
    :raises numpy.linalg.LinAlgError: if the scatter matrix is singular (collinear points).
    """
    _check_variant(variant)
    plane = np.asarray(points, dtype=float).reshape(-1, _DIM).T            # P (2, n)
    n = plane.shape[1]
    lifted = np.vstack((plane, np.ones(n)))                                # Q (3, n)
    dim = _DIM + 1.0
    weights = np.full(n, 1.0 / n)
    for _ in range(int(max_iter)):
        scatter = (lifted * weights) @ lifted.T                            # X(u) (3, 3)
        if not np.linalg.det(scatter) > 0.0:
            raise np.linalg.LinAlgError('Khachiyan scatter matrix is singular')
        distances = einsum('in,in->n', lifted, np.linalg.solve(scatter, lifted))
        target = int(np.argmax(distances))
        step = (distances[target] - dim) / (dim * (distances[target] - 1.0))
        if variant == 'away-steps':
            if distances[target] <= dim * (1.0 + tol):
                break
            near = int(np.argmin(np.where(weights > 0.0, distances, np.inf)))
            if distances[target] / dim - 1.0 < 1.0 - distances[near] / dim:
                target = near
                step = -min((dim - distances[near]) / (dim * (distances[near] - 1.0)),
                            weights[near] / (1.0 - weights[near]))
        new_weights = (1.0 - step) * weights
        new_weights[target] += step
        np.maximum(new_weights, 0.0, out=new_weights)
        change = float(np.linalg.norm(new_weights - weights))
        weights = new_weights
        if variant == 'plain' and change < tol:
            break
    centre = plane @ weights
    shape = np.linalg.inv((plane * weights) @ plane.T - np.outer(centre, centre)) / _DIM
    return centre, shape


def _lifted_distances(px: np.ndarray, py: np.ndarray, weights: np.ndarray
                      ) -> tuple[np.ndarray, ...]:
    """
    Return ``q^T X(u)^-1 q`` per point and the weighted centre and scatter, per set.

    With ``q = [p; 1]`` and ``X(u) = sum u q q^T``, block inversion gives
    ``q^T X^-1 q = 1 + (p - c)^T S^-1 (p - c)`` with ``c = sum u p`` and
    ``S = sum u p p^T - c c^T``: closed-form 2x2 algebra on (sets, points) arrays.
    """
    cx = einsum('cn,cn->c', weights, px)
    cy = einsum('cn,cn->c', weights, py)
    dx, dy = px - cx[:, None], py - cy[:, None]
    sxx = einsum('cn,cn,cn->c', weights, dx, dx)
    sxy = einsum('cn,cn,cn->c', weights, dx, dy)
    syy = einsum('cn,cn,cn->c', weights, dy, dy)
    det = sxx * syy - sxy * sxy
    if not np.all(det > 0.0):
        raise np.linalg.LinAlgError('Khachiyan scatter matrix is singular')
    distances = 1.0 + (syy[:, None] * dx * dx - 2.0 * sxy[:, None] * dx * dy
                       + sxx[:, None] * dy * dy) / det[:, None]
    return distances, cx, cy, sxx, sxy, syy, det


def khachiyan_batch(point_sets: list[np.ndarray], tol: float = 0.05, max_iter: int = 1000,
                    variant: str = 'plain') -> list[tuple[np.ndarray, np.ndarray]]:
    """
    Run ``khachiyan`` on several point sets at once, in lock-step.

    Each set is padded to the longest with zero-weight points that are never chosen; a set
    that has met its stopping rule takes zero steps while the others go on. For the tens of
    clusters of one frame this replaces tens of Python loops by one, the cost that dominates
    when each set has only its ~10 hull vertices.

    :raises numpy.linalg.LinAlgError: if any set's scatter matrix is singular.
    """
    _check_variant(variant)
    sets = [np.asarray(p, dtype=float).reshape(-1, _DIM) for p in point_sets]
    counts = np.array([p.shape[0] for p in sets])
    width = int(counts.max())
    valid = np.arange(width)[None, :] < counts[:, None]                  # (C, n)
    px, py = np.zeros((len(sets), width)), np.zeros((len(sets), width))
    for index, p in enumerate(sets):
        px[index, :p.shape[0]], py[index, :p.shape[0]] = p[:, 0], p[:, 1]
    rows = np.arange(len(sets))
    lifted_dim = _DIM + 1.0
    away = variant == 'away-steps'
    weights = np.where(valid, 1.0 / counts[:, None], 0.0)
    active = np.ones(len(sets), dtype=bool)
    for _ in range(int(max_iter)):
        distances = _lifted_distances(px, py, weights)[0]
        far = np.argmax(np.where(valid, distances, -np.inf), axis=1)
        step, target, _, active = _step_rule(distances, far, weights, lifted_dim, tol,
                                             active, away, rows)
        # ||u_new - u||^2 with u_new = (1 - step) u + step e_target, without building it.
        change_sq = step * step * (einsum('cn,cn->c', weights, weights)
                                   - 2.0 * weights[rows, target] + 1.0)
        weights *= (1.0 - step)[:, None]
        weights[rows, target] += step
        np.maximum(weights, 0.0, out=weights)   # a full drop may leave -1e-17
        if not away:
            active &= change_sq >= tol * tol
        if not active.any():
            break
    _, cx, cy, sxx, sxy, syy, det = _lifted_distances(px, py, weights)
    results = []
    for index in rows:
        inverse = np.array([[syy[index], -sxy[index]], [-sxy[index], sxx[index]]]) / det[index]
        results.append((np.array([cx[index], cy[index]]), inverse / _DIM))
    return results


def _step_rule(distances: np.ndarray, far: np.ndarray, weights: np.ndarray, dim: float,
               tol: float, active: np.ndarray, away: bool, rows: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    Return one Khachiyan step per set: ``(step, target, target_distance, active)``.

    Plain Khachiyan moves weight towards the farthest point ``far``. With away steps a set
    may instead take weight off its nearest weighted point when that gains more; a drop step
    is ``u <- (1 + b) u - b e_near``, the same update with ``step = -b``. Away steps stop a set
    once no point lies beyond ``dim (1 + tol)`` (the area-bound stopping rule); the plain
    variant's rule (update size) is the caller's, since it needs the weights before the update.

    :param distances: ``q^T X^-1 q`` of every point (C, n).
    :param far: index of each set's farthest (valid) point (C,).
    :param weights: current weights (C, n).
    :param dim: lifted dimension (3 in 2-D).
    :param active: sets still iterating (C,); inactive ones get step 0.
    :param rows: ``np.arange(C)`` (callers iterating make it once).
    """
    far_distance = distances[rows, far]
    toward = (far_distance - dim) / (dim * np.maximum(far_distance - 1.0, 1e-300))
    if not away:
        return np.where(active, toward, 0.0), far, far_distance, active
    active = active & (far_distance > dim * (1.0 + tol))
    near = np.argmin(np.where(weights > 0.0, distances, np.inf), axis=1)
    near_distance = distances[rows, near]
    near_weight = weights[rows, near]
    drop = (far_distance / dim - 1.0) < (1.0 - near_distance / dim)
    back = np.minimum((dim - near_distance) / (dim * np.maximum(near_distance - 1.0, 1e-300)),
                      near_weight / np.maximum(1.0 - near_weight, 1e-300))
    step = np.where(active, np.where(drop, -back, toward), 0.0)
    return (step, np.where(drop, near, far), np.where(drop, near_distance, far_distance),
            active)


def khachiyan_rank_one(px: np.ndarray, py: np.ndarray, counts: np.ndarray, tol: float = 0.05,
                       max_iter: int = 1000, variant: str = 'plain'
                       ) -> tuple[np.ndarray, np.ndarray]:
    """
    Run Khachiyan on padded point sets in lock-step, updating ``X(u)^-1`` by rank one.

    The same iterates and stopping rules as ``khachiyan_batch``: a step
    ``u <- (1 - s) u + s e_j`` gives ``X' = (1 - s) (X + beta q_j q_j^T)`` with
    ``beta = s / (1 - s)``, so by Sherman-Morrison, with ``v = X^-1 q_j`` and
    ``g_i = q_i^T v``::

        d_i' = (d_i - beta g_i^2 / (1 + beta d_j)) / (1 - s)

    — a few array operations per step instead of the weighted moments and a fresh 2x2
    inverse of every set. The distances are recomputed exactly every ``_REFRESH_EVERY`` steps
    against drift, and the result from the final weights.

    :param px, py: (C, n) coordinates of each set's points; row ``c`` holds ``counts[c]``
        points and is padded with copies of its first point (never chosen: ties go to the
        lower index), ideally centred and whitened.
    :param counts: (C,) points per set, each >= 3 and spanning the plane.
    :return: centres (C, 2) and the (xx, xy, yy) entries of ``M`` (C, 3) of
        ``(x - c)^T M (x - c) <= 1`` (not rescaled).
    :raises numpy.linalg.LinAlgError: if a scatter matrix is (or becomes) singular.
    """
    _check_variant(variant)
    n_sets, width = px.shape
    rows = np.arange(n_sets)
    lifted = np.stack((px, py, np.ones_like(px)), axis=2)                 # (C, n, 3)
    weights = np.where(np.arange(width)[None, :] < counts[:, None], 1.0 / counts[:, None], 0.0)
    dim = _DIM + 1.0
    away = variant == 'away-steps'
    distances, inverse = _lifted_inverse(px, py, weights)
    active = np.ones(n_sets, dtype=bool)
    for iteration in range(int(max_iter)):
        far = np.argmax(distances, axis=1)
        step, target, target_distance, active = _step_rule(distances, far, weights, dim, tol,
                                                           active, away, rows)
        if not away:
            change_sq = step * step * (einsum('cn,cn->c', weights, weights)
                                       - 2.0 * weights[rows, target] + 1.0)
            active &= change_sq >= tol * tol
        keep = 1.0 - step
        weights *= keep[:, None]
        weights[rows, target] += step
        np.maximum(weights, 0.0, out=weights)   # a full drop may leave -1e-17
        if not _ANY(active):
            break
        if (iteration + 1) % _REFRESH_EVERY == 0:
            distances, inverse = _lifted_inverse(px, py, weights)
            continue
        beta = step / keep
        denominator = 1.0 + beta * target_distance
        if not _ALL(denominator > 0.0):
            raise np.linalg.LinAlgError('Khachiyan scatter matrix became singular')
        coefficient = beta / denominator
        v = einsum('cij,cj->ci', inverse, lifted[rows, target])
        g = einsum('cni,ci->cn', lifted, v)
        distances -= coefficient[:, None] * g * g
        distances /= keep[:, None]
        inverse -= coefficient[:, None, None] * (v[:, :, None] * v[:, None, :])
        inverse /= keep[:, None, None]
    _, cx, cy, sxx, sxy, syy, det = _lifted_distances(px, py, weights)
    shape = np.column_stack((syy, -sxy, sxx)) / (_DIM * det[:, None])
    return np.column_stack((cx, cy)), shape


def _lifted_inverse(px: np.ndarray, py: np.ndarray, weights: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the distances ``q^T X^-1 q`` (C, n) and ``X^-1`` (C, 3, 3) of each set.

    ``X = [[S + c c^T, c], [c^T, 1]]`` inverts to ``[[S^-1, -w], [-w^T, 1 + c^T w]]`` with
    ``w = S^-1 c``.
    """
    distances, cx, cy, sxx, sxy, syy, det = _lifted_distances(px, py, weights)
    ixx, ixy, iyy = syy / det, -sxy / det, sxx / det
    wx, wy = ixx * cx + ixy * cy, ixy * cx + iyy * cy
    inverse = np.empty((px.shape[0], 3, 3))
    inverse[:, 0, 0], inverse[:, 1, 1], inverse[:, 2, 2] = ixx, iyy, 1.0 + cx * wx + cy * wy
    inverse[:, 0, 1] = inverse[:, 1, 0] = ixy
    inverse[:, 0, 2] = inverse[:, 2, 0] = -wx
    inverse[:, 1, 2] = inverse[:, 2, 1] = -wy
    return distances, inverse
