"""
The cold start guess of a solve without a guide path: the straight line, pushed off ellipses.

Split from :mod:`ellipsoid_planner.mpc` (which calls it on the first solve and after a failure)
so that it takes the stage times of any plan-step schedule
(:mod:`ellipsoid_planner.step_schedule`).
"""
from __future__ import annotations

from ellipsoid_planner.ellipse_geometry import push_out, right_of
from ellipsoid_planner.point_mass import N_STATE
import numpy as np


def detour_guess(state: np.ndarray, goal: np.ndarray, rows: np.ndarray, times: np.ndarray,
                 guess_speed: float) -> np.ndarray:
    """
    Return a (N+1, 4) state guess: the straight line to the goal pushed out of obstacles.

    Each stage point inside a predicted enlarged ellipse (``rows``,
    :data:`~ellipsoid_planner.obstacle_slots.ROW_FIELDS`) is moved sideways (perpendicular to
    the way to the goal) to just outside it, on the nearer side, right on a tie.

    :param times: (N+1,) the stage times [s] (0 first).
    :param guess_speed: the guess's largest speed [m/s].
    """
    heading = goal - state[0:2]
    distance = float(np.hypot(*heading))
    direction = heading / distance if distance > 1e-9 else np.zeros(2)
    speed = min(distance / times[-1], guess_speed)       # [m/s]
    x = np.zeros((len(times), N_STATE))
    x[:, 0:2] = state[0:2] + np.outer(times * speed, direction)
    x[:, 2:4] = speed * direction
    x[0] = state
    side = right_of(direction) if distance > 1e-9 else np.array([0.0, -1.0])
    for i in range(1, len(times)):
        for cx, cy, r1, r2, theta, vx, vy, omega in rows:
            x[i, 0:2] = push_out(x[i, 0:2], side, cx + vx * times[i], cy + vy * times[i],
                                 1.1 * r1, 1.1 * r2, theta + omega * times[i])
    return x
