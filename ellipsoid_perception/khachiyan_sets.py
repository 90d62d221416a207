"""
Khachiyan per point set in Python floats: each set stops at its own iteration (issue 16 speed).

:func:`ellipsoid_perception.khachiyan.khachiyan_rank_one` runs a frame's sets in lock-step:
every iteration costs ~55 numpy calls on (sets, points) arrays of ~5 x 9 entries, whatever
their size, until the slowest set stops (measured on laser frames: ~10 lock-step iterations
of ~100 us; 44 % of the set-iterations were of sets already stopped). Here the same iterates
(the rank-one update of ``X(u)^-1``, the same step rules, the exact refresh every
``_REFRESH_EVERY`` steps) run set by set on lists of floats, a few microseconds a step, and a
set that has met its stopping rule costs nothing more: ~3x less time on recorded laser frames
(``python -m ellipsoid_tools.perception_profile``). The sums are Python's, not numpy's
pairwise ones, so the weights differ from the lock-step's by rounding (measured: <= 4e-15
relative in the ellipses); hence opt-in (``MveeConfig.per_set``), the lock-step the default.
"""
from __future__ import annotations

import math

from ellipsoid_perception.khachiyan import _check_variant, _DIM, _lifted_distances, \
    _REFRESH_EVERY, khachiyan_rank_one
import numpy as np

_LIFTED = _DIM + 1.0        # d + 1: the lifted dimension
# Sets with more points than this run in the lock-step instead: a Python step is linear in
# the points, ~3x faster than the lock-step's at 9 points, even at ~30 (5 sets, CPU time),
# 2x slower at 100 and 5x at 300. With mvee.on_hull a set has at most hull_directions (32).
PER_SET_MAX_POINTS = 32


def _exact(xs: list[float], ys: list[float], weights: list[float]
           ) -> tuple[list[float], tuple[float, ...]]:
    """
    Return the lifted distances ``q^T X(u)^-1 q`` and ``X(u)^-1``'s upper triangle.

    ``_lifted_distances`` / ``_lifted_inverse`` of one set: the weighted centre ``c`` and
    scatter ``S``, ``q^T X^-1 q = 1 + (p - c)^T S^-1 (p - c)`` and ``X^-1 = [[S^-1, -w],
    [-w^T, 1 + c^T w]]`` with ``w = S^-1 c``, as (00, 01, 02, 11, 12, 22).

    :raises numpy.linalg.LinAlgError: if the scatter is singular.
    """
    cx = sum(u * x for u, x in zip(weights, xs))
    cy = sum(u * y for u, y in zip(weights, ys))
    dxs = [x - cx for x in xs]
    dys = [y - cy for y in ys]
    sxx = sum(u * a * a for u, a in zip(weights, dxs))
    sxy = sum(u * a * b for u, a, b in zip(weights, dxs, dys))
    syy = sum(u * b * b for u, b in zip(weights, dys))
    det = sxx * syy - sxy * sxy
    if not det > 0.0:
        raise np.linalg.LinAlgError('Khachiyan scatter matrix is singular')
    distances = [1.0 + (syy * a * a - 2.0 * sxy * a * b + sxx * b * b) / det
                 for a, b in zip(dxs, dys)]
    ixx, ixy, iyy = syy / det, -sxy / det, sxx / det
    wx, wy = ixx * cx + ixy * cy, ixy * cx + iyy * cy
    return distances, (ixx, ixy, -wx, iyy, -wy, 1.0 + cx * wx + cy * wy)


def _away_step(distances: list[float], weights: list[float], tol: float
               ) -> tuple[float, int, float] | None:
    """
    Return ``(step, target, target distance)`` of an away-steps iteration, None once stopped.

    ``khachiyan._step_rule`` for one set: toward the farthest point, or weight off the
    nearest weighted one when that gains more; stop when no point is beyond ``3 (1 + tol)``.
    """
    far_distance = max(distances)
    if not far_distance > _LIFTED * (1.0 + tol):
        return None
    far = distances.index(far_distance)            # the first maximum, as argmax
    near_distance, near = math.inf, 0
    for index, (distance, weight) in enumerate(zip(distances, weights)):
        if weight > 0.0 and distance < near_distance:   # the first minimum, as argmin
            near_distance, near = distance, index
    if far_distance / _LIFTED - 1.0 < 1.0 - near_distance / _LIFTED:
        near_weight = weights[near]
        back = min((_LIFTED - near_distance) / (_LIFTED * max(near_distance - 1.0, 1e-300)),
                   near_weight / max(1.0 - near_weight, 1e-300))
        return -back, near, near_distance
    return _toward(far_distance), far, far_distance


def _toward(far_distance: float) -> float:
    """Return Khachiyan's step toward the farthest point, ``(g - 3) / (3 (g - 1))``."""
    return (far_distance - _LIFTED) / (_LIFTED * max(far_distance - 1.0, 1e-300))


def _rank_one(distances: list[float], inverse: tuple[float, ...], xs: list[float],
              ys: list[float], target: int, coefficient: float, keep: float
              ) -> tuple[list[float], tuple[float, ...]]:
    """
    Return the distances and ``X^-1`` after a step (Sherman-Morrison, as the lock-step).

    ``v = X^-1 q_target``, ``d_i' = (d_i - coefficient (q_i . v)^2) / keep`` and
    ``X^-1' = (X^-1 - coefficient v v^T) / keep``.
    """
    i00, i01, i02, i11, i12, i22 = inverse
    qx, qy = xs[target], ys[target]
    v0 = i00 * qx + i01 * qy + i02
    v1 = i01 * qx + i11 * qy + i12
    v2 = i02 * qx + i12 * qy + i22
    distances = [(d - coefficient * g * g) / keep
                 for d, g in zip(distances, [x * v0 + y * v1 + v2 for x, y in zip(xs, ys)])]
    return distances, ((i00 - coefficient * v0 * v0) / keep, (i01 - coefficient * v0 * v1) / keep,
                       (i02 - coefficient * v0 * v2) / keep, (i11 - coefficient * v1 * v1) / keep,
                       (i12 - coefficient * v1 * v2) / keep, (i22 - coefficient * v2 * v2) / keep)


def set_weights(xs: list[float], ys: list[float], tol: float, max_iter: int, away: bool
                ) -> list[float]:
    """
    Return Khachiyan's final weights on one set's points (``khachiyan_rank_one``'s iterates).

    :param xs, ys: the set's coordinates (>= 3 points spanning the plane), ideally whitened.
    :param away: the away-steps variant (else plain: stop once ``||u_new - u|| < tol``,
        after that last update, as the lock-step does).
    :raises numpy.linalg.LinAlgError: if a scatter is (or becomes) singular.
    """
    weights = [1.0 / len(xs)] * len(xs)
    distances, inverse = _exact(xs, ys, weights)
    for iteration in range(int(max_iter)):
        if away:
            chosen = _away_step(distances, weights, tol)
            if chosen is None:
                break
            step, target, target_distance = chosen
        else:
            target_distance = max(distances)
            target = distances.index(target_distance)
            step = _toward(target_distance)
            change_sq = step * step * (sum(u * u for u in weights) - 2.0 * weights[target]
                                       + 1.0)
        keep = 1.0 - step
        weights = [u * keep for u in weights]
        weights[target] += step
        weights = [u if u > 0.0 else 0.0 for u in weights]   # a full drop may leave -1e-17
        if not away and change_sq < tol * tol:
            break
        if (iteration + 1) % _REFRESH_EVERY == 0:
            distances, inverse = _exact(xs, ys, weights)
            continue
        beta = step / keep
        denominator = 1.0 + beta * target_distance
        if not denominator > 0.0:
            raise np.linalg.LinAlgError('Khachiyan scatter matrix became singular')
        distances, inverse = _rank_one(distances, inverse, xs, ys, target,
                                       beta / denominator, keep)
    return weights


def khachiyan_sets(px: np.ndarray, py: np.ndarray, counts: np.ndarray, tol: float = 0.05,
                   max_iter: int = 1000, variant: str = 'plain'
                   ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return :func:`~ellipsoid_perception.khachiyan.khachiyan_rank_one`'s answer, set by set.

    The same arguments (padded (C, n) coordinates, counts) and results (centres (C, 2), the
    (xx, xy, yy) of ``M``); the centre and shape are read off the final weights by the same
    ``_lifted_distances``. Sets of more than :data:`PER_SET_MAX_POINTS` points go to the
    lock-step (all points of big clusters, ``mvee.on_hull`` off).

    :raises numpy.linalg.LinAlgError: if a scatter matrix is (or becomes) singular.
    """
    _check_variant(variant)
    small = counts <= PER_SET_MAX_POINTS
    if not small.all():       # the big sets in the lock-step (set by set is slower there)
        centres, shapes = np.empty((counts.size, 2)), np.empty((counts.size, 3))
        big, width = ~small, int(counts[~small].max())
        centres[big], shapes[big] = khachiyan_rank_one(px[big, :width], py[big, :width],
                                                       counts[big], tol, max_iter, variant)
        if small.any():
            width = int(counts[small].max())
            centres[small], shapes[small] = _per_set(px[small, :width], py[small, :width],
                                                     counts[small], tol, max_iter, variant)
        return centres, shapes
    return _per_set(px, py, counts, tol, max_iter, variant)


def _per_set(px: np.ndarray, py: np.ndarray, counts: np.ndarray, tol: float, max_iter: int,
             variant: str) -> tuple[np.ndarray, np.ndarray]:
    """Return :func:`khachiyan_sets`' answer with every set run alone on floats."""
    away = variant == 'away-steps'
    weights = np.zeros(px.shape)
    for row, (xs, ys, count) in enumerate(zip(px.tolist(), py.tolist(), counts.tolist())):
        weights[row, :count] = set_weights(xs[:count], ys[:count], tol, max_iter, away)
    _, cx, cy, sxx, sxy, syy, det = _lifted_distances(px, py, weights)
    shape = np.column_stack((syy, -sxy, sxx)) / (_DIM * det[:, None])
    return np.column_stack((cx, cy)), shape
