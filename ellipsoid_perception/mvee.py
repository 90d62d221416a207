"""Minimum-volume enclosing ellipse of one cluster: Khachiyan's algorithm, then rescaled to cover.

Khachiyan (1996) in the common form of Moshtagh's implementation: weights ``u`` on the points
lifted to ``q = [x; 1]``, each step moving weight to the point farthest in the current metric,
stopping when ``||u_new - u|| < tol`` (the paper's tolerance 0.05, Table I). At that tolerance
the ellipse is only approximate — up to ~11 % of the points can lie outside — so ``mvee``
rescales the result about its centre until the farthest point is exactly on the boundary: every
point is covered and the ellipse is as tight as that shape and centre allow.

The MVEE of a set equals the MVEE of its convex hull, so with ``on_hull`` Khachiyan runs on the
hull's vertices only (tens instead of hundreds of points). Points are centred on their mean and
whitened (unit covariance) first — Khachiyan is affine-equivariant, so this changes nothing but
the rounding — so coordinates like 1e6 m and thin clusters lose no precision. Degenerate clusters
(one point, two points, collinear points, duplicates) never reach Khachiyan: they get a thin
ellipse around their principal-axis bounding box with the configured minimum semi-axis.

With ``MveeConfig.vectorised`` (the default) all clusters of a frame go through each stage at
once (``_mvee_vectorised``: segment sums for the moments, closed-form 2x2 eigenvectors, the
directional hull with an Akl-Toussaint pre-filter, ``khachiyan_rank_one`` in lock-step, one
cover pass); the per-cluster code below it is the reference and gives the same ellipses up to
rounding (``test/test_fast_path.py``).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ellipsoid_perception.config import MveeConfig
from ellipsoid_perception.geometry import Ellipse

_LOG = logging.getLogger(__name__)
_DIM = 2
_COLLINEAR_EIG_RATIO = 1e-12   # smallest/largest covariance eigenvalue below this: a line
_COVER_MARGIN = 1e-12          # relative inflation so rounding never leaves a point outside
_SHIFT_ROUNDING = 1e-15        # relative rounding of a centre moved back to the world, times
                               # ~4.5 (an ellipse at 1e6 m with r1 = 0.05 m needs 2e-8)
_REFRESH_EVERY = 50            # rank-one Khachiyan: exact distances every this many steps
_OCTAGON = 8                   # directions of the Akl-Toussaint pre-filter of hull candidates


def khachiyan(points: np.ndarray, tol: float = 0.05, max_iter: int = 1000,
              variant: str = 'plain') -> tuple[np.ndarray, np.ndarray]:
    """Return ``(centre, M)`` of Khachiyan's approximate MVEE ``(x - c)^T M (x - c) <= 1``.

    Not rescaled: at a loose ``tol`` some points lie outside (``mvee`` fixes that). The points
    must span the plane (not all collinear), else the scatter matrix is singular.

    :param points: (n, 2) points, ideally centred and whitened.
    :param tol: the stopping tolerance, see ``variant``.
    :param max_iter: iteration cap.
    :param variant: ``'plain'``: uniform start, stop when the weight update
        ``||u_new - u|| < tol`` (Moshtagh's MATLAB rule, the usual reading of the paper's
        tolerance). ``'away-steps'``: the same uniform start plus Wolfe-Atwood away steps (Todd &
        Yildirim 2007), stop when every lifted distance is ``<= (d + 1)(1 + tol)``, which bounds
        the rescaled ellipse's area by ``(1 + tol)^((d + 1) / 2)`` times the optimum (7.6 % at
        the paper's 0.05) — a guarantee the plain rule does not give.
    :raises numpy.linalg.LinAlgError: if the scatter matrix is singular.
    """
    return khachiyan_batch([points], tol, max_iter, variant)[0]


def _lifted_distances(px: np.ndarray, py: np.ndarray, weights: np.ndarray
                      ) -> tuple[np.ndarray, ...]:
    """Return ``q^T X(u)^-1 q`` per point and the weighted centre and scatter, per set.

    With ``q = [p; 1]`` and ``X(u) = sum u q q^T``, block inversion gives
    ``q^T X^-1 q = 1 + (p - c)^T S^-1 (p - c)`` with ``c = sum u p`` and
    ``S = sum u p p^T - c c^T``: closed-form 2x2 algebra on (sets, points) arrays.
    """
    cx = np.einsum('cn,cn->c', weights, px)
    cy = np.einsum('cn,cn->c', weights, py)
    dx, dy = px - cx[:, None], py - cy[:, None]
    sxx = np.einsum('cn,cn,cn->c', weights, dx, dx)
    sxy = np.einsum('cn,cn,cn->c', weights, dx, dy)
    syy = np.einsum('cn,cn,cn->c', weights, dy, dy)
    det = sxx * syy - sxy * sxy
    if not np.all(det > 0.0):
        raise np.linalg.LinAlgError('Khachiyan scatter matrix is singular')
    distances = 1.0 + (syy[:, None] * dx * dx - 2.0 * sxy[:, None] * dx * dy
                       + sxx[:, None] * dy * dy) / det[:, None]
    return distances, cx, cy, sxx, sxy, syy, det


def khachiyan_batch(point_sets: list[np.ndarray], tol: float = 0.05, max_iter: int = 1000,
                    variant: str = 'plain') -> list[tuple[np.ndarray, np.ndarray]]:
    """Run ``khachiyan`` on several point sets at once, in lock-step.

    Each set is padded to the longest with zero-weight points that are never chosen; a set
    that has met its stopping rule takes zero steps while the others go on. For the tens of
    clusters of one frame this replaces tens of Python loops by one, the cost that dominates
    when each set has only its ~10 hull vertices.

    :raises numpy.linalg.LinAlgError: if any set's scatter matrix is singular.
    """
    if variant not in ('plain', 'away-steps'):
        raise ValueError(f"variant must be 'plain' or 'away-steps', got {variant!r}")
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
                                             active, away)
        # ||u_new - u||^2 with u_new = (1 - step) u + step e_target, without building it.
        change_sq = step * step * (np.einsum('cn,cn->c', weights, weights)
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
               tol: float, active: np.ndarray, away: bool
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return one Khachiyan step per set: ``(step, target, target_distance, active)``.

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
    """
    rows = np.arange(distances.shape[0])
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


def _box_ellipse(points: np.ndarray, direction: np.ndarray, min_semi_axis: float) -> Ellipse:
    """Return an ellipse covering the bounding box of ``points`` in the frame of ``direction``.

    The box has half extents ``hl`` along and ``hw`` across (``hl >= hw``); the semi-axes are
    ``r_across = max(min, sqrt(2) hw)`` and ``r_along = hl / sqrt(1 - (hw / r_across)^2)``,
    which puts the box corners exactly on the boundary (a thin box gives ``r_along = hl``).
    """
    u = direction / np.linalg.norm(direction)
    v = np.array([-u[1], u[0]])
    along, across = points @ u, points @ v
    centre = 0.5 * (along.min() + along.max()) * u + 0.5 * (across.min() + across.max()) * v
    half_u, half_v = 0.5 * np.ptp(along), 0.5 * np.ptp(across)
    if half_u < half_v:   # the box is longer across: swap the frame
        u, half_u, half_v = v, half_v, half_u
    r_across = max(min_semi_axis, np.sqrt(2.0) * half_v)
    r_along = max(min_semi_axis, half_u / np.sqrt(1.0 - (half_v / r_across) ** 2))
    return Ellipse.from_axes(centre[0], centre[1], r_along, r_across,
                             float(np.arctan2(u[1], u[0])))


def _hull_vertices(points: np.ndarray, directions: int) -> np.ndarray:
    """Return hull vertices of ``points``: extreme points in ``directions`` evenly spaced
    directions, or every hull vertex (Qhull) when ``directions`` is 0.

    The directional extremes are hull vertices and include every vertex whose exterior angle
    exceeds ``2 pi / directions``; the ones left out lie on nearly straight stretches of the
    hull, so the MVEE hardly changes, and ``mvee``'s final rescale covers them anyway. It is
    ~4x cheaper than Qhull (whose fixed cost dominates at tens of points).
    """
    if points.shape[0] <= 4:
        return points
    if directions > 0:
        angles = np.linspace(0.0, 2.0 * np.pi, int(directions), endpoint=False)
        # Elementwise rather than a BLAS product: tiny matrices, and no thread pool to wake.
        extreme = np.argmax(points[:, :1] * np.cos(angles) + points[:, 1:] * np.sin(angles),
                            axis=0)
        chosen = points[np.unique(extreme)]
        if chosen.shape[0] >= 3:
            return chosen
    try:
        return points[ConvexHull(points).vertices]
    except (QhullError, ValueError):
        return points


def _cover(ellipse: Ellipse, points: np.ndarray, world_offset: float = 0.0) -> Ellipse:
    """Scale ``ellipse`` about its centre so its farthest point lies exactly on the boundary.

    :param world_offset: largest world coordinate [m] of the centre once moved back from the
        cluster frame: its rounding (~1e-16 of it) is covered by a matching margin.
    """
    farthest = float(ellipse.level(points).max())
    if not np.isfinite(farthest) or farthest <= 0.0:
        return ellipse
    margin = _COVER_MARGIN + _SHIFT_ROUNDING * world_offset / ellipse.r1
    return ellipse.scaled(np.sqrt(farthest) * (1.0 + margin))


def _with_min_axes(ellipse: Ellipse, min_semi_axis: float) -> Ellipse:
    """Grow semi-axes shorter than ``min_semi_axis`` (a superset, so coverage is kept)."""
    return Ellipse.from_axes(ellipse.cx, ellipse.cy, max(ellipse.r2, min_semi_axis),
                             max(ellipse.r1, min_semi_axis), ellipse.theta)


@dataclass
class _Cluster:
    """One cluster on its way through ``mvee_many``: points relative to their mean."""

    origin: np.ndarray        # mean of the points [m]
    offsets: np.ndarray       # points - origin [m], (n, 2)
    axis: np.ndarray          # principal direction (unit)
    whiten: np.ndarray        # W with offsets @ W of unit covariance [1/m], (2, 2)
    local: Ellipse | None     # ellipse relative to origin, once known


def _prepare(points: np.ndarray, min_semi_axis: float) -> tuple[_Cluster, bool]:
    """Centre and classify one cluster; return it and whether Khachiyan must run on it."""
    points = np.asarray(points, dtype=float).reshape(-1, _DIM)
    points = points[np.all(np.isfinite(points), axis=1)]
    if points.shape[0] == 0:
        raise ValueError('mvee needs at least one finite point')
    origin = points.mean(axis=0)
    offsets = points - origin
    cluster = _Cluster(origin, offsets, np.array([1.0, 0.0]), np.eye(_DIM), None)
    scale = float(np.abs(offsets).max())
    if scale == 0.0:   # one point, or duplicates of one point
        cluster.local = Ellipse(0.0, 0.0, min_semi_axis, min_semi_axis, 0.0)
        return cluster, False
    unit = offsets / scale
    moments = np.einsum('ni,nj->ij', unit, unit) / unit.shape[0]
    eigvals, eigvecs = np.linalg.eigh(moments)
    cluster.axis = eigvecs[:, 1]
    if points.shape[0] < 3 or eigvals[0] <= _COLLINEAR_EIG_RATIO * eigvals[1]:
        cluster.local = _box_ellipse(offsets, cluster.axis, min_semi_axis)
        return cluster, False
    cluster.whiten = eigvecs / (scale * np.sqrt(eigvals))
    return cluster, True


def _khachiyan_results(inputs: list[np.ndarray], config: MveeConfig
                       ) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """Khachiyan ``(centre, M)`` of each input, batched; None where a set fails."""
    try:
        return khachiyan_batch(inputs, config.tolerance, config.max_iter, config.variant)
    except (np.linalg.LinAlgError, FloatingPointError):
        solved = []
        for points in inputs:   # find the bad set(s) one by one
            try:
                solved.append(khachiyan(points, config.tolerance, config.max_iter,
                                        config.variant))
            except (np.linalg.LinAlgError, FloatingPointError):
                solved.append(None)
        return solved


def _unwhiten(cluster: _Cluster, result: tuple[np.ndarray, np.ndarray] | None
              ) -> Ellipse | None:
    """Map a whitened-frame ``(centre, M)`` back to an ellipse relative to the cluster mean.

    With ``y = W^T x``: ``(y - c)^T M (y - c) = (x - x_c)^T W M W^T (x - x_c)`` and
    ``x_c = W^-T c``.
    """
    if result is None:
        return None
    centre, shape = result
    whiten = cluster.whiten
    try:
        ellipse = Ellipse.from_shape_matrix(np.linalg.solve(whiten.T, centre),
                                            whiten @ shape @ whiten.T)
    except (ValueError, np.linalg.LinAlgError):
        return None
    return ellipse if ellipse.is_finite() else None


def mvee_many(point_sets: list[np.ndarray], config: MveeConfig | None = None
              ) -> list[Ellipse]:
    """Return one covering ellipse per point set (``mvee`` for each, Khachiyan batched).

    :param point_sets: clusters, each (n_i, 2) points [m] with n_i >= 1 finite points.
    :param config: tolerance, variant, iteration cap, hull option, minimum semi-axis.
    :raises ValueError: if a set has no finite point.
    """
    config = config if config is not None else MveeConfig()
    if config.vectorised and len(point_sets) > 0:
        return _mvee_vectorised(point_sets, config)
    clusters: list[_Cluster] = []
    pending: list[int] = []
    inputs: list[np.ndarray] = []
    for points in point_sets:
        cluster, needs_khachiyan = _prepare(points, config.min_semi_axis)
        if needs_khachiyan:
            white = np.einsum('ni,ij->nj', cluster.offsets, cluster.whiten)
            pending.append(len(clusters))
            inputs.append(_hull_vertices(white, config.hull_directions) if config.on_hull
                          else white)
        clusters.append(cluster)
    if inputs:
        for index, result in zip(pending, _khachiyan_results(inputs, config)):
            cluster = clusters[index]
            cluster.local = _unwhiten(cluster, result)
            if cluster.local is None:
                _LOG.warning('Khachiyan failed on %d points; using the box ellipse',
                             cluster.offsets.shape[0])
                cluster.local = _box_ellipse(cluster.offsets, cluster.axis,
                                             config.min_semi_axis)
    ellipses = []
    for cluster in clusters:
        offset = float(np.abs(cluster.origin + cluster.local.center).max())
        local = _with_min_axes(_cover(cluster.local, cluster.offsets, offset),
                               config.min_semi_axis)
        ellipses.append(Ellipse(float(cluster.origin[0] + local.cx),
                                float(cluster.origin[1] + local.cy),
                                local.r1, local.r2, local.theta))
    return ellipses


def mvee(points: np.ndarray, config: MveeConfig | None = None) -> Ellipse:
    """Return an ellipse containing every point: Khachiyan's MVEE, rescaled to cover.

    :param points: (n, 2) cluster points [m], n >= 1; non-finite rows are ignored.
    :param config: tolerance, stopping rule, iteration cap, hull option, minimum semi-axis.
    :raises ValueError: if no finite point is given.
    """
    return mvee_many([points], config)[0]


# ---------------------------------------------------------------------- vectorised path
def khachiyan_rank_one(px: np.ndarray, py: np.ndarray, counts: np.ndarray, tol: float = 0.05,
                       max_iter: int = 1000, variant: str = 'plain'
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Run Khachiyan on padded point sets in lock-step, updating ``X(u)^-1`` by rank one.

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
    if variant not in ('plain', 'away-steps'):
        raise ValueError(f"variant must be 'plain' or 'away-steps', got {variant!r}")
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
                                                           active, away)
        if not away:
            change_sq = step * step * (np.einsum('cn,cn->c', weights, weights)
                                       - 2.0 * weights[rows, target] + 1.0)
            active &= change_sq >= tol * tol
        keep = 1.0 - step
        weights *= keep[:, None]
        weights[rows, target] += step
        np.maximum(weights, 0.0, out=weights)   # a full drop may leave -1e-17
        if not active.any():
            break
        if (iteration + 1) % _REFRESH_EVERY == 0:
            distances, inverse = _lifted_inverse(px, py, weights)
            continue
        beta = step / keep
        denominator = 1.0 + beta * target_distance
        if not np.all(denominator > 0.0):
            raise np.linalg.LinAlgError('Khachiyan scatter matrix became singular')
        coefficient = beta / denominator
        v = np.einsum('cij,cj->ci', inverse, lifted[rows, target])
        g = np.einsum('cni,ci->cn', lifted, v)
        distances -= coefficient[:, None] * g * g
        distances /= keep[:, None]
        inverse -= coefficient[:, None, None] * (v[:, :, None] * v[:, None, :])
        inverse /= keep[:, None, None]
    _, cx, cy, sxx, sxy, syy, det = _lifted_distances(px, py, weights)
    shape = np.column_stack((syy, -sxy, sxx)) / (_DIM * det[:, None])
    return np.column_stack((cx, cy)), shape


def _lifted_inverse(px: np.ndarray, py: np.ndarray, weights: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Return the distances ``q^T X^-1 q`` (C, n) and ``X^-1`` (C, 3, 3) of each set.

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


@dataclass
class _Frame:
    """All clusters of one ``mvee_many`` call, concatenated: points relative to their mean."""

    offsets: np.ndarray       # (N, 2) points - their set's mean [m], sets one after another
    starts: np.ndarray        # (K,) first row of each set
    counts: np.ndarray        # (K,) rows per set (>= 1)
    which: np.ndarray         # (N,) set of each row
    origin: np.ndarray        # (K, 2) mean of each set [m]


def _concatenate(point_sets: list[np.ndarray]) -> _Frame:
    """Stack the sets' finite points and centre each on its mean.

    :raises ValueError: if a set has no finite point.
    """
    arrays = [np.asarray(p, dtype=float).reshape(-1, _DIM) for p in point_sets]
    which = np.repeat(np.arange(len(arrays)), [a.shape[0] for a in arrays])
    points = np.concatenate(arrays)
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        points, which = points[finite], which[finite]
    counts = np.bincount(which, minlength=len(arrays))
    if not counts.all():
        raise ValueError('mvee needs at least one finite point')
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    origin = np.column_stack((np.bincount(which, points[:, 0], len(arrays)),
                              np.bincount(which, points[:, 1], len(arrays)))) / counts[:, None]
    return _Frame(points - origin[which], starts, counts, which, origin)


def _principal_frames(frame: _Frame) -> tuple[np.ndarray, ...]:
    """Return per set the scale [m], the major axis (K, 2) and the moment eigenvalues.

    The eigen-decomposition of each set's 2x2 second moment (of offsets / scale) in closed
    form: eigenvalues ``h -/+ sqrt(((mxx - myy) / 2)^2 + mxy^2)`` with ``h`` the half trace,
    major eigenvector at ``atan2(2 mxy, mxx - myy) / 2``.
    """
    scale = np.maximum.reduceat(np.abs(frame.offsets).max(axis=1), frame.starts)
    safe = np.where(scale > 0.0, scale, 1.0)
    unit = frame.offsets / safe[frame.which, None]
    size = len(frame.counts)
    mxx = np.bincount(frame.which, unit[:, 0] * unit[:, 0], size) / frame.counts
    mxy = np.bincount(frame.which, unit[:, 0] * unit[:, 1], size) / frame.counts
    myy = np.bincount(frame.which, unit[:, 1] * unit[:, 1], size) / frame.counts
    half_trace = 0.5 * (mxx + myy)
    radius = np.hypot(0.5 * (mxx - myy), mxy)
    angle = 0.5 * np.arctan2(2.0 * mxy, mxx - myy)
    major = np.column_stack((np.cos(angle), np.sin(angle)))
    return scale, major, half_trace - radius, half_trace + radius


def _groups(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return compact group ids (0, 1, ...) of non-decreasing ``labels`` and each group's
    first position."""
    new_group = np.concatenate(([True], labels[1:] != labels[:-1]))
    return np.cumsum(new_group) - 1, np.flatnonzero(new_group)


def _extreme_rows(white: np.ndarray, rows: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Return, per group of ``rows`` (grouped by set), the row of the first point extreme
    along each angle, (G, D): ``np.argmax`` of each set's projections, all sets at once.

    The projection is computed as ``_hull_vertices`` does, so the same rows win.
    """
    group, starts = _groups(rows[1])
    points = white[rows[0]]
    projection = points[:, :1] * np.cos(angles) + points[:, 1:] * np.sin(angles)   # (M, D)
    best = np.maximum.reduceat(projection, starts, axis=0)                      # (G, D)
    hit = np.where(projection == best[group], np.arange(group.size)[:, None], group.size)
    return rows[0][np.minimum.reduceat(hit, starts, axis=0)]


def _outside_polygons(white: np.ndarray, rows: tuple[np.ndarray, np.ndarray],
                      corners: np.ndarray) -> np.ndarray:
    """Mask of ``rows`` not strictly inside their set's convex polygon ``corners`` (G, V).

    ``corners`` are rows of extreme points in increasing direction angle: a counter-clockwise
    convex polygon (repeats allowed). A point more than ``1e-9`` inside every edge can be
    extreme in no direction (Akl-Toussaint), so it cannot be a chosen hull vertex.
    """
    group, _ = _groups(rows[1])
    start = white[corners]                                            # (G, V, 2)
    edge = white[np.roll(corners, -1, axis=1)] - start
    normal_x, normal_y = -edge[:, :, 1], edge[:, :, 0]                # inward (left) normals
    offset = normal_x * start[:, :, 0] + normal_y * start[:, :, 1]
    degenerate = (normal_x == 0.0) & (normal_y == 0.0)
    offset = np.where(degenerate, -np.inf, offset)                    # repeated corner: no edge
    points = white[rows[0]]
    depth = (points[:, :1] * normal_x[group] + points[:, 1:] * normal_y[group]
             - offset[group])                                         # (M, V), > 0 inside
    return ~(depth > 1e-9).all(axis=1)


def _directional_hull(white: np.ndarray, which: np.ndarray, counts: np.ndarray,
                      directions: int) -> np.ndarray:
    """Return a bool mask over ``white`` rows: ``_hull_vertices`` of each set, all at once.

    Sets of <= 4 points keep every point; otherwise the first (lowest-index) extreme point in
    each of ``directions`` directions (as ``np.argmax`` per set picks), searched among the
    points outside the octagon of the extremes in 8 directions (the others cannot win). Sets
    left with fewer than 3 chosen points get an empty mask (the caller uses Qhull).
    """
    chosen = np.zeros(white.shape[0], dtype=bool)
    small = counts <= 4
    chosen[small[which]] = True
    if small.all():
        return chosen
    big = np.flatnonzero(~small[which])
    rows = (big, which[big])
    if directions > _OCTAGON:
        octagon = _extreme_rows(white, rows, np.linspace(0.0, 2.0 * np.pi, _OCTAGON,
                                                         endpoint=False))
        keep = _outside_polygons(white, rows, octagon)
        rows = (rows[0][keep], rows[1][keep])
    first = _extreme_rows(white, rows, np.linspace(0.0, 2.0 * np.pi, int(directions),
                                                   endpoint=False))
    chosen[first.ravel()] = True
    few = np.bincount(which[chosen], minlength=len(counts)) < 3
    chosen[(few & ~small)[which]] = False
    return chosen


def _padded(points: np.ndarray, which: np.ndarray, n_sets: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lay out rows grouped by set (``which`` non-decreasing) as (C, n) arrays padded with
    each set's first point, as ``khachiyan_rank_one`` takes them."""
    counts = np.bincount(which, minlength=n_sets)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    column = np.arange(points.shape[0]) - starts[which]
    px = np.repeat(points[starts, 0][:, None], counts.max(), axis=1)
    py = np.repeat(points[starts, 1][:, None], counts.max(), axis=1)
    px[which, column], py[which, column] = points[:, 0], points[:, 1]
    return px, py, counts


def _shape_to_axes(sxx: np.ndarray, sxy: np.ndarray, syy: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``Ellipse.from_shape_matrix`` on arrays: ``(r1, r2, theta, ok)`` per shape matrix."""
    half_trace = 0.5 * (sxx + syy)
    radius = np.hypot(0.5 * (sxx - syy), sxy)
    small, big = half_trace - radius, half_trace + radius
    ok = np.isfinite(small) & np.isfinite(big) & (small > 0.0)
    small, big = np.where(ok, small, 1.0), np.where(ok, big, 1.0)
    theta = np.mod(0.5 * np.arctan2(2.0 * sxy, sxx - syy) + 0.5 * np.pi, np.pi)
    theta = np.where(theta >= np.pi, 0.0, theta)
    return 1.0 / np.sqrt(big), 1.0 / np.sqrt(small), theta, ok


def _fit_khachiyan(white: np.ndarray, which: np.ndarray, n_sets: int, config: MveeConfig
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Khachiyan on each set of ``white`` rows; ``(centres, shapes, ok)`` per set.

    If the batch fails (a singular scatter), each set is retried alone with the per-set
    ``khachiyan`` and the failing ones get ``ok = False``.
    """
    px, py, counts = _padded(white, which, n_sets)
    try:
        centres, shapes = khachiyan_rank_one(px, py, counts, config.tolerance,
                                             config.max_iter, config.variant)
        return centres, shapes, np.ones(n_sets, dtype=bool)
    except (np.linalg.LinAlgError, FloatingPointError):
        centres, shapes = np.zeros((n_sets, 2)), np.ones((n_sets, 3))
        ok = np.zeros(n_sets, dtype=bool)
        for index, result in enumerate(_khachiyan_results(
                [white[which == k] for k in range(n_sets)], config)):
            if result is not None:
                centres[index], ok[index] = result[0], True
                shapes[index] = result[1][0, 0], result[1][0, 1], result[1][1, 1]
        return centres, shapes, ok


def _mvee_vectorised(point_sets: list[np.ndarray], config: MveeConfig) -> list[Ellipse]:
    """``mvee_many`` with every stage vectorised over the sets (see ``mvee_many``)."""
    frame = _concatenate(point_sets)
    n_sets = len(frame.counts)
    scale, major, low, high = _principal_frames(frame)
    minor = np.column_stack((-major[:, 1], major[:, 0]))
    solvable = (frame.counts >= 3) & (scale > 0.0) & (low > _COLLINEAR_EIG_RATIO * high)
    # Local ellipses (relative to each set's mean): cx, cy, r1, r2, theta.
    local = np.zeros((n_sets, 5))
    local[:, 2:4] = config.min_semi_axis                  # one point / duplicates
    box = np.flatnonzero(~solvable & (scale > 0.0))
    if solvable.any():
        sets = np.flatnonzero(solvable)
        root_low = scale[sets] * np.sqrt(low[sets])
        root_high = scale[sets] * np.sqrt(high[sets])
        rows = solvable[frame.which]
        which = np.cumsum(solvable)[frame.which[rows]] - 1
        offsets = frame.offsets[rows]
        # Whitened: the minor-axis coordinate first, as eigh orders them.
        white = np.column_stack((
            (offsets * minor[sets][which]).sum(axis=1) / root_low[which],
            (offsets * major[sets][which]).sum(axis=1) / root_high[which]))
        if config.on_hull:
            white, which = _hull_rows(white, which, len(sets), config.hull_directions)
        centres, shapes, ok = _fit_khachiyan(white, which, len(sets), config)
        # Back from whitened y = D R^T x: x_c = R D^-1 c, M_x = R D M D R^T.
        c_low, c_high = centres[:, 0] * root_low, centres[:, 1] * root_high
        centre = minor[sets] * c_low[:, None] + major[sets] * c_high[:, None]
        m_ll = shapes[:, 0] / (root_low * root_low)
        m_lh = shapes[:, 1] / (root_low * root_high)
        m_hh = shapes[:, 2] / (root_high * root_high)
        lx, ly, hx, hy = minor[sets, 0], minor[sets, 1], major[sets, 0], major[sets, 1]
        sxx = m_ll * lx * lx + 2.0 * m_lh * lx * hx + m_hh * hx * hx
        sxy = m_ll * lx * ly + m_lh * (lx * hy + ly * hx) + m_hh * hx * hy
        syy = m_ll * ly * ly + 2.0 * m_lh * ly * hy + m_hh * hy * hy
        r1, r2, theta, fine = _shape_to_axes(sxx, sxy, syy)
        fine &= ok & np.isfinite(centre).all(axis=1)
        local[sets] = np.column_stack((centre, r1, r2, theta))
        failed = sets[~fine]
        if failed.size:
            _LOG.warning('Khachiyan failed on %s points; using the box ellipse',
                         frame.counts[failed].tolist())
            box = np.concatenate((box, failed))
    for index in box:   # rare: 2 points, collinear points, a failed Khachiyan
        rows = slice(frame.starts[index], frame.starts[index] + frame.counts[index])
        ellipse = _box_ellipse(frame.offsets[rows], major[index], config.min_semi_axis)
        local[index] = ellipse.cx, ellipse.cy, ellipse.r1, ellipse.r2, ellipse.theta
    return _covering(frame, local, config.min_semi_axis)


def _hull_rows(white: np.ndarray, which: np.ndarray, n_sets: int, directions: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """Keep each set's hull vertices (``_hull_vertices``, vectorised when ``directions``)."""
    counts = np.bincount(which, minlength=n_sets)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    if directions > 0:
        chosen = _directional_hull(white, which, counts, directions)
        redo = np.flatnonzero(np.bincount(which[chosen], minlength=n_sets) == 0)
    else:
        chosen, redo = np.zeros(white.shape[0], dtype=bool), np.arange(n_sets)
    if redo.size == 0:
        return white[chosen], which[chosen]
    parts, labels = [white[chosen]], [which[chosen]]
    for index in redo:
        vertices = _hull_vertices(white[starts[index]:starts[index] + counts[index]], 0)
        parts.append(vertices)
        labels.append(np.full(vertices.shape[0], index))
    labels_all = np.concatenate(labels)
    order = np.argsort(labels_all, kind='stable')
    return np.concatenate(parts)[order], labels_all[order]


def _covering(frame: _Frame, local: np.ndarray, min_semi_axis: float) -> list[Ellipse]:
    """Scale each local ellipse so its farthest point is on the boundary (``_cover``), apply
    the minimum semi-axis and move it back to the world."""
    cx, cy, r1, r2, theta = local.T
    which = frame.which
    cos_t, sin_t = np.cos(theta)[which], np.sin(theta)[which]
    dx, dy = frame.offsets[:, 0] - cx[which], frame.offsets[:, 1] - cy[which]
    along = (dx * cos_t + dy * sin_t) / r2[which]
    across = (-dx * sin_t + dy * cos_t) / r1[which]
    farthest = np.maximum.reduceat(along * along + across * across, frame.starts)
    usable = np.isfinite(farthest) & (farthest > 0.0)
    centre_x, centre_y = frame.origin[:, 0] + cx, frame.origin[:, 1] + cy
    margin = _COVER_MARGIN + _SHIFT_ROUNDING * np.maximum(np.abs(centre_x),
                                                          np.abs(centre_y)) / r1
    factor = np.where(usable, np.sqrt(np.where(usable, farthest, 1.0)) * (1.0 + margin), 1.0)
    r1 = np.maximum(r1 * factor, min_semi_axis)
    r2 = np.maximum(r2 * factor, min_semi_axis)
    return [Ellipse(float(x), float(y), float(a), float(b), float(t))
            for x, y, a, b, t in zip(centre_x, centre_y, r1, r2, theta)]
