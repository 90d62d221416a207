"""
The one ellipse of ellipsoid_nav: its axis convention and its quadratic form.

Convention everywhere (perception, the ``/ellipses`` table, the planner, the tools): semi-axes
``r1 <= r2`` (minor, major) [m]; ``theta`` in [0, pi) is the angle of the ``r2`` (major) axis
[rad]. A point ``x`` is inside when ``level(x) = (x - c)^T R(theta)^T H(r1, r2) R(theta)
(x - c) <= 1``, with ``H = diag(1/r2^2, 1/r1^2)`` in the ellipse frame (major axis first).

``ellipse_level`` is the one implementation of that quadratic form. It uses only arithmetic
and ``cos``/``sin``, so it evaluates numpy arrays and (given ``cos=casadi.cos`` and
``sin=casadi.sin``) CasADi expressions alike: the planner's avoidance constraint and
perception's point test are the same function.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


def ellipse_level(px: Any, py: Any, cx: Any, cy: Any, r1: Any, r2: Any, theta: Any,
                  cos: Callable[[Any], Any] = np.cos, sin: Callable[[Any], Any] = np.sin
                  ) -> Any:
    """
    Return ``(x - c)^T M (x - c)`` of points ``(px, py)`` (<= 1 inside; 1 on the boundary).

    Computed in the ellipse frame from differences, so coordinates like 1e6 m lose nothing.

    :param px: point x [m] (scalar, array or symbolic expression); likewise ``py``.
    :param cx: centre x [m]; likewise ``cy``.
    :param r1: minor semi-axis [m]; ``r2``: major semi-axis [m].
    :param theta: angle of the ``r2`` axis [rad].
    :param cos: the cosine of the arithmetic in use (``np.cos``, ``casadi.cos``).
    :param sin: the sine likewise.
    """
    dx, dy = px - cx, py - cy
    cos_t, sin_t = cos(theta), sin(theta)
    along = (dx * cos_t + dy * sin_t) / r2
    across = (-dx * sin_t + dy * cos_t) / r1
    return along * along + across * across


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
        """
        Build a normalised ellipse from semi-axis ``a`` along ``theta`` and ``b`` across it.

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
        """
        Build from ``(x - c)^T M (x - c) <= 1`` with ``M`` SPD (closed-form 2x2 eigen).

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
        """
        Build from the general form ``||A x + b|| <= 1`` (``A`` symmetric positive definite).

        ``M = A^T A`` and ``c = -A^-1 b``.
        """
        a_matrix = np.asarray(a_matrix, dtype=float)
        center = -np.linalg.solve(a_matrix, np.asarray(b_vector, dtype=float))
        return cls.from_shape_matrix(center, a_matrix.T @ a_matrix)

    @classmethod
    def from_quadratic(cls, aq: np.ndarray, bq: np.ndarray, cq: float) -> 'Ellipse':
        """
        Build from ``x^T Aq x + 2 bq^T x + cq <= 0`` (any positive scaling of the form).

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
        """Return ``(x - c)^T M (x - c)`` per point (<= 1 inside), vectorised."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        return ellipse_level(points[:, 0], points[:, 1], self.cx, self.cy, self.r1, self.r2,
                             self.theta)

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
