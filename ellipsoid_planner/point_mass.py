"""
The planner's point mass (``ṗ = v, v̇ = F / m``): its discrete step and the brake command.

Shared by the MPC (:mod:`ellipsoid_planner.mpc`, its dynamics constraints), the supervisor's
safe command and the benchmarks that roll a plan forward, so one model is used everywhere.
"""
from __future__ import annotations

import numpy as np

N_STATE = 4   # (px, py, vx, vy)
N_INPUT = 2   # (Fx, Fy)


def discrete_matrices(dt: float, mass: float, method: str = 'exact'
                      ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``(A_d, B_d)`` of the point mass ``ṗ = v, v̇ = F / m`` for a step ``dt``.

    ``'exact'``: zero-order hold on F, ``p⁺ = p + v dt + F dt² / 2m``, ``v⁺ = v + F dt / m``
    (exact for a force held over the step, what the simulator applies).
    ``'euler'``: the paper's ``(ξ⁺ - ξ) / dt = A ξ + B u``, i.e. ``p⁺ = p + v dt``.
    """
    a_d = np.eye(N_STATE)
    a_d[0, 2] = a_d[1, 3] = dt
    b_d = np.zeros((N_STATE, N_INPUT))
    b_d[2, 0] = b_d[3, 1] = dt / mass
    if method == 'exact':
        b_d[0, 0] = b_d[1, 1] = 0.5 * dt * dt / mass
    elif method != 'euler':
        raise ValueError(f'unknown discretisation {method!r}')
    return a_d, b_d


def simulate_point_mass(state: np.ndarray, force: np.ndarray, dt: float, mass: float = 1.0
                        ) -> np.ndarray:
    """Advance ``[px, py, vx, vy]`` by ``dt`` [s] under a constant force [N] (exact)."""
    a_d, b_d = discrete_matrices(dt, mass, 'exact')
    return a_d @ np.asarray(state, dtype=float) + b_d @ np.asarray(force, dtype=float)


def brake_command(state: np.ndarray, dt: float, mass: float, u_max: float) -> np.ndarray:
    """
    Return the force [N] that drives the velocity to zero in one step, within ``±u_max``.

    ``clip(-m v / dt, ±u_max)`` per axis; a non-finite velocity component gives 0 there, so the
    result is always finite.
    """
    velocity = np.asarray(state, dtype=float)[2:4]
    velocity = np.where(np.isfinite(velocity), velocity, 0.0)
    return np.clip(-mass * velocity / dt, -u_max, u_max)
