"""
A rigid-body motion model for a track's Kalman filter (``tracker.motion.model``, issue 16).

The point a track follows is a point of a rigid body: the last centre carried by the
registration, then moved by what the view changed. A material point of a body that
translates at ``V`` and turns at ``omega`` has the velocity ``v = V + omega J r`` (``r`` its
offset from the turn centre, ``J`` the quarter turn), so ``dv/dt = omega J (v - V)``: its
velocity turns with the body. The constant-velocity filter (:mod:`.kalman`) cannot follow
that: on a plus turning in place at pi/2 rad/s its estimate trailed the truth by 20-30 deg.

``rigid_body`` appends ``V`` to the state, ``x = [px, py, theta, vx, vy, omega, Vx, Vy]``, so
``x[3:5]`` stays the velocity AT the tracked point and ``x[5]`` the turn rate; the prediction
over ``dt`` is ``v' = V + R(omega dt) (v - V)``, ``p' = p + V dt + dt R(omega dt / 2) (v - V)``
(the midpoint rule for the integral of ``R(omega s)``: 0.4 % off at 5 Hz and pi/2 rad/s),
an EKF with each track's own Jacobian, on all tracks at once. A new track has ``V = v`` with
``V - v`` of std ``turn_radius_std_m`` x ``initial_omega_std`` (``r`` unknown, about the size
of an obstacle); where ``omega`` is ~0 (a wall, a person) ``V`` drops out of the prediction and
the model is the constant-velocity one. When the tracked point moves by the view change
``delta`` its velocity moves along the rigid field: ``v += omega J delta``
(:func:`transport_velocity`).
"""
from __future__ import annotations

from dataclasses import dataclass

from ellipsoid_common.config_io import describe
import numpy as np

MOTION_MODELS = ('constant_velocity', 'rigid_body')
RIGID_DIM = 8                   # [px, py, theta, vx, vy, omega, Vx, Vy]
_J = np.array([[0.0, -1.0], [1.0, 0.0]])   # a quarter turn: J r is r turned by +90 deg


@dataclass
class MotionModelConfig:
    """The tracker's motion model (``tracker.motion``)."""

    model: str = describe(
        'constant_velocity', "Kalman motion model: 'constant_velocity' (x, y, theta, vx, vy, "
        "omega) or 'rigid_body' (the tracked point is a point of a body translating at V and "
        'turning at omega: its velocity turns with the body; V appended to the state; needs '
        "kalman 'batch'; ellipsoid_perception/rigid_model.py)", choices=MOTION_MODELS)
    turn_radius_std_m: float = describe(
        0.5, "rigid_body: std [m] of a new track's offset from its body's turn centre (about "
             "an obstacle's size): V - v starts with std this x initial_omega_std",
        low=0.0, high=100.0)
    body_accel_std: float = describe(
        0.5, "rigid_body: process noise of the body's translation V [m/s^2 std]",
        low=0.0, high=100.0)
    anchor_turn: bool = describe(
        False, "motion_source 'points' with displacement_measurement: the angle is an exact "
               "anchor after each update like the position, so each registration's turn is "
               'a turn-rate measurement of measurement_noise_theta / dt (not an absolute '
               'angle that is averaged with the last ones)')


def is_rigid(x: np.ndarray) -> bool:
    """Tell whether a state vector is the rigid-body one (``V`` appended)."""
    return x.shape[-1] == RIGID_DIM


def rotations(angles: np.ndarray) -> np.ndarray:
    """Return the (N, 2, 2) rotation matrices of ``angles`` (N,) [rad]."""
    c, s = np.cos(angles), np.sin(angles)
    return np.stack((np.stack((c, -s), axis=-1), np.stack((s, c), axis=-1)), axis=-2)


def pose_step(x: np.ndarray, dt: float) -> np.ndarray:
    """
    Return the predicted change of ``(px, py, theta)`` over ``dt`` [s] for one state.

    ``x[3:6] * dt`` for the constant-velocity state (the same arithmetic as its transition),
    the rigid-body prediction's position change for the extended one.
    """
    if not is_rigid(x):
        return x[3:6] * dt
    half = rotations(np.array([0.5 * x[5] * dt]))[0]
    moved = x[6:8] * dt + dt * half @ (x[3:5] - x[6:8])
    return np.array([moved[0], moved[1], x[5] * dt])


def rigid_transition(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the predicted states (N, 8) and the Jacobians ``F`` (N, 8, 8) of states ``x``.

    See the module docstring for the model; ``F`` is its derivative at ``x``.
    """
    n = x.shape[0]
    omega, body = x[:, 5], x[:, 6:8]
    offset = x[:, 3:5] - body                                   # v - V [m/s]
    half = rotations(0.5 * omega * dt)
    full = rotations(omega * dt)
    half_offset = np.einsum('nij,nj->ni', half, offset)
    full_offset = np.einsum('nij,nj->ni', full, offset)
    out = x.copy()
    out[:, 0:2] += body * dt + dt * half_offset
    out[:, 2] += omega * dt
    out[:, 3:5] = body + full_offset
    eye2 = np.eye(2)
    f = np.tile(np.eye(RIGID_DIM), (n, 1, 1))
    f[:, 0:2, 3:5] = dt * half
    f[:, 0:2, 6:8] = dt * eye2 - dt * half
    f[:, 0:2, 5] = 0.5 * dt * dt * half_offset @ _J.T
    f[:, 2, 5] = dt
    f[:, 3:5, 3:5] = full
    f[:, 3:5, 6:8] = eye2 - full
    f[:, 3:5, 5] = dt * full_offset @ _J.T
    return out, f


def rigid_process_noise(q6: np.ndarray, dt: float, config: MotionModelConfig) -> np.ndarray:
    """Return the (8, 8) process noise: the constant-velocity ``q6`` plus ``V``'s random walk."""
    q = np.zeros((RIGID_DIM, RIGID_DIM))
    q[:6, :6] = q6
    q[6, 6] = q[7, 7] = (config.body_accel_std * dt) ** 2
    return q


def rigid_prior(covariance6: np.ndarray, omega_var: float,
                config: MotionModelConfig) -> np.ndarray:
    """
    Extend a (6, 6) covariance with ``V = v - omega J r``, ``r ~ N(0, turn_radius_std_m^2)``.

    ``V`` is ``v``'s copy plus an independent ``omega J r`` of variance
    ``omega_var x turn_radius_std_m^2`` per axis (the second moment of ``omega r`` at a zero
    mean turn rate, where the linearised one would be 0).
    """
    copy = np.zeros((RIGID_DIM, 6))
    copy[:6, :6] = np.eye(6)
    copy[6:8, 3:5] = np.eye(2)
    covariance = copy @ covariance6 @ copy.T
    covariance[6, 6] += omega_var * config.turn_radius_std_m ** 2
    covariance[7, 7] += omega_var * config.turn_radius_std_m ** 2
    return covariance


def transport_velocity(kf, delta_m: np.ndarray) -> None:
    """
    Move a rigid state's velocity along the body's field as its point moves by ``delta_m``.

    ``v += omega J delta`` (``V`` and ``omega`` are the body's, unchanged), the covariance
    through its Jacobian (``delta`` is taken as exact: it is the view's measured change). A
    constant-velocity state is left as it is.
    """
    if not is_rigid(kf.x):
        return
    turned = _J @ np.asarray(delta_m, dtype=float)
    x = np.array(kf.x, dtype=float)
    x[3:5] += x[5] * turned
    jacobian = np.eye(RIGID_DIM)
    jacobian[3:5, 5] = turned
    kf.x = x
    kf.P = jacobian @ kf.P @ jacobian.T
