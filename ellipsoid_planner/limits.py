"""
The physical limit the planner is measured against: the bang-bang time of a rest-to-rest move.

The vehicle is a point mass with ``|F| <= u_max`` and ``|v| <= v_max`` *per axis*, so the axes
are independent and the fastest rest-to-rest move is bang-bang on each axis; the slower axis
sets the time. Every report and test that quotes "the bound" calls :func:`bang_bang_time`.
"""
from __future__ import annotations

import math

import numpy as np


def bang_bang_time(start, goal, u_max: float = 20.0, mass: float = 1.0,
                   v_max: float = 20.0) -> float:
    """
    Return the shortest rest-to-rest time [s] from ``start`` to ``goal`` [m].

    Per axis with distance ``d``: full force then full brake, ``2 sqrt(d m / u_max)``, or, when
    the peak speed ``sqrt(d u_max / m)`` would exceed ``v_max``, accelerate, cruise at
    ``v_max`` and brake, ``d / v_max + v_max m / u_max``. The result is the larger axis time:
    ``2 sqrt(d / 20)`` for an axis-aligned distance ``d`` with the default bounds, and
    ``2 sqrt(d / (20 sqrt 2))`` along a diagonal.
    """
    delta = np.abs(np.asarray(goal, dtype=float)[:2] - np.asarray(start, dtype=float)[:2])
    accel = u_max / mass   # [m/s^2]
    times = []
    for d in delta:
        if math.sqrt(d * accel) <= v_max:
            times.append(2.0 * math.sqrt(d / accel))
        else:
            times.append(d / v_max + v_max / accel)
    return float(max(times))
