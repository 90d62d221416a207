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
        far_distance = distances[rows, far]
        toward = (far_distance - lifted_dim) / (lifted_dim * np.maximum(far_distance - 1.0,
                                                                         1e-300))
        if away:
            active &= far_distance > lifted_dim * (1.0 + tol)
            near = np.argmin(np.where(weights > 0.0, distances, np.inf), axis=1)
            near_distance = distances[rows, near]
            near_weight = weights[rows, near]
            drop = (far_distance / lifted_dim - 1.0) < (1.0 - near_distance / lifted_dim)
            back = np.minimum((lifted_dim - near_distance)
                              / (lifted_dim * np.maximum(near_distance - 1.0, 1e-300)),
                              near_weight / np.maximum(1.0 - near_weight, 1e-300))
            # A drop step is u <- (1 + b) u - b e_near: the same update with step = -b.
            step = np.where(active, np.where(drop, -back, toward), 0.0)
            target = np.where(drop, near, far)
        else:
            step, target = np.where(active, toward, 0.0), far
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


def _cover(ellipse: Ellipse, points: np.ndarray) -> Ellipse:
    """Scale ``ellipse`` about its centre so its farthest point lies exactly on the boundary."""
    farthest = float(ellipse.level(points).max())
    if not np.isfinite(farthest) or farthest <= 0.0:
        return ellipse
    return ellipse.scaled(np.sqrt(farthest) * (1.0 + _COVER_MARGIN))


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
        local = _with_min_axes(_cover(cluster.local, cluster.offsets), config.min_semi_axis)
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
