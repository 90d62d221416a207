"""
The obstacles as the MPC takes them: a track's ellipse carried to the solve time, and its checks.

An ellipse is stamped when its frame was sensed; the MPC plans from ``t_now``, so each one is
first moved to ``t_now`` with its own velocity and turn rate (a bounded extrapolation), then
over the horizon inside the NLP (:mod:`ellipsoid_planner.mpc`). :func:`collision_level` is the
one collision constraint: the NLP builds it on CasADi symbols, the check of a plan against the
ellipses left out of a smaller NLP (:mod:`ellipsoid_planner.obstacle_slots`) on numpy arrays.
"""
from __future__ import annotations

import math
from typing import Any, Callable

from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_common.track import Track
import numpy as np


def extrapolate_track(track: Track, t_now: float, max_age: float) -> tuple[float, float, float]:
    """
    Return the ellipse centre and angle ``(cx, cy, theta)`` at ``t_now`` [m, m, rad].

    The age ``t_now - stamp`` is clipped to ``[0, max_age]`` so a badly stale estimate is not
    flung across the map.
    """
    age = min(max(t_now - track.stamp, 0.0), max_age)
    return (track.cx + track.vx * age, track.cy + track.vy * age, track.theta + track.omega * age)


def finite_track(track: Track) -> bool:
    """Tell whether every field of ``track`` is finite and both semi-axes are positive."""
    values = (track.stamp, track.cx, track.cy, track.r1, track.r2, track.theta, track.vx,
              track.vy, track.omega)
    return all(math.isfinite(v) for v in values) and track.r1 > 0.0 and track.r2 > 0.0


def swept_term(step_level: Any) -> Any:
    """
    Return ``ℓ² / 4``: ``c >= 1 + ℓ² / 4`` at both ends keeps the whole step off the ellipse.

    ``step_level`` = ``ℓ²`` is the ellipse's quadratic form of one step's displacement relative
    to the ellipse (velocity × dt): the squared step length in the frame where the enlarged
    ellipse is the unit disc. In that frame a point ``(1 - τ) a + τ b`` of the step from ``a``
    to ``b`` has ``|·|² = (1 - τ)|a|² + τ|b|² - τ(1 - τ) ℓ² >= min(|a|², |b|²) - ℓ² / 4``, so
    both ends at ``c >= 1 + ℓ² / 4`` keep every point at ``>= 1``: the vehicle disc stays off
    the ellipse *between* the samples, and no step can jump across an ellipse. A sampled
    constraint alone let a 10 m/s plan (0.5 m per step) cut 0.05 m into an ellipse, and random
    seed 1012 collided that way. Using the stage's velocity for both adjacent steps, a
    parabolic (zero-order-hold) step and a turning ellipse make errors of order
    ``u_max dt² / m`` (~0.03 m), which the safety margin covers.
    """
    return 0.25 * step_level


def collision_level(state: tuple[Any, Any, Any, Any], ellipse: tuple[Any, ...], t: Any,
                    dt: float, swept: bool, cos: Callable[[Any], Any] = np.cos,
                    sin: Callable[[Any], Any] = np.sin) -> Any:
    """
    Return the collision constraint's level ``c - sweep`` (>= 1: the stage is clear).

    ``c`` is the quadratic form of the enlarged ellipse moved to ``t`` (centre with its
    velocity, angle with its turn rate); ``sweep`` is :func:`swept_term` of the step relative
    to the moving, turning ellipse when ``swept``, else 0. Arithmetic only, so it evaluates
    CasADi expressions (the NLP, with ``cos=casadi.cos``, ``sin=casadi.sin``) and broadcasting
    numpy arrays (the check of a plan against left-out ellipses) alike.

    :param state: the stage's ``(px, py, vx, vy)`` [m, m/s].
    :param ellipse: ``(cx, cy, r1, r2, theta, vx, vy, omega)`` of the enlarged ellipse at the
        present [m, rad, m/s, rad/s].
    :param t: time after the present [s].
    :param dt: the MPC step [s] (the swept step's duration).
    :param swept: subtract the swept term.
    """
    px, py, vx, vy = state
    cx, cy, r1, r2, theta, ovx, ovy, omega = ellipse
    cx_t, cy_t, theta_t = cx + ovx * t, cy + ovy * t, theta + omega * t
    level = ellipse_level(px, py, cx_t, cy_t, r1, r2, theta_t, cos=cos, sin=sin)
    if not swept:
        return level
    # the vehicle's velocity in the ellipse's moving, turning body frame [m/s]
    relative_vx = vx - ovx + omega * (py - cy_t)
    relative_vy = vy - ovy - omega * (px - cx_t)
    return level - swept_term(ellipse_level(relative_vx * dt, relative_vy * dt, 0.0, 0.0,
                                            r1, r2, theta_t, cos=cos, sin=sin))
