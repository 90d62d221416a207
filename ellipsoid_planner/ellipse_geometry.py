"""
Ellipse geometry the planner needs: the enlarged ellipse and exact point-ellipse distances.

The convention of :mod:`ellipsoid_common.ellipse` (and of a Track): ``(cx, cy, r1, r2, theta)``,
centre [m], minor and major semi-axes ``r1 <= r2`` [m], ``theta`` the angle of the ``r2`` axis
[rad]. The ellipse frame has its x axis along ``r2``. The quadratic form (``< 1`` inside) is
:func:`ellipsoid_common.ellipse.ellipse_level`.
"""
from __future__ import annotations

from typing import Any, Sequence

from ellipsoid_common.ellipse import ellipse_level
import numpy as np

_BISECTION_STEPS = 48  # halves the root bracket 48 times: ~1e-14 of its length


def to_local(points: np.ndarray, cx: float, cy: float, theta: float) -> np.ndarray:
    """Express points in the ellipse frame: x along the ``r2`` axis (``R(θ) Δ``)."""
    delta = np.asarray(points, dtype=float) - np.array([cx, cy])
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * delta[..., 0] + s * delta[..., 1],
                     -s * delta[..., 0] + c * delta[..., 1]], axis=-1)


def enlarged_semi_axes(r1: float, r2: float, radius: float, method: str = 'minkowski'
                       ) -> tuple[float, float]:
    """
    Return the semi-axes ``(r1', r2')`` of an ellipse containing the ellipse grown by a disc.

    The enlarged ellipse keeps the centre and ``theta``; ``r1'`` grows ``r1``, ``r2'`` grows
    ``r2`` (so ``r1' <= r2'`` when ``r1 <= r2``).

    ``'additive'`` is Brito et al. 2019: ``(r1 + r, r2 + r)``. It is exact for circles but does
    NOT contain the grown ellipse when ``r2 >> r1`` (a needle of length 2 r2 grown by r is a
    stadium whose corners ``(±r2, ±r)`` lie outside ``(r2 + r, r)``).

    ``'minkowski'`` uses the outer family of the Minkowski sum of two ellipses: comparing support
    functions, ``h(u) = sqrt(r2²u₁² + r1²u₂²) + r`` and, by ``2xy <= t x² + y²/t``,
    ``h(u)² <= (1 + 1/t)(r2²u₁² + r1²u₂²) + (1 + t) r²`` for every ``t > 0``, so
    ``r2'² = (1 + 1/t) r2² + (1 + t) r²``, ``r1'² = (1 + 1/t) r1² + (1 + t) r²`` contains it.
    The ``t`` of smallest area is picked; for a circle it gives ``r1 + r`` exactly.

    :param r1: minor semi-axis [m].
    :param r2: major semi-axis [m].
    :param radius: disc radius (vehicle + margin) [m].
    :param method: ``'minkowski'`` or ``'additive'``.
    """
    big_r1, big_r2 = enlarged_semi_axes_many(np.array([r1]), np.array([r2]), radius, method)
    return float(big_r1[0]), float(big_r2[0])


def grown_track_axes(selected: Sequence[tuple[Any, Any]], radius: float,
                     method: str = 'minkowski') -> np.ndarray:
    """Return the (len(selected), 2) semi-axes ``(r1', r2')`` [m] of ``(track, _)`` pairs."""
    r1 = np.array([track.r1 for track, _ in selected], dtype=float)
    r2 = np.array([track.r2 for track, _ in selected], dtype=float)
    return np.stack(enlarged_semi_axes_many(r1, r2, radius, method), axis=-1).reshape(-1, 2)


def enlarged_semi_axes_many(r1: np.ndarray, r2: np.ndarray, radius: float,
                            method: str = 'minkowski') -> tuple[np.ndarray, np.ndarray]:
    """
    Return :func:`enlarged_semi_axes` of many ellipses at once, ``(r1', r2')`` arrays [m].

    One vectorised search over ``t`` for all ellipses: the planner grows every ellipse of
    every solve (their estimates change each frame), and one call per ellipse cost ~0.2 ms of
    numpy overhead each, 12 ellipses twice per solve (MPC and guide).
    """
    r1 = np.asarray(r1, dtype=float).reshape(-1)
    r2 = np.asarray(r2, dtype=float).reshape(-1)
    if method == 'additive' or radius <= 0.0:
        return r1 + max(radius, 0.0), r2 + max(radius, 0.0)
    if method != 'minkowski':
        raise ValueError(f'unknown enlargement {method!r}')
    lo = np.maximum(np.minimum(r2, r1), 1e-9)[:, None] / radius
    hi = np.maximum(np.maximum(r2, r1), 1e-9)[:, None] / radius
    # candidates: 129 geometrically spaced from lo / 4 to 4 hi, plus sqrt(lo hi), hi and lo
    log_lo, log_hi = np.log(lo / 4.0), np.log(hi * 4.0)
    grid = np.exp(log_lo + (log_hi - log_lo) * np.linspace(0.0, 1.0, 129)[None, :])
    t = np.concatenate([grid, np.sqrt(lo * hi), hi, lo], axis=1)
    major2 = (1.0 + 1.0 / t) * (r2 * r2)[:, None] + (1.0 + t) * radius * radius
    minor2 = (1.0 + 1.0 / t) * (r1 * r1)[:, None] + (1.0 + t) * radius * radius
    best = np.argmin(major2 * minor2, axis=1)
    rows = np.arange(len(r1))
    return np.sqrt(minor2[rows, best]), np.sqrt(major2[rows, best])


def signed_distance_local(local: np.ndarray, r1, r2, steps: int = _BISECTION_STEPS
                          ) -> np.ndarray:
    """
    Return the exact signed distance of points to an axis-aligned ellipse (< 0 inside).

    Eberly's method ("Distance from a point to an ellipse", 2013): by symmetry work in the
    first quadrant with ``e0 >= e1``; the closest boundary point is ``x_i = e_i² y_i / (t + e_i²)``
    where ``t`` is the unique root of ``F(t) = Σ (e_i y_i / (t + e_i²))² - 1`` above ``-e1²``,
    found by vectorised bisection. Points on the major axis inside the evolute have the closed
    form ``x0 = e0² y0 / (e0² - e1²)``.

    :param local: (..., 2) points in the ellipse frame (x along ``r2``) [m].
    :param r1: semi-axis along local y [m] (scalar or broadcastable to ``local[..., 0]``).
    :param r2: semi-axis along local x [m] (either may be the larger: they are sorted here).
    :param steps: bisection steps (each halves the root's bracket).
    """
    local = np.asarray(local, dtype=float)
    a = np.asarray(r2, dtype=float)
    b = np.asarray(r1, dtype=float)
    swap = b > a
    e0, e1 = np.where(swap, b, a), np.where(swap, a, b)
    y0 = np.abs(np.where(swap, local[..., 1], local[..., 0]))
    y1 = np.abs(np.where(swap, local[..., 0], local[..., 1]))
    x0, x1 = _closest_first_quadrant(y0, y1, e0, e1, steps)
    distance = np.hypot(x0 - y0, x1 - y1)
    inside = (y0 / e0) ** 2 + (y1 / e1) ** 2 < 1.0
    return np.where(inside, -distance, distance)


def _closest_first_quadrant(y0: np.ndarray, y1: np.ndarray, e0: np.ndarray, e1: np.ndarray,
                            steps: int = _BISECTION_STEPS) -> tuple[np.ndarray, np.ndarray]:
    """Return the closest ellipse point to ``(y0, y1) >= 0`` for semi-axes ``e0 >= e1 > 0``."""
    y0, y1, e0, e1 = np.broadcast_arrays(y0, y1, e0, e1)
    z0, z1 = e0 * y0, e1 * y1
    sq0, sq1 = e0 * e0, e1 * e1
    lo = -sq1 + z1
    hi = -sq1 + np.hypot(z0, z1)
    for _ in range(steps):
        t = 0.5 * (lo + hi)
        f = (z0 / (t + sq0)) ** 2 + (z1 / (t + sq1)) ** 2 - 1.0
        above = f > 0.0
        lo = np.where(above, t, lo)
        hi = np.where(above, hi, t)
    t = 0.5 * (lo + hi)
    with np.errstate(divide='ignore', invalid='ignore'):
        gx0 = sq0 * y0 / (t + sq0)
        gx1 = sq1 * y1 / (t + sq1)
        denom = sq0 - sq1
        axis_x0 = np.where(z0 < denom, sq0 * y0 / np.where(denom > 0.0, denom, 1.0), e0)
    axis_x0 = np.minimum(axis_x0, e0)
    axis_x1 = e1 * np.sqrt(np.clip(1.0 - (axis_x0 / e0) ** 2, 0.0, None))
    on_axis = y1 <= 0.0
    return np.where(on_axis, axis_x0, gx0), np.where(on_axis, axis_x1, gx1)


def signed_distance(points: np.ndarray, cx: float, cy: float, r1: float, r2: float,
                    theta: float) -> np.ndarray:
    """Return the exact signed distance [m] of points to a rotated ellipse (< 0 inside)."""
    return signed_distance_local(to_local(points, cx, cy, theta), r1, r2)


def boundary_points(cx: float, cy: float, r1: float, r2: float, theta: float,
                    count: int = 360) -> np.ndarray:
    """Return ``count`` points on the ellipse boundary, (count, 2) [m]."""
    phi = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    c, s = np.cos(theta), np.sin(theta)
    local_x, local_y = r2 * np.cos(phi), r1 * np.sin(phi)
    return np.stack([cx + c * local_x - s * local_y, cy + s * local_x + c * local_y], axis=-1)


def push_out(point: np.ndarray, side: np.ndarray, cx: float, cy: float, r1: float,
             r2: float, theta: float) -> np.ndarray:
    """
    Move ``point`` along ``±side`` to the boundary of an ellipse it lies inside.

    Solves ``q(point + λ side) = 1``, a quadratic ``qa λ² + qb λ + qc = 0`` in λ, and takes the
    root of smaller size (``+side`` on a tie); a point outside is returned unchanged. ``qa`` and
    ``qc + 1`` are the ellipse's quadratic form (``ellipse_level``) of ``side`` and of the
    point; ``qb`` is its bilinear form of the two, which ``ellipse_level`` does not give, so it
    is computed in the same frame (x along ``r2``). Used by the MPC's detour guess.
    """
    c, s = np.cos(theta), np.sin(theta)
    dx, dy = point[0] - cx, point[1] - cy
    p_along, p_across = c * dx + s * dy, -s * dx + c * dy
    d_along, d_across = c * side[0] + s * side[1], -s * side[0] + c * side[1]
    qa = ellipse_level(side[0], side[1], 0.0, 0.0, r1, r2, theta)
    qb = 2.0 * (p_along * d_along / r2 ** 2 + p_across * d_across / r1 ** 2)
    qc = ellipse_level(point[0], point[1], cx, cy, r1, r2, theta) - 1.0
    if qc >= 0.0 or qa <= 0.0:
        return point
    root = np.sqrt(qb * qb - 4.0 * qa * qc)
    forward, backward = (-qb + root) / (2.0 * qa), (-qb - root) / (2.0 * qa)
    step = forward if forward <= -backward + 1e-9 else backward
    return point + step * side


def right_of(direction: np.ndarray) -> np.ndarray:
    """Return the unit vector 90° clockwise of ``direction`` (``[0, 0]`` when it has no length)."""
    length = float(np.hypot(direction[0], direction[1]))
    if length < 1e-9:
        return np.zeros(2)
    return np.array([direction[1], -direction[0]]) / length
