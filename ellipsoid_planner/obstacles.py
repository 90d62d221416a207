"""
The obstacles as the MPC takes them: a track's ellipse carried to the solve time, and its checks.

An ellipse is stamped when its frame was sensed; the MPC plans from ``t_now``, so each one is
first moved to ``t_now`` with its own velocity and turn rate (a bounded extrapolation), then
over the horizon inside the NLP (:mod:`ellipsoid_planner.mpc`).
"""
from __future__ import annotations

import math

from ellipsoid_common.track import Track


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
