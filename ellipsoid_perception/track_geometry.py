"""
The tracker's ellipse geometry: canonical features, pi-periodic angles, shape-change noise.

Split from :mod:`ellipsoid_perception.tracking` (association and filtering) so the small,
separately tested formulas stand on their own.
"""
from __future__ import annotations

import math

from ellipsoid_common.ellipse import wrap_angle_pi
from ellipsoid_perception.geometry import Ellipse
import numpy as np


def wrap_half_pi(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle difference to (-pi/2, pi/2] [rad]: ellipse axes are pi-periodic."""
    return np.pi / 2 - np.mod(np.pi / 2 - angle, np.pi)


def canonical(ellipse: Ellipse) -> tuple[float, float, float, float, float]:
    """Return ``(cx, cy, r1, r2, theta)`` with ``r1 <= r2`` and ``theta`` in [0, pi)."""
    r1, r2, theta = ellipse.r1, ellipse.r2, ellipse.theta
    if r1 > r2:
        r1, r2, theta = r2, r1, theta + math.pi / 2
    return ellipse.cx, ellipse.cy, r1, r2, wrap_angle_pi(theta)


def is_near_circular(r1: float, r2: float, tolerance: float) -> bool:
    """Return True when ``(r2 - r1) / r2`` is below ``tolerance`` (the angle means nothing)."""
    return r2 <= 0.0 or (r2 - r1) / r2 < tolerance


def shape_change_covariance(previous: tuple, current: tuple, gain: float,
                            circular_tolerance: float) -> np.ndarray:
    """
    Position covariance (2x2) [m^2] of the centre shift a change of shape explains.

    An ellipse refitted to the same obstacle whose semi-axis changes by ``dr`` (one end of the
    fit moving by ``2 dr``) has its centre moved by up to ``dr`` along that axis, with no
    motion of the obstacle. Variance ``gain * dr2^2`` along the major axis (angle ``theta``)
    and ``gain * dr1^2`` along the minor one; isotropic with the larger of the two when
    either ellipse is near-circular (its axes are arbitrary).

    :param previous: the track's last measured ``(cx, cy, r1, r2, theta)``.
    :param current: this frame's matched ``(cx, cy, r1, r2, theta)``.
    """
    d_minor = (current[2] - previous[2]) ** 2 * gain
    d_major = (current[3] - previous[3]) ** 2 * gain
    if (is_near_circular(previous[2], previous[3], circular_tolerance)
            or is_near_circular(current[2], current[3], circular_tolerance)):
        return np.eye(2) * max(d_minor, d_major)
    c, s = math.cos(current[4]), math.sin(current[4])
    major, minor = np.array([c, s]), np.array([-s, c])
    return d_major * np.outer(major, major) + d_minor * np.outer(minor, minor)
