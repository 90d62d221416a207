"""
Convex-hull vertices of point sets: the MVEE of a set is the MVEE of its hull.

:func:`hull_vertices` takes one set: the extreme points in evenly spaced directions, or every
vertex (Qhull); :func:`hull_rows` takes many sets at once, vectorised over them with an
Akl-Toussaint pre-filter (:func:`directional_hull`), and picks the same points.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

_OCTAGON = 8                   # directions of the Akl-Toussaint pre-filter of hull candidates


def hull_vertices(points: np.ndarray, directions: int) -> np.ndarray:
    """
    Return hull vertices of ``points``.

    The extreme points in ``directions`` evenly spaced directions, or every hull vertex (Qhull)
    when ``directions`` is 0.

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


def _groups(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return group ids (0, 1, ...) of non-decreasing ``labels`` and each group's start."""
    new_group = np.concatenate(([True], labels[1:] != labels[:-1]))
    return np.cumsum(new_group) - 1, np.flatnonzero(new_group)


def _extreme_rows(white: np.ndarray, rows: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """
    Return, per group of ``rows``, the row of the first point extreme along each angle.

    ``rows`` are grouped by set; the result (G, D) is ``np.argmax`` of each set's
    projections, all sets at once.

    The projection is computed as ``hull_vertices`` does, so the same rows win.
    """
    group, starts = _groups(rows[1])
    points = white[rows[0]]
    projection = points[:, :1] * np.cos(angles) + points[:, 1:] * np.sin(angles)   # (M, D)
    best = np.maximum.reduceat(projection, starts, axis=0)                      # (G, D)
    hit = np.where(projection == best[group], np.arange(group.size)[:, None], group.size)
    return rows[0][np.minimum.reduceat(hit, starts, axis=0)]


def _outside_polygons(white: np.ndarray, rows: tuple[np.ndarray, np.ndarray],
                      corners: np.ndarray) -> np.ndarray:
    """
    Mask of ``rows`` not strictly inside their set's convex polygon ``corners`` (G, V).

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


def directional_hull(white: np.ndarray, which: np.ndarray, counts: np.ndarray,
                     directions: int) -> np.ndarray:
    """
    Return a bool mask over ``white`` rows: ``hull_vertices`` of each set, all at once.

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


def hull_rows(white: np.ndarray, which: np.ndarray, n_sets: int, directions: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """Keep each set's hull vertices (``hull_vertices``, vectorised when ``directions``)."""
    counts = np.bincount(which, minlength=n_sets)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    if directions > 0:
        chosen = directional_hull(white, which, counts, directions)
        redo = np.flatnonzero(np.bincount(which[chosen], minlength=n_sets) == 0)
    else:
        chosen, redo = np.zeros(white.shape[0], dtype=bool), np.arange(n_sets)
    if redo.size == 0:
        return white[chosen], which[chosen]
    parts, labels = [white[chosen]], [which[chosen]]
    for index in redo:
        vertices = hull_vertices(white[starts[index]:starts[index] + counts[index]], 0)
        parts.append(vertices)
        labels.append(np.full(vertices.shape[0], index))
    labels_all = np.concatenate(labels)
    order = np.argsort(labels_all, kind='stable')
    return np.concatenate(parts)[order], labels_all[order]
