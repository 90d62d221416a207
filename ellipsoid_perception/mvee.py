"""
Minimum-volume enclosing ellipse of each cluster: Khachiyan, then rescaled to cover its points.

Khachiyan's algorithm (:mod:`ellipsoid_perception.khachiyan`) stops at the paper's tolerance
0.05 (Table I), where the ellipse is only approximate — up to ~11 % of the points can lie
outside — so the result is rescaled about its centre until the farthest point is exactly on the
boundary: every point is covered and the ellipse is as tight as that shape and centre allow.

The MVEE of a set equals the MVEE of its convex hull, so with ``on_hull`` Khachiyan runs on the
hull's vertices only (tens instead of hundreds of points, :mod:`ellipsoid_perception.hull`).
Points are centred on their mean and whitened (unit covariance) first — Khachiyan is
affine-equivariant, so this changes nothing but the rounding — so coordinates like 1e6 m and
thin clusters lose no precision. Degenerate clusters (one point, two points, collinear points,
duplicates) never reach Khachiyan: they get a thin ellipse around their principal-axis bounding
box with the configured minimum semi-axis.

Two pipelines give the same ellipses up to rounding (``test/test_fast_path.py``): with
``MveeConfig.vectorised`` (the default) all clusters of a frame go through each stage at once
(``_mvee_vectorised``: segment sums for the moments, closed-form 2x2 eigenvectors, the
directional hull, ``khachiyan_rank_one`` in lock-step, one cover pass); otherwise cluster by
cluster (``_prepare``, ``khachiyan_batch``, ``_unwhiten``, ``_cover``), the reference.
"""
from __future__ import annotations

from dataclasses import dataclass
import logging

from ellipsoid_common.ellipse import Ellipse, ellipse_level
from ellipsoid_perception.config import MveeConfig
from ellipsoid_perception.hull import hull_rows, hull_vertices
from ellipsoid_perception.khachiyan import khachiyan_batch, khachiyan_rank_one
from ellipsoid_perception.khachiyan_sets import khachiyan_sets
from ellipsoid_perception.numpy_direct import einsum
import numpy as np

_LOG = logging.getLogger(__name__)
_DIM = 2
_COLLINEAR_EIG_RATIO = 1e-12   # smallest/largest covariance eigenvalue below this: a line
_COVER_MARGIN = 1e-12          # relative inflation so rounding never leaves a point outside
# Relative rounding of a centre moved back to the world, times ~4.5 (an ellipse at 1e6 m with
# r1 = 0.05 m needs 2e-8).
_SHIFT_ROUNDING = 1e-15


def _box_ellipse(points: np.ndarray, direction: np.ndarray, min_semi_axis: float) -> Ellipse:
    """
    Return an ellipse covering the bounding box of ``points`` in the frame of ``direction``.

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


def _cover(ellipse: Ellipse, points: np.ndarray, world_offset: float = 0.0) -> Ellipse:
    """
    Scale ``ellipse`` about its centre so its farthest point lies exactly on the boundary.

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
    moments = einsum('ni,nj->ij', unit, unit) / unit.shape[0]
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
                solved.append(khachiyan_batch([points], config.tolerance, config.max_iter,
                                              config.variant)[0])
            except (np.linalg.LinAlgError, FloatingPointError):
                solved.append(None)
        return solved


def _unwhiten(cluster: _Cluster, result: tuple[np.ndarray, np.ndarray] | None
              ) -> Ellipse | None:
    """
    Map a whitened-frame ``(centre, M)`` back to an ellipse relative to the cluster mean.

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
    """
    Return one covering ellipse per point set (``mvee`` for each, Khachiyan batched).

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
            white = einsum('ni,ij->nj', cluster.offsets, cluster.whiten)
            pending.append(len(clusters))
            inputs.append(hull_vertices(white, config.hull_directions) if config.on_hull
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
    """
    Return an ellipse containing every point: Khachiyan's MVEE, rescaled to cover.

    :param points: (n, 2) cluster points [m], n >= 1; non-finite rows are ignored.
    :param config: tolerance, stopping rule, iteration cap, hull option, minimum semi-axis.
    :raises ValueError: if no finite point is given.
    """
    return mvee_many([points], config)[0]


# ---------------------------------------------------------------------- vectorised path
@dataclass
class _Frame:
    """All clusters of one ``mvee_many`` call, concatenated: points relative to their mean."""

    offsets: np.ndarray       # (N, 2) points - their set's mean [m], sets one after another
    starts: np.ndarray        # (K,) first row of each set
    counts: np.ndarray        # (K,) rows per set (>= 1)
    which: np.ndarray         # (N,) set of each row
    origin: np.ndarray        # (K, 2) mean of each set [m]


def _concatenate(point_sets: list[np.ndarray]) -> _Frame:
    """
    Stack the sets' finite points and centre each on its mean.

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
    """
    Return per set the scale [m], the major axis (K, 2) and the moment eigenvalues.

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


def _padded(points: np.ndarray, which: np.ndarray, n_sets: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Lay out rows grouped by set (``which`` non-decreasing) as (C, n) arrays.

    Each row is padded with its set's first point, as ``khachiyan_rank_one`` takes them.
    """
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
    """
    Khachiyan on each set of ``white`` rows; ``(centres, shapes, ok)`` per set.

    If the batch fails (a singular scatter), each set is retried alone with the per-set
    ``khachiyan_batch`` and the failing ones get ``ok = False``.
    """
    px, py, counts = _padded(white, which, n_sets)
    try:
        solve = khachiyan_sets if config.per_set else khachiyan_rank_one
        centres, shapes = solve(px, py, counts, config.tolerance, config.max_iter,
                                config.variant)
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
            white, which = hull_rows(white, which, len(sets), config.hull_directions)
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


def _covering(frame: _Frame, local: np.ndarray, min_semi_axis: float) -> list[Ellipse]:
    """
    Return the local ellipses made covering, at least the minimum size, in the world.

    Each is scaled so its farthest point is on the boundary (``_cover``), given the minimum
    semi-axis and moved back to the world.
    """
    cx, cy, r1, r2, theta = local.T
    which = frame.which
    levels = ellipse_level(frame.offsets[:, 0], frame.offsets[:, 1], cx[which], cy[which],
                           r1[which], r2[which], theta[which])
    farthest = np.maximum.reduceat(levels, frame.starts)
    usable = np.isfinite(farthest) & (farthest > 0.0)
    centre_x, centre_y = frame.origin[:, 0] + cx, frame.origin[:, 1] + cy
    margin = _COVER_MARGIN + _SHIFT_ROUNDING * np.maximum(np.abs(centre_x),
                                                          np.abs(centre_y)) / r1
    factor = np.where(usable, np.sqrt(np.where(usable, farthest, 1.0)) * (1.0 + margin), 1.0)
    r1 = np.maximum(r1 * factor, min_semi_axis)
    r2 = np.maximum(r2 * factor, min_semi_axis)
    return [Ellipse(float(x), float(y), float(a), float(b), float(t))
            for x, y, a, b, t in zip(centre_x, centre_y, r1, r2, theta)]
