"""
Ellipse geometry in the paper's three forms (§III) and the OBB of two ellipses (eq. ratio).

Convention everywhere: semi-axes ``r1 <= r2``, ``theta`` in [0, pi) is the angle of the r2 axis.

The three forms of one ellipse with centre ``c`` and *shape matrix* ``M`` (SPD, eigenvalues
``1/r2^2`` along ``u2 = (cos theta, sin theta)`` and ``1/r1^2`` along ``u1 = (-sin, cos)``):

- standard:  ``(x - c)^T M (x - c) <= 1`` with ``M = R(theta)^T H(r1, r2) R(theta)``;
- general:   ``||A x + b|| <= 1`` with ``A = M^(1/2)`` (SPD) and ``b = -A c``;
- quadratic: ``x^T Aq x + 2 bq^T x + cq <= 0`` with ``Aq = M``, ``bq = -M c``,
  ``cq = c^T M c - 1`` (unique up to a positive factor; we return this normalisation).

The oriented bounding box (OBB) of two ellipses is the *minimum-area* rectangle containing both.
For a rectangle of orientation ``phi`` the tightest extents come from the ellipses' support
functions ``h(n) = n.c + sqrt(n^T M^-1 n)``, which are exact, so a box built this way contains
both ellipses for every ``phi`` (tangent to the union on all four sides). Only the orientation is
optimised numerically: a 1.4 degree grid over [0, pi/2) followed by eight zoom rounds, vectorised
over all pairs at once (``volume_ratio_matrix``), to ~4e-7 rad in the angle.
"""
from __future__ import annotations

from dataclasses import dataclass

# wrap_angle_pi is re-exported: callers of this module's geometry use it from here.
from ellipsoid_common.ellipse import Ellipse, wrap_angle_pi  # noqa: F401
import numpy as np

_COARSE_ANGLES = 64        # grid over [0, pi/2) for the OBB orientation
_ZOOM_ROUNDS = 8           # local refinement rounds around the best grid angle (x4 finer each)
_ZOOM_SAMPLES = 9          # samples per zoom round (odd: includes the current best)


def max_level_on(inner: Ellipse, outer: Ellipse, samples: int = 64) -> float:
    """
    Return ``max over inner's boundary of outer.level`` (<= 1 iff inner is inside outer).

    The maximum of a convex quadratic over an ellipse lies on its boundary; it is found on
    ``samples`` parameter angles and then refined by zooming around the best one, so thin
    ellipses are not missed between samples.
    """
    angles = np.linspace(0.0, 2.0 * np.pi, max(8, int(samples)), endpoint=False)
    step = angles[1] - angles[0]
    rot = inner.rotation

    def levels(phis: np.ndarray) -> np.ndarray:
        local = np.column_stack((inner.r2 * np.cos(phis), inner.r1 * np.sin(phis)))
        return outer.level(inner.center + local @ rot.T)

    values = levels(angles)
    best = float(angles[int(np.argmax(values))])
    best_value = float(values.max())
    for _ in range(_ZOOM_ROUNDS):
        phis = best + step * np.linspace(-1.0, 1.0, _ZOOM_SAMPLES)
        values = levels(phis)
        index = int(np.argmax(values))
        if values[index] > best_value:
            best, best_value = float(phis[index]), float(values[index])
        step /= 0.5 * (_ZOOM_SAMPLES - 1)
    return best_value


def max_levels_on(inners: list[Ellipse], outer: Ellipse | list[Ellipse], samples: int = 64
                  ) -> np.ndarray:
    """
    Return ``max_level_on(inner, outer, samples)`` for each inner, all searched at once.

    The same grid and zoom rounds as ``max_level_on``, on (inners, samples) arrays, with each
    boundary point written out as ``c + r2 cos(phi) u2 + r1 sin(phi) u1`` (equal up to
    rounding).

    :param outer: one ellipse for all inners, or one per inner.
    """
    def column(items: list[Ellipse], name: str) -> np.ndarray:
        return np.array([getattr(e, name) for e in items], dtype=float)[:, None]

    outers = outer if isinstance(outer, list) else [outer] * len(inners)
    cx, cy, r1, r2 = (column(inners, name) for name in ('cx', 'cy', 'r1', 'r2'))
    theta = column(inners, 'theta')
    ox, oy, o1, o2 = (column(outers, name) for name in ('cx', 'cy', 'r1', 'r2'))
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    cos_o, sin_o = np.cos(column(outers, 'theta')), np.sin(column(outers, 'theta'))

    def levels(phis: np.ndarray) -> np.ndarray:
        along_r2, across_r1 = r2 * np.cos(phis), r1 * np.sin(phis)
        dx = cx + along_r2 * cos_t - across_r1 * sin_t - ox
        dy = cy + along_r2 * sin_t + across_r1 * cos_t - oy
        along = (dx * cos_o + dy * sin_o) / o2
        across = (-dx * sin_o + dy * cos_o) / o1
        return along * along + across * across

    angles = np.linspace(0.0, 2.0 * np.pi, max(8, int(samples)), endpoint=False)
    step = angles[1] - angles[0]
    rows = np.arange(len(inners))
    values = levels(angles[None, :])
    index = np.argmax(values, axis=1)
    best, best_value = angles[index], values[rows, index]
    offsets = np.linspace(-1.0, 1.0, _ZOOM_SAMPLES)
    for _ in range(_ZOOM_ROUNDS):
        phis = best[:, None] + step * offsets
        values = levels(phis)
        index = np.argmax(values, axis=1)
        better = values[rows, index] > best_value
        best = np.where(better, phis[rows, index], best)
        best_value = np.where(better, values[rows, index], best_value)
        step /= 0.5 * (_ZOOM_SAMPLES - 1)
    return best_value


# ---------------------------------------------------------------------- oriented bounding box
@dataclass(frozen=True)
class OrientedBox:
    """A rectangle: centre [m], half extents [m] along ``(cos angle, sin angle)`` and across."""

    cx: float
    cy: float
    half_u: float    # half extent along the box direction [m]
    half_v: float    # half extent across [m]
    angle: float     # box direction [rad] in [0, pi/2)

    @property
    def area(self) -> float:
        """Area ``4 half_u half_v`` [m^2]."""
        return float(4.0 * self.half_u * self.half_v)

    def corners(self) -> np.ndarray:
        """Return the four corners [m], counter-clockwise, (4, 2)."""
        u = np.array([np.cos(self.angle), np.sin(self.angle)])
        v = np.array([-u[1], u[0]])
        signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)
        return (np.array([self.cx, self.cy]) + signs[:, :1] * self.half_u * u
                + signs[:, 1:] * self.half_v * v)

    def contains(self, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Return a bool mask of points inside the box (with absolute slack ``tol`` [m])."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        d = points - np.array([self.cx, self.cy])
        cos_a, sin_a = np.cos(self.angle), np.sin(self.angle)
        along = d[:, 0] * cos_a + d[:, 1] * sin_a
        across = -d[:, 0] * sin_a + d[:, 1] * cos_a
        return (np.abs(along) <= self.half_u + tol) & (np.abs(across) <= self.half_v + tol)


def _stack(ellipses: list[Ellipse]) -> tuple[np.ndarray, np.ndarray]:
    """Return centres (E, 2) and the (xx, xy, yy) entries of ``M^-1`` (E, 3)."""
    centres = np.array([[e.cx, e.cy] for e in ellipses], dtype=float).reshape(-1, 2)
    r1 = np.array([e.r1 for e in ellipses], dtype=float)
    r2 = np.array([e.r2 for e in ellipses], dtype=float)
    theta = np.array([e.theta for e in ellipses], dtype=float)
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    a2, b2 = r2 * r2, r1 * r1
    cov = np.column_stack((a2 * cos_t ** 2 + b2 * sin_t ** 2, (a2 - b2) * cos_t * sin_t,
                           a2 * sin_t ** 2 + b2 * cos_t ** 2))
    return centres, cov


def _pair_extents(ci: np.ndarray, covi: np.ndarray, cj: np.ndarray, covj: np.ndarray,
                  phis: np.ndarray) -> tuple[np.ndarray, ...]:
    """
    Exact extents of the union of ellipse pairs along ``phi`` and ``phi + pi/2``.

    :param ci, cj: centres of the pairs' ellipses (P, 2) [m], relative to any common origin.
    :param covi, covj: ``M^-1`` entries (xx, xy, yy) per pair (P, 3) [m^2].
    :param phis: orientations per pair (P, K) [rad].
    :return: ``(lo_u, hi_u, lo_v, hi_v)`` each (P, K) [m].
    """
    cos_p, sin_p = np.cos(phis), np.sin(phis)
    supports = (_SupportTerms(ci, covi), _SupportTerms(cj, covj))
    out = []
    for nx, ny in ((cos_p, sin_p), (-sin_p, cos_p)):
        out.extend(_terms_interval(*supports, nx, ny))
    return tuple(out)


class _SupportTerms:
    """
    Centre projections and half-widths of ellipses along normals, the column slices taken once.

    The OBB search evaluates the supports at 9 sets of angles per pair set; slicing the
    centres and covariances (and doubling ``cov_xy``) once instead of per evaluation saved
    ~7 % of ``volume_ratio_pairs`` (Map-5, map sensing), the same numbers bitwise.
    """

    def __init__(self, c: np.ndarray, cov: np.ndarray) -> None:
        self.cx, self.cy = c[:, :1], c[:, 1:]
        self.cxx, self.cxy2, self.cyy = cov[:, :1], 2.0 * cov[:, 1:2], cov[:, 2:]

    def along(self, nx: np.ndarray, ny: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the centre projection and half-width along unit normals ``(nx, ny)``."""
        projection = self.cx * nx + self.cy * ny
        half_width = np.sqrt(np.maximum(self.cxx * nx * nx + self.cxy2 * nx * ny
                                        + self.cyy * ny * ny, 0.0))
        return projection, half_width


def _terms_interval(first: _SupportTerms, second: _SupportTerms, nx: np.ndarray,
                    ny: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` [m] of the union of each pair on unit normals ``(nx, ny)``."""
    proj_i, sup_i = first.along(nx, ny)
    proj_j, sup_j = second.along(nx, ny)
    return (np.minimum(proj_i - sup_i, proj_j - sup_j),
            np.maximum(proj_i + sup_i, proj_j + sup_j))


def _min_area_orientation(ci: np.ndarray, covi: np.ndarray, cj: np.ndarray,
                          covj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return per pair the OBB orientation [rad] in [0, pi/2) and its area [m^2], (P,) each."""
    n_pairs = ci.shape[0]
    step = 0.5 * np.pi / _COARSE_ANGLES
    phis = np.broadcast_to(np.arange(_COARSE_ANGLES) * step, (n_pairs, _COARSE_ANGLES))

    supports = (_SupportTerms(ci, covi), _SupportTerms(cj, covj))

    def areas(angles: np.ndarray) -> np.ndarray:
        # u and v extents in one pass: the normals (cos, sin) and (-sin, cos) side by side.
        cos_p, sin_p = np.cos(angles), np.sin(angles)
        nx = np.concatenate((cos_p, -sin_p), axis=1)
        ny = np.concatenate((sin_p, cos_p), axis=1)
        lo, hi = _terms_interval(*supports, nx, ny)
        widths = hi - lo
        count = angles.shape[1]
        return widths[:, :count] * widths[:, count:]

    values = areas(phis)
    rows = np.arange(n_pairs)
    index = np.argmin(values, axis=1)
    best, best_area = phis[rows, index], values[rows, index]
    offsets = np.linspace(-1.0, 1.0, _ZOOM_SAMPLES)
    for _ in range(_ZOOM_ROUNDS):
        trial = best[:, None] + step * offsets
        values = areas(trial)
        index = np.argmin(values, axis=1)
        better = values[rows, index] < best_area
        best = np.where(better, trial[rows, index], best)
        best_area = np.where(better, values[rows, index], best_area)
        step /= 0.5 * (_ZOOM_SAMPLES - 1)
    return np.mod(best, 0.5 * np.pi), best_area


def oriented_bounding_box(e1: Ellipse, e2: Ellipse) -> OrientedBox:
    """Return the minimum-area rectangle containing both ellipses (see the module docstring)."""
    centres, cov = _stack([e1, e2])
    origin = centres.mean(axis=0)
    rel = centres - origin
    angle, _ = _min_area_orientation(rel[:1], cov[:1], rel[1:], cov[1:])
    lo_u, hi_u, lo_v, hi_v = (x[0, 0] for x in _pair_extents(
        rel[:1], cov[:1], rel[1:], cov[1:], angle[:, None]))
    phi = float(angle[0])
    u = np.array([np.cos(phi), np.sin(phi)])
    v = np.array([-u[1], u[0]])
    centre = origin + 0.5 * (lo_u + hi_u) * u + 0.5 * (lo_v + hi_v) * v
    return OrientedBox(float(centre[0]), float(centre[1]), float(0.5 * (hi_u - lo_u)),
                       float(0.5 * (hi_v - lo_v)), phi)


def volume_ratio(e1: Ellipse, e2: Ellipse) -> float:
    """Return the paper's ``(area1 + area2) / area(OBB(e1, e2))`` (eq. ratio)."""
    return float((e1.area + e2.area) / oriented_bounding_box(e1, e2).area)


def volume_ratio_matrix(ellipses: list[Ellipse]) -> np.ndarray:
    """
    Return the symmetric (E, E) matrix of ``volume_ratio`` for all pairs (diagonal 0).

    One vectorised evaluation for all ``E (E - 1) / 2`` pairs (``volume_ratio_pairs``).
    """
    count = len(ellipses)
    ratios = np.zeros((count, count))
    if count < 2:
        return ratios
    first, second = np.triu_indices(count, k=1)
    values = volume_ratio_pairs(ellipses, first, second)
    ratios[first, second] = values
    ratios[second, first] = values
    return ratios


def volume_ratio_pairs(ellipses: list[Ellipse], first: np.ndarray, second: np.ndarray
                       ) -> np.ndarray:
    """
    Return ``volume_ratio(ellipses[first[k]], ellipses[second[k]])`` per k, vectorised.

    Each pair is evaluated on its own (relative to the mean centre of all ``ellipses``), so a
    subset of pairs gets exactly the values ``volume_ratio_matrix`` gives them.
    """
    first, second = np.asarray(first, dtype=int), np.asarray(second, dtype=int)
    if first.size == 0:
        return np.zeros(0)
    centres, cov = _stack(ellipses)
    rel = centres - centres.mean(axis=0)
    _, obb_area = _min_area_orientation(rel[first], cov[first], rel[second], cov[second])
    areas = np.pi * np.array([e.r1 * e.r2 for e in ellipses])
    return (areas[first] + areas[second]) / obb_area


def volume_ratio_upper_bounds(ellipses: list[Ellipse], first: np.ndarray,
                              second: np.ndarray) -> np.ndarray:
    """
    Return an upper bound of ``volume_ratio`` per pair, from centres and shapes only.

    Any rectangle containing both ellipses contains their convex hull, which contains three
    disjoint pieces: the trapezoid between the two chords through the centres perpendicular to
    the centre line (area ``D (rho_i + rho_j)``, ``D`` the centre distance, ``rho`` the
    chord's half-length ``1 / sqrt(n^T M n)``) and, beyond each chord, half of that ellipse
    (area ``A / 2``). So ``ratio <= (A_i + A_j) / (D (rho_i + rho_j) + (A_i + A_j) / 2)``:
    pairs far apart for their size are rejected without the OBB search (the computed OBB is
    never smaller than the true minimum, so the bound holds for the computed ratio too).
    """
    first, second = np.asarray(first, dtype=int), np.asarray(second, dtype=int)
    centres = np.array([[e.cx, e.cy] for e in ellipses], dtype=float).reshape(-1, 2)
    r1 = np.array([e.r1 for e in ellipses], dtype=float)
    r2 = np.array([e.r2 for e in ellipses], dtype=float)
    theta = np.array([e.theta for e in ellipses], dtype=float)
    delta = centres[second] - centres[first]
    distance = np.hypot(delta[:, 0], delta[:, 1])
    apart = distance > 0.0                           # same centre: any chord, bound 2
    safe = np.where(apart, distance, 1.0)
    normal_x = np.where(apart, -delta[:, 1] / safe, 1.0)            # unit, across the line
    normal_y = np.where(apart, delta[:, 0] / safe, 0.0)

    def half_chord(index: np.ndarray) -> np.ndarray:
        along = normal_x * np.cos(theta[index]) + normal_y * np.sin(theta[index])
        across = -normal_x * np.sin(theta[index]) + normal_y * np.cos(theta[index])
        return 1.0 / np.sqrt((along / r2[index]) ** 2 + (across / r1[index]) ** 2)

    area_sum = np.pi * (r1[first] * r2[first] + r1[second] * r2[second])
    hull_area = distance * (half_chord(first) + half_chord(second)) + 0.5 * area_sum
    bound = area_sum / hull_area
    return np.where(np.isnan(bound), np.inf, bound)   # never reject a pair on a NaN


def covered_mask(ellipses: list[Ellipse], points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Return a bool mask: which points lie in at least one of the ellipses."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    mask = np.zeros(points.shape[0], dtype=bool)
    for ellipse in ellipses:
        mask |= ellipse.contains(points, tol)
    return mask
