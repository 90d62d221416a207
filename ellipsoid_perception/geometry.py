"""Ellipse geometry in the paper's three forms (§III) and the OBB of two ellipses (eq. ratio).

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

import numpy as np

_COARSE_ANGLES = 64        # grid over [0, pi/2) for the OBB orientation
_ZOOM_ROUNDS = 8           # local refinement rounds around the best grid angle (x4 finer each)
_ZOOM_SAMPLES = 9          # samples per zoom round (odd: includes the current best)


def wrap_angle_pi(theta: float) -> float:
    """Return ``theta`` modulo pi in [0, pi) (an ellipse axis has no direction)."""
    wrapped = float(np.mod(theta, np.pi))
    return 0.0 if wrapped >= np.pi else wrapped   # np.mod may round up to pi itself


@dataclass(frozen=True)
class Ellipse:
    """An ellipse in standard form: ``(x - c)^T R(theta)^T H(r1, r2) R(theta) (x - c) <= 1``."""

    cx: float      # centre x [m]
    cy: float      # centre y [m]
    r1: float      # minor semi-axis [m]
    r2: float      # major semi-axis [m]
    theta: float   # angle of the r2 axis [rad], in [0, pi)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_axes(cls, cx: float, cy: float, a: float, b: float, theta: float) -> 'Ellipse':
        """Build a normalised ellipse from semi-axis ``a`` along ``theta`` and ``b`` across it.

        :param a: semi-axis [m] along direction ``theta``.
        :param b: semi-axis [m] along ``theta + pi/2``.
        :param theta: direction of ``a`` [rad], any value.
        """
        if a < b:   # the major axis is across: turn the frame by 90 degrees
            a, b, theta = b, a, theta + np.pi / 2.0
        return cls(float(cx), float(cy), float(b), float(a), float(wrap_angle_pi(theta)))

    def normalized(self) -> 'Ellipse':
        """Return the same set with ``r1 <= r2`` and ``theta`` in [0, pi)."""
        return Ellipse.from_axes(self.cx, self.cy, self.r2, self.r1, self.theta)

    @classmethod
    def from_shape_matrix(cls, center: np.ndarray, shape: np.ndarray) -> 'Ellipse':
        """Build from ``(x - c)^T M (x - c) <= 1`` with ``M`` SPD (closed-form 2x2 eigen).

        :param center: centre ``c`` [m], shape (2,).
        :param shape: shape matrix ``M`` [1/m^2], symmetric positive definite (2, 2).
        :raises ValueError: if ``M`` is not positive definite or not finite.
        """
        m11, m22 = float(shape[0, 0]), float(shape[1, 1])
        m12 = 0.5 * (float(shape[0, 1]) + float(shape[1, 0]))
        half_trace = 0.5 * (m11 + m22)
        radius = float(np.hypot(0.5 * (m11 - m22), m12))
        lam_small, lam_big = half_trace - radius, half_trace + radius
        if not (np.isfinite(lam_small) and np.isfinite(lam_big)) or lam_small <= 0.0:
            raise ValueError(f'shape matrix is not positive definite: {shape!r}')
        # Angle of the eigenvector of the largest eigenvalue (the minor axis direction); the
        # major axis (smallest eigenvalue) is perpendicular to it.
        phi_big = 0.5 * np.arctan2(2.0 * m12, m11 - m22)
        return cls(float(center[0]), float(center[1]), float(1.0 / np.sqrt(lam_big)),
                   float(1.0 / np.sqrt(lam_small)), float(wrap_angle_pi(phi_big + np.pi / 2)))

    @classmethod
    def from_general(cls, a_matrix: np.ndarray, b_vector: np.ndarray) -> 'Ellipse':
        """Build from the general form ``||A x + b|| <= 1`` (``A`` symmetric positive definite).

        ``M = A^T A`` and ``c = -A^-1 b``.
        """
        a_matrix = np.asarray(a_matrix, dtype=float)
        center = -np.linalg.solve(a_matrix, np.asarray(b_vector, dtype=float))
        return cls.from_shape_matrix(center, a_matrix.T @ a_matrix)

    @classmethod
    def from_quadratic(cls, aq: np.ndarray, bq: np.ndarray, cq: float) -> 'Ellipse':
        """Build from ``x^T Aq x + 2 bq^T x + cq <= 0`` (any positive scaling of the form).

        Completing the square: ``c = -Aq^-1 bq`` and ``M = Aq / (bq^T Aq^-1 bq - cq)``.

        :raises ValueError: if the set is empty or a single point (``bq^T Aq^-1 bq - cq <= 0``).
        """
        aq = np.asarray(aq, dtype=float)
        bq = np.asarray(bq, dtype=float)
        center = -np.linalg.solve(aq, bq)
        level = float(-bq @ center - cq)
        if not level > 0.0:
            raise ValueError('quadratic form describes an empty or single-point set')
        return cls.from_shape_matrix(center, aq / level)

    # ------------------------------------------------------------------ the three forms
    @property
    def center(self) -> np.ndarray:
        """Centre ``[cx, cy]`` [m]."""
        return np.array([self.cx, self.cy])

    @property
    def area(self) -> float:
        """Area ``pi r1 r2`` [m^2] (the paper's 'volume' in 2D)."""
        return float(np.pi * self.r1 * self.r2)

    @property
    def rotation(self) -> np.ndarray:
        """Columns ``[u2, u1]``: the major- and minor-axis unit vectors."""
        cos_t, sin_t = np.cos(self.theta), np.sin(self.theta)
        return np.array([[cos_t, -sin_t], [sin_t, cos_t]])

    def shape_matrix(self) -> np.ndarray:
        """Return ``M = R^T H R`` [1/m^2] of the standard form."""
        rot = self.rotation
        return (rot * np.array([self.r2 ** -2, self.r1 ** -2])) @ rot.T

    def covariance_matrix(self) -> np.ndarray:
        """Return ``M^-1`` [m^2] (the 'spread' matrix; support function ``sqrt(n^T M^-1 n)``)."""
        rot = self.rotation
        return (rot * np.array([self.r2 ** 2, self.r1 ** 2])) @ rot.T

    def general_form(self) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(A, b)`` of ``||A x + b|| <= 1`` with ``A = M^(1/2)`` SPD."""
        rot = self.rotation
        a_matrix = (rot * np.array([1.0 / self.r2, 1.0 / self.r1])) @ rot.T
        return a_matrix, -a_matrix @ self.center

    def quadratic_form(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Return ``(Aq, bq, cq)`` of ``x^T Aq x + 2 bq^T x + cq <= 0`` (``Aq = M``)."""
        shape = self.shape_matrix()
        center = self.center
        return shape, -shape @ center, float(center @ shape @ center - 1.0)

    # ------------------------------------------------------------------ queries
    def level(self, points: np.ndarray) -> np.ndarray:
        """Return ``(x - c)^T M (x - c)`` per point (<= 1 inside), vectorised.

        Computed in the ellipse frame from differences, so coordinates like 1e6 lose nothing.
        """
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        dx, dy = points[:, 0] - self.cx, points[:, 1] - self.cy
        cos_t, sin_t = np.cos(self.theta), np.sin(self.theta)
        along = (dx * cos_t + dy * sin_t) / self.r2
        across = (-dx * sin_t + dy * cos_t) / self.r1
        return along * along + across * across

    def contains(self, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Return a bool mask: which points satisfy ``level <= 1 + tol``."""
        return self.level(points) <= 1.0 + tol

    def boundary(self, n: int = 64) -> np.ndarray:
        """Return ``n`` points [m] evenly spaced in the parameter angle on the boundary, (n, 2)."""
        angles = np.linspace(0.0, 2.0 * np.pi, int(n), endpoint=False)
        local = np.column_stack((self.r2 * np.cos(angles), self.r1 * np.sin(angles)))
        return self.center + local @ self.rotation.T

    def scaled(self, factor: float) -> 'Ellipse':
        """Return the ellipse with both semi-axes multiplied by ``factor`` (same centre)."""
        return Ellipse(self.cx, self.cy, self.r1 * factor, self.r2 * factor, self.theta)

    def is_finite(self) -> bool:
        """Return True when every field is finite and both semi-axes are positive."""
        values = (self.cx, self.cy, self.r1, self.r2, self.theta)
        return bool(np.all(np.isfinite(values)) and self.r1 > 0.0 and self.r2 > 0.0)


def max_level_on(inner: Ellipse, outer: Ellipse, samples: int = 64) -> float:
    """Return ``max over inner's boundary of outer.level`` (<= 1 iff inner is inside outer).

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
    """Return ``max_level_on(inner, outer, samples)`` for each inner, all searched at once.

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
    """Exact extents of the union of ellipse pairs along ``phi`` and ``phi + pi/2``.

    :param ci, cj: centres of the pairs' ellipses (P, 2) [m], relative to any common origin.
    :param covi, covj: ``M^-1`` entries (xx, xy, yy) per pair (P, 3) [m^2].
    :param phis: orientations per pair (P, K) [rad].
    :return: ``(lo_u, hi_u, lo_v, hi_v)`` each (P, K) [m].
    """
    cos_p, sin_p = np.cos(phis), np.sin(phis)
    out = []
    for nx, ny in ((cos_p, sin_p), (-sin_p, cos_p)):
        out.extend(_union_interval(ci, covi, cj, covj, nx, ny))
    return tuple(out)


def _support(c: np.ndarray, cov: np.ndarray, nx: np.ndarray, ny: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Centre projection and half-width of each ellipse along unit normals ``(nx, ny)``."""
    projection = c[:, :1] * nx + c[:, 1:] * ny
    half_width = np.sqrt(np.maximum(cov[:, :1] * nx * nx + 2.0 * cov[:, 1:2] * nx * ny
                                    + cov[:, 2:] * ny * ny, 0.0))
    return projection, half_width


def _union_interval(ci: np.ndarray, covi: np.ndarray, cj: np.ndarray, covj: np.ndarray,
                    nx: np.ndarray, ny: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` [m] of the union of each pair projected on unit normals ``(nx, ny)``."""
    proj_i, sup_i = _support(ci, covi, nx, ny)
    proj_j, sup_j = _support(cj, covj, nx, ny)
    return (np.minimum(proj_i - sup_i, proj_j - sup_j),
            np.maximum(proj_i + sup_i, proj_j + sup_j))


def _union_widths(ci: np.ndarray, covi: np.ndarray, cj: np.ndarray, covj: np.ndarray,
                  nx: np.ndarray, ny: np.ndarray) -> np.ndarray:
    """Width [m] of the union of each pair along unit normals ``(nx, ny)`` (P, K)."""
    lo, hi = _union_interval(ci, covi, cj, covj, nx, ny)
    return hi - lo


def _min_area_orientation(ci: np.ndarray, covi: np.ndarray, cj: np.ndarray,
                          covj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return per pair the OBB orientation [rad] in [0, pi/2) and its area [m^2], (P,) each."""
    n_pairs = ci.shape[0]
    step = 0.5 * np.pi / _COARSE_ANGLES
    phis = np.broadcast_to(np.arange(_COARSE_ANGLES) * step, (n_pairs, _COARSE_ANGLES))

    def areas(angles: np.ndarray) -> np.ndarray:
        # u and v extents in one pass: the normals (cos, sin) and (-sin, cos) side by side.
        cos_p, sin_p = np.cos(angles), np.sin(angles)
        nx, ny = np.hstack((cos_p, -sin_p)), np.hstack((sin_p, cos_p))
        widths = _union_widths(ci, covi, cj, covj, nx, ny)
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
    """Return the symmetric (E, E) matrix of ``volume_ratio`` for all pairs (diagonal 0).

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
    """Return ``volume_ratio(ellipses[first[k]], ellipses[second[k]])`` per k, vectorised.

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
    """Return an upper bound of ``volume_ratio`` per pair, from centres and shapes only.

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
