"""
Exact 2D polygon geometry, vectorised with numpy: the ground truth the sim judges against.

A polygon is an ``(k, 2)`` array of vertices [m] in order (either orientation), implicitly closed;
it may be non-convex (plus-shapes, L-shapes) but must be simple. Nothing here knows about
obstacles or time.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

_PARALLEL_EPS = 1e-12


def rotation(theta: float) -> np.ndarray:
    """Return the 2x2 rotation matrix of ``theta`` [rad] (counter-clockwise)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def transform(points: np.ndarray, x: float, y: float, theta: float) -> np.ndarray:
    """Rotate local ``points`` (M, 2) by ``theta`` [rad] about the origin, then move by (x, y)."""
    return np.asarray(points, dtype=float) @ rotation(theta).T + np.array([x, y])


def polygon_edges(polygon: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the edge start and end points ``(a, b)``, each (k, 2), of a closed polygon."""
    a = np.asarray(polygon, dtype=float)
    return a, np.concatenate((a[1:], a[:1]))     # = np.roll(a, -1, axis=0), 5x cheaper


def polygon_area(polygon: np.ndarray) -> float:
    """Return the area [m^2] of a simple polygon (shoelace formula, orientation-free)."""
    x, y = np.asarray(polygon, dtype=float).T
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def polygon_perimeter(polygon: np.ndarray) -> float:
    """Return the perimeter [m] of a closed polygon."""
    a, b = polygon_edges(polygon)
    return float(np.linalg.norm(b - a, axis=1).sum())


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """
    Return a bool (M,) mask: which ``points`` lie inside ``polygon`` (even-odd rule).

    Points exactly on the boundary may go either way; callers that care use
    :func:`signed_distance`, whose magnitude is 0 there.
    """
    p = np.atleast_2d(np.asarray(points, dtype=float))
    a, b = polygon_edges(polygon)
    px, py = p[:, 0:1], p[:, 1:2]                       # (M, 1)
    ax, ay, bx, by = a[:, 0], a[:, 1], b[:, 0], b[:, 1]  # (k,)
    straddles = (ay > py) != (by > py)                  # (M, k)
    with np.errstate(divide='ignore', invalid='ignore'):
        x_cross = ax + (py - ay) * (bx - ax) / (by - ay)
    crossings = straddles & (px < x_cross)
    return (np.count_nonzero(crossings, axis=1) % 2) == 1


def distance_to_boundary(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Return the (M,) Euclidean distance [m] from each point to the polygon's boundary."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    a, b = polygon_edges(polygon)
    edge = b - a                                        # (k, 2)
    length_sq = np.maximum(np.einsum('ij,ij->i', edge, edge), _PARALLEL_EPS)
    rel = p[:, None, :] - a[None, :, :]                 # (M, k, 2)
    s = np.clip(np.einsum('mkj,kj->mk', rel, edge) / length_sq, 0.0, 1.0)
    nearest = a[None] + s[..., None] * edge[None]       # (M, k, 2)
    return np.linalg.norm(p[:, None, :] - nearest, axis=2).min(axis=1)


def signed_distance(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Return the (M,) signed distance [m] to the polygon: positive outside, negative inside."""
    distance = distance_to_boundary(points, polygon)
    return np.where(points_in_polygon(points, polygon), -distance, distance)


def disc_clearance(center: Sequence[float], radius: float,
                   polygons: Sequence[np.ndarray]) -> float:
    """
    Return the gap [m] between a disc and the nearest polygon; <= 0 means they overlap.

    Exact: ``signed_distance(center) - radius`` is the distance between the disc's edge and the
    polygon when the centre is outside, and negative when the disc touches or enters it.

    :param center: disc centre (x, y) [m].
    :param radius: disc radius [m].
    :param polygons: the obstacle polygons; an empty list gives ``inf``.
    """
    if len(polygons) == 0:
        return float('inf')
    c = np.asarray(center, dtype=float).reshape(1, 2)
    return float(min(signed_distance(c, poly)[0] for poly in polygons) - radius)


def polygons_to_segments(polygons: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Stack the edges of several polygons into segment arrays ``(a, b)``, each (S, 2)."""
    if len(polygons) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    pairs = [polygon_edges(poly) for poly in polygons]
    return (np.concatenate([a for a, _ in pairs]), np.concatenate([b for _, b in pairs]))


def cast_rays(origin: Sequence[float], angles: np.ndarray, seg_a: np.ndarray,
              seg_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return, per ray, the distance [m] to the first segment hit and that segment's index.

    Rays that hit nothing get distance ``inf`` and index ``-1``; both arrays are (B,).

    Ray ``o + t d`` (``t >= 0``) meets segment ``a + s (b - a)`` (``0 <= s <= 1``) where
    ``t = cross(a - o, e) / cross(d, e)`` and ``s = cross(a - o, d) / cross(d, e)``, ``e = b - a``;
    parallel pairs never hit. All B x S pairs at once.

    :param origin: ray origin (x, y) [m].
    :param angles: (B,) ray directions [rad] in the same frame as the segments.
    :param seg_a: (S, 2) segment starts [m].
    :param seg_b: (S, 2) segment ends [m].
    """
    angles = np.asarray(angles, dtype=float)
    if seg_a.shape[0] == 0:
        return np.full(angles.shape, np.inf), np.full(angles.shape, -1)
    o = np.asarray(origin, dtype=float)
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)   # (B, 2)
    e = seg_b - seg_a                                        # (S, 2)
    w = seg_a - o                                            # (S, 2)
    denom = d[:, 0:1] * e[None, :, 1] - d[:, 1:2] * e[None, :, 0]       # (B, S)
    w_cross_e = w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]                   # (S,)
    w_cross_d = w[None, :, 0] * d[:, 1:2] - w[None, :, 1] * d[:, 0:1]   # (B, S)
    valid = np.abs(denom) > _PARALLEL_EPS
    safe = np.where(valid, denom, 1.0)
    t = w_cross_e[None, :] / safe
    s = w_cross_d / safe
    hit = valid & (t >= 0.0) & (s >= 0.0) & (s <= 1.0)
    t = np.where(hit, t, np.inf)
    index = t.argmin(axis=1)
    distance = t[np.arange(t.shape[0]), index]
    return distance, np.where(np.isfinite(distance), index, -1)


def halton(n: int, base: int) -> np.ndarray:
    """Return the first ``n`` terms (from index 1) of the van der Corput sequence in ``base``."""
    out = np.zeros(n)
    for i in range(n):
        k, f, value = i + 1, 1.0, 0.0
        while k > 0:
            f /= base
            value += f * (k % base)
            k //= base
        out[i] = value
    return out


def sample_area(polygon: np.ndarray, n: int) -> np.ndarray:
    """
    Return ``n`` points spread evenly over the polygon's area (Halton 2-3, rejection).

    Deterministic (no seed): the same shape always gets the same points, so scenario files need
    not store point lists.
    """
    if n <= 0:
        return np.zeros((0, 2))
    poly = np.asarray(polygon, dtype=float)
    low, high = poly.min(axis=0), poly.max(axis=0)
    fill = max(polygon_area(poly) / float(np.prod(high - low)), 1e-3)
    count = int(n / fill * 1.3) + 16
    while True:
        unit = np.stack([halton(count, 2), halton(count, 3)], axis=1)
        candidates = low + unit * (high - low)
        inside = candidates[points_in_polygon(candidates, poly)]
        if inside.shape[0] >= n:
            return inside[:n]
        count *= 2


def sample_edges(polygon: np.ndarray, n: int) -> np.ndarray:
    """Return ``n`` points evenly spaced by arc length along the polygon's boundary."""
    if n <= 0:
        return np.zeros((0, 2))
    a, b = polygon_edges(polygon)
    lengths = np.linalg.norm(b - a, axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
    arc = (np.arange(n) + 0.5) * cumulative[-1] / n
    edge = np.clip(np.searchsorted(cumulative, arc, side='right') - 1, 0, len(lengths) - 1)
    s = (arc - cumulative[edge]) / np.maximum(lengths[edge], _PARALLEL_EPS)
    return a[edge] + s[:, None] * (b[edge] - a[edge])


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - \
        (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def polygons_distance(p: np.ndarray, q: np.ndarray) -> float:
    """
    Return the distance [m] between two polygons; 0 when they touch, cross or nest.

    Disjoint polygons are nearest at a vertex of one and an edge of the other; crossing edges
    (two bars in an X have no vertex inside the other) are found with orientation tests.
    """
    if points_in_polygon(p[:1], q)[0] or points_in_polygon(q[:1], p)[0]:
        return 0.0
    pa, pb = polygon_edges(p)
    qa, qb = polygon_edges(q)
    a, b = pa[:, None, :], pb[:, None, :]
    c, d = qa[None, :, :], qb[None, :, :]
    crosses = ((_cross(a, b, c) * _cross(a, b, d) < 0.0)
               & (_cross(c, d, a) * _cross(c, d, b) < 0.0))
    if crosses.any():
        return 0.0
    return float(min(distance_to_boundary(p, q).min(), distance_to_boundary(q, p).min()))


def signed_distances_to_polygons(point: Sequence[float], polygons: Sequence[np.ndarray]
                                 ) -> np.ndarray:
    """
    Return the (P,) signed distance [m] of one point to each polygon, in one vectorised pass.

    Same values as :func:`signed_distance` per polygon; the edges of all polygons are stacked
    so a physics step costs a handful of numpy calls whatever the obstacle count.
    """
    if len(polygons) == 0:
        return np.zeros(0)
    p = np.asarray(point, dtype=float).reshape(2)
    a, b = polygons_to_segments(polygons)
    offsets = np.cumsum([0] + [poly.shape[0] for poly in polygons[:-1]])
    edge = b - a
    length_sq = np.maximum(np.einsum('ij,ij->i', edge, edge), _PARALLEL_EPS)
    s = np.clip(np.einsum('ij,ij->i', p - a, edge) / length_sq, 0.0, 1.0)
    distance = np.minimum.reduceat(np.linalg.norm(a + s[:, None] * edge - p, axis=1), offsets)
    straddles = (a[:, 1] > p[1]) != (b[:, 1] > p[1])
    with np.errstate(divide='ignore', invalid='ignore'):
        x_cross = a[:, 0] + (p[1] - a[:, 1]) * edge[:, 0] / edge[:, 1]
    crossings = (straddles & (p[0] < x_cross)).astype(int)
    inside = (np.add.reduceat(crossings, offsets) % 2) == 1
    return np.where(inside, -distance, distance)
