"""
The vehicles: the paper's point mass (§V) and a differential-drive (unicycle) base.

Point mass: state ``xi = [px, py, vx, vy]``, input ``u = [Fx, Fy]``,
``xi_dot = A xi + B u`` with ``A = [[0, I], [0, 0]]`` and ``B = [[0], [I / m]]``.
Unicycle: state ``[x, y, theta, v, omega]``, input ``[v, omega]`` (a ``cmd_vel``), with speed,
turn-rate and acceleration limits (:class:`Unicycle`).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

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

    def brake_command(self, state: np.ndarray, period_s: float) -> np.ndarray:
        """Return the command of a timed-out base: :meth:`brake_force` [N]."""
        return self.brake_force(state, period_s)

    def coast_command(self, state: np.ndarray) -> np.ndarray:
        """Return the force of a coasting point mass on a command timeout: zero [N]."""
        return np.zeros(2)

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


def arc_step(pose: np.ndarray, speed: float, yaw_rate: float, dt: float) -> np.ndarray:
    """
    Return ``[x, y, theta]`` after ``dt`` [s] at constant ``speed`` [m/s] and ``yaw_rate``.

    The exact unicycle arc, written as its chord so it stays exact at ``yaw_rate = 0``: the
    chord has length ``v dt sin(w dt / 2) / (w dt / 2)`` and points along ``theta + w dt / 2``.
    """
    x, y, theta = (float(value) for value in pose[:3])
    half = 0.5 * yaw_rate * dt
    chord = speed * dt * (math.sin(half) / half if abs(half) > 1e-12 else 1.0)
    return np.array([x + chord * math.cos(theta + half), y + chord * math.sin(theta + half),
                     theta + 2.0 * half])


def _ramp(current: float, target: float, max_change: float) -> float:
    """Return ``current`` moved towards ``target`` by at most ``max_change``."""
    return current + min(max(target - current, -max_change), max_change)


@dataclass
class Unicycle:
    """
    A differential-drive base: state ``[x, y, theta, v, omega]``, input ``[v_cmd, omega_cmd]``.

    ``(x, y)`` is the axle centre (the vehicle disc's centre), ``theta`` the heading [rad],
    ``v`` the forward speed [m/s] and ``omega`` the turn rate [rad/s]. The base is
    velocity-controlled, as a real one: the command is clipped to the speed and turn-rate
    limits, and the actual ``(v, omega)`` move towards it by at most the acceleration limits
    per physics step (then held over the step: the pose follows the exact arc,
    :func:`arc_step`).
    """

    max_speed_mps: float = 3.0           # |v| limit [m/s] (reverse allowed)
    max_yaw_rate_rps: float = 6.0        # |omega| limit [rad/s]
    max_accel_mps2: float = 10.0         # |dv/dt| limit [m/s^2]
    max_yaw_accel_rps2: float = 40.0     # |domega/dt| limit [rad/s^2]

    def clip_command(self, command: np.ndarray) -> np.ndarray:
        """Return ``[v, omega]`` clipped to the speed and turn-rate limits."""
        v, omega = np.asarray(command, dtype=float).reshape(2)
        return np.array([min(max(v, -self.max_speed_mps), self.max_speed_mps),
                         min(max(omega, -self.max_yaw_rate_rps), self.max_yaw_rate_rps)])

    def brake_command(self, state: np.ndarray, period_s: float) -> np.ndarray:
        """Return the command of a timed-out base: ``(0, 0)``, reached at the decel limits."""
        return np.zeros(2)

    def coast_command(self, state: np.ndarray) -> np.ndarray:
        """Return the command that keeps the current ``(v, omega)`` (no new command)."""
        return np.asarray(state, dtype=float)[3:5].copy()

    def step(self, state: np.ndarray, command: np.ndarray, dt: float) -> np.ndarray:
        """Advance ``[x, y, theta, v, omega]`` by one physics step ``dt`` [s] under ``command``."""
        state = np.asarray(state, dtype=float)
        v_cmd, omega_cmd = self.clip_command(command)
        v = _ramp(float(state[3]), v_cmd, self.max_accel_mps2 * dt)
        omega = _ramp(float(state[4]), omega_cmd, self.max_yaw_accel_rps2 * dt)
        return np.concatenate([arc_step(state, v, omega, dt), [v, omega]])

    @staticmethod
    def odometry_state(state: np.ndarray) -> np.ndarray:
        """Return the axle's ``[px, py, vx, vy]`` (velocity in the fixed frame) of a state."""
        x, y, theta, v = (float(value) for value in state[:4])
        return np.array([x, y, v * math.cos(theta), v * math.sin(theta)])
