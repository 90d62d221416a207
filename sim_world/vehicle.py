"""
The paper's point-mass vehicle (§V): state ``xi = [px, py, vx, vy]``, input ``u = [Fx, Fy]``.

``xi_dot = A xi + B u`` with ``A = [[0, I], [0, 0]]`` and ``B = [[0], [I / m]]``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def saturate_force(force: np.ndarray, max_force: float) -> np.ndarray:
    """Clip each force component to ``[-max_force, max_force]`` [N] (Table I ``u_max``)."""
    return np.clip(np.asarray(force, dtype=float).reshape(2), -max_force, max_force)


def propagate(state: np.ndarray, accel: np.ndarray, dt: float) -> np.ndarray:
    """
    Return the state after ``dt`` [s] of constant acceleration ``accel`` [m/s^2].

    Exact for ``xi_dot = A xi + B u`` with ``u`` held constant (zero-order hold):
    ``p' = p + v dt + a dt^2 / 2``, ``v' = v + a dt``.
    """
    p, v = state[:2], state[2:]
    return np.concatenate([p + v * dt + 0.5 * accel * dt * dt, v + accel * dt])


@dataclass
class PointMass:
    """Point-mass dynamics with per-axis force saturation and a per-axis velocity clip."""

    mass_kg: float = 1.0          # [kg]
    max_force_n: float = 20.0     # [N] per axis
    max_speed_mps: float = 20.0   # [m/s] per axis

    def brake_force(self, state: np.ndarray, period_s: float) -> np.ndarray:
        """
        Return the force [N] that brings ``state``'s velocity to rest, held for ``period_s``.

        A real base on a command timeout: each axis decelerates with at most ``max_force_n``
        and, once it can stop within the period, with exactly the force that ends the period at
        rest (never into reverse). Recomputed every period, the vehicle stops within
        ``|v| m / max_force_n`` rounded up to a period, and within ``v^2 / (2 max_force_n / m)``
        plus at most ``max_force_n / m * period_s^2 / 8`` per axis.
        """
        velocity = np.asarray(state, dtype=float)[2:4]
        return saturate_force(-velocity * self.mass_kg / period_s, self.max_force_n)

    def step(self, state: np.ndarray, force: np.ndarray, dt: float) -> np.ndarray:
        """
        Advance ``state`` by one physics step ``dt`` [s] under ``force`` [N] (saturated here).

        The velocity clip (Table I ``xi_max``) is applied after the exact step; as long as the
        speed stays inside the bound this is the analytic trajectory.
        """
        accel = saturate_force(force, self.max_force_n) / self.mass_kg
        new = propagate(np.asarray(state, dtype=float), accel, dt)
        new[2:] = np.clip(new[2:], -self.max_speed_mps, self.max_speed_mps)
        return new
