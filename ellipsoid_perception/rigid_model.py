"""
A rigid-body motion model for a track's Kalman filter (``tracker.motion.model``, issue 16).

The point a track follows is a point of a rigid body: the last centre carried by the
registration, then moved by what the view changed. A material point of a body that
translates at ``V`` and turns at ``omega`` has the velocity ``v = V + omega J r`` (``r`` its
offset from the turn centre, ``J`` the quarter turn), so ``dv/dt = omega J (v - V)``: its
velocity turns with the body. The constant-velocity filter (:mod:`.kalman`) cannot follow
that: on a plus turning in place at pi/2 rad/s its estimate trailed the truth by 20-30 deg.

``rigid_body`` appends the offset ``r`` to the state, ``x = [px, py, theta, vx, vy, omega,
rx, ry]``, so ``x[3:5]`` stays the velocity AT the tracked point and ``x[5]`` the turn rate.
With ``u = omega J r = v - V`` the prediction over ``dt`` is ``r' = R(omega dt) r``,
``v' = v - u + R(omega dt) u`` and ``p' = p + (v - u) dt + dt R(omega dt / 2) u`` (the midpoint
rule for the integral of ``R(omega s)``: 0.4 % off at 5 Hz and pi/2 rad/s), an EKF with each
track's own Jacobian, on all tracks at once. ``r`` rather than ``V`` because it is bounded by
the obstacle's size whatever the turn rate: a new track has ``r ~ N(0, turn_radius_std_m^2)``
(the body turns about the point until its velocity shows otherwise), and where ``omega`` is ~0
(a wall, a person) ``u`` vanishes and the model is the constant-velocity one. When the tracked
point moves by the view change ``delta`` it moves along the rigid field: ``v += omega J delta``,
``r += delta`` (:func:`transport_velocity`). The velocity now depends on the turn rate, so a
registration's outlier turn is kept out (``turn_gate``) and the offset bounded
(``max_offset_m``).
"""
from __future__ import annotations

from dataclasses import dataclass

from ellipsoid_common.config_io import describe
import numpy as np

MOTION_MODELS = ('constant_velocity', 'rigid_body')
UNMEASURED_ANGLE_VAR = 1e6      # [rad^2] an angle measurement that says nothing
RIGID_DIM = 8                   # [px, py, theta, vx, vy, omega, rx, ry]
_J = np.array([[0.0, -1.0], [1.0, 0.0]])   # a quarter turn: J r is r turned by +90 deg


@dataclass
class MotionModelConfig:
    """The tracker's motion model (``tracker.motion``)."""

    model: str = describe(
        'constant_velocity', "Kalman motion model: 'constant_velocity' (x, y, theta, vx, vy, "
        "omega) or 'rigid_body' (the tracked point is a point of a turning rigid body: its "
        'velocity turns with the body; its offset from the turn centre appended to the state; '
        "needs kalman 'batch'; ellipsoid_perception/rigid_model.py)", choices=MOTION_MODELS)
    turn_radius_std_m: float = describe(
        0.5, "rigid_body: std [m] of a new track's offset from its body's turn centre (about "
             "an obstacle's size; the offset's mean is 0: the body turns about the point)",
        low=0.0, high=100.0)
    offset_drift_mps: float = describe(
        0.1, "rigid_body: process noise of the tracked point's offset from the turn centre, "
             'a random walk [m/s std] (the tracked point is not exactly a material point)',
        low=0.0, high=100.0)
    max_offset_m: float = describe(
        1.0, 'rigid_body: the offset from the turn centre is held within this [m] (about the '
             'largest obstacle half-size): a wrong turn rate makes a large offset a large '
             'wrong velocity; 0 = not bounded', low=0.0, high=100.0)
    turn_gate: float = describe(
        3.0, 'rigid_body: an angle innovation beyond this many standard deviations is not '
             "measured that frame (a registration's outlier turn would swing the velocity "
             'through the offset); 0 = no gate', low=0.0, high=100.0)
    min_turn_rps: float = describe(
        0.3, 'rigid_body: a track turning slower than this [rad/s] keeps its offset at 0 with '
             "the prior's variance (it turns about its tracked point: constant velocity), so "
             'a noisy turn rate of a body that does not turn moves no velocity; 0 = never',
        low=0.0, high=100.0)
    min_turn_sd: float = describe(
        3.0, 'rigid_body: ... and so does one whose turn rate is within this many of its '
             'standard deviations of 0 (a young piece whose turn rate is not known yet: a '
             'wrong one swings a coasting velocity by omega x offset); 0 = the rate alone '
             'decides', low=0.0, high=100.0)
    anchor_turn: bool = describe(
        False, "motion_source 'points' with displacement_measurement: the angle is an exact "
               "anchor after each update like the position, so each registration's turn is "
               'a turn-rate measurement of measurement_noise_theta / dt (not an absolute '
               'angle that is averaged with the last ones)')


def is_rigid(x: np.ndarray) -> bool:
    """Tell whether a state vector is the rigid-body one (the offset ``r`` appended)."""
    return x.shape[-1] == RIGID_DIM


def rotations(angles: np.ndarray) -> np.ndarray:
    """Return the (N, 2, 2) rotation matrices of ``angles`` (N,) [rad]."""
    c, s = np.cos(angles), np.sin(angles)
    return np.stack((np.stack((c, -s), axis=-1), np.stack((s, c), axis=-1)), axis=-2)


def pose_step(x: np.ndarray, dt: float) -> np.ndarray:
    """
    Return the change of ``(px, py, theta)`` over the ``dt`` [s] that led to the state ``x``.

    ``x`` is a prediction ``dt`` ahead of the last update, so ``x[:3]`` minus this is the pose
    that update left and this is the displacement the registration should find.
    ``x[3:6] * dt`` for the constant-velocity state (the same arithmetic as its transition);
    for the rigid-body one ``V dt + dt R(-omega dt / 2) u`` with ``u = omega J r = v - V`` now
    (the prediction run backwards: ``u`` was ``R(-omega dt) u`` at the start).
    """
    if not is_rigid(x):
        return x[3:6] * dt
    turning = x[5] * (_J @ x[6:8])                      # u = omega J r = v - V [m/s]
    back_half = rotations(np.array([-0.5 * x[5] * dt]))[0]
    moved = (x[3:5] - turning) * dt + dt * back_half @ turning
    return np.array([moved[0], moved[1], x[5] * dt])


def _turn(c: np.ndarray, s: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Return (N, 2) ``vectors`` turned by the angles of cosines ``c`` and sines ``s`` (N,)."""
    return np.column_stack((c * vectors[:, 0] - s * vectors[:, 1],
                            s * vectors[:, 0] + c * vectors[:, 1]))


def _turn_minus_identity(c: np.ndarray, s: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Return ``(R - I) scale J`` (N, 2, 2) of cosines ``c``, sines ``s``, scales (N,)."""
    # (R - I) J = [[-s, -(c - 1)], [c - 1, -s]]
    out = np.empty((c.shape[0], 2, 2))
    out[:, 0, 0] = out[:, 1, 1] = -s * scale
    out[:, 0, 1] = -(c - 1.0) * scale
    out[:, 1, 0] = (c - 1.0) * scale
    return out


def rigid_transition(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the predicted states (N, 8) and the Jacobians ``F`` (N, 8, 8) of states ``x``.

    See the module docstring for the model; ``F`` is its derivative at ``x``.
    """
    omega, offset = x[:, 5], x[:, 6:8]
    turned = offset @ _J.T                                   # J r [m]
    turning = omega[:, None] * turned                        # u = omega J r = v - V [m/s]
    c_half, s_half = np.cos(0.5 * omega * dt), np.sin(0.5 * omega * dt)
    c_full, s_full = np.cos(omega * dt), np.sin(omega * dt)
    half_u = _turn(c_half, s_half, turning)
    full_u = _turn(c_full, s_full, turning)
    out = x.copy()
    out[:, 0:2] += x[:, 3:5] * dt + dt * (half_u - turning)
    out[:, 2] += omega * dt
    out[:, 3:5] += full_u - turning
    out[:, 6:8] = _turn(c_full, s_full, offset)
    f = np.zeros((x.shape[0], RIGID_DIM, RIGID_DIM))
    f[:, np.arange(RIGID_DIM), np.arange(RIGID_DIM)] = 1.0
    f[:, 0, 3] = f[:, 1, 4] = f[:, 2, 5] = dt
    # d/d omega: (R_h - I) J r + dt/2 J R_h u (position), (R - I) J r + dt J R u (velocity)
    f[:, 0:2, 5] = dt * (_turn(c_half, s_half, turned) - turned) + 0.5 * dt * dt * half_u @ _J.T
    f[:, 3:5, 5] = _turn(c_full, s_full, turned) - turned + dt * full_u @ _J.T
    f[:, 0:2, 6:8] = _turn_minus_identity(c_half, s_half, dt * omega)
    f[:, 3:5, 6:8] = _turn_minus_identity(c_full, s_full, omega)
    f[:, 6:8, 5] = dt * out[:, 6:8] @ _J.T
    f[:, 6, 6] = f[:, 7, 7] = c_full
    f[:, 6, 7], f[:, 7, 6] = -s_full, s_full
    return out, f


def rigid_process_noise(q6: np.ndarray, dt: float, config: MotionModelConfig) -> np.ndarray:
    """Return the (8, 8) process noise: the constant-velocity ``q6`` plus ``r``'s random walk."""
    q = np.zeros((RIGID_DIM, RIGID_DIM))
    q[:6, :6] = q6
    q[6, 6] = q[7, 7] = (config.offset_drift_mps * dt) ** 2
    return q


def rigid_prior(covariance6: np.ndarray, config: MotionModelConfig) -> np.ndarray:
    """Extend a (6, 6) covariance with an unknown offset ``r ~ N(0, turn_radius_std_m^2)``."""
    covariance = np.zeros((RIGID_DIM, RIGID_DIM))
    covariance[:6, :6] = covariance6
    covariance[6, 6] = covariance[7, 7] = config.turn_radius_std_m ** 2
    return covariance


def gate_turn(noise: np.ndarray, innovation_rad: float, predicted_var: float,
              config: MotionModelConfig) -> np.ndarray:
    """
    Return the pose noise ``noise`` (3, 3), its angle unmeasured when beyond ``turn_gate``.

    ``innovation_rad`` is the measured minus predicted angle, ``predicted_var`` the filter's
    angle variance [rad^2]; the gate is ``turn_gate`` standard deviations of their sum.
    Unchanged for the constant-velocity model.
    """
    gate = config.turn_gate
    if config.model != 'rigid_body' or gate <= 0.0:
        return noise
    if innovation_rad ** 2 <= gate ** 2 * (predicted_var + noise[2, 2]):
        return noise
    gated = np.array(noise, dtype=float)
    gated[2, 2] = UNMEASURED_ANGLE_VAR
    return gated


def transport_velocities(states: list, deltas_m: np.ndarray, config: MotionModelConfig) -> None:
    """
    Move rigid states' velocities along their bodies' fields as their points move by ``deltas_m``.

    ``v += omega J delta`` and ``r += delta`` (``omega`` is the body's, unchanged), the
    covariance through the Jacobian (``delta`` is taken as exact: it is the view's measured
    change), all states at once; a state slower than ``min_turn_rps`` or than ``min_turn_sd``
    of its turn rate's standard deviations is not transported and its offset is reset to the
    prior (it turns about its point); then each offset is
    shortened to ``max_offset_m`` (0: no bound). Constant-velocity states are left as they are.

    :param states: the filters (``KalmanState``) of the tracks, one model for all.
    :param deltas_m: (N, 2) how far each tracked point moved [m].
    """
    if not states or not is_rigid(states[0].x):
        return
    deltas = np.asarray(deltas_m, dtype=float).reshape(-1, 2)
    x = np.stack([state.x for state in states])
    covariance = np.stack([state.P for state in states])
    omega_sd = np.sqrt(np.maximum(covariance[:, 5, 5], 0.0))
    slow = np.abs(x[:, 5]) < np.maximum(config.min_turn_rps, config.min_turn_sd * omega_sd)
    turned = np.where(slow[:, None], 0.0, deltas @ _J.T)           # J delta
    x[:, 3:5] += x[:, 5:6] * turned
    x[:, 6:8] += deltas
    # T P T^T with T = I except T[3:5, 5] = J delta: rows 3:5, then columns 3:5.
    covariance[:, 3:5, :] += turned[:, :, None] * covariance[:, None, 5, :]
    covariance[:, :, 3:5] += covariance[:, :, 5:6] * turned[:, None, :]
    if slow.any():
        x[slow, 6:8] = 0.0
        covariance[slow, 6:8, :] = 0.0
        covariance[slow, :, 6:8] = 0.0
        covariance[slow, 6, 6] = covariance[slow, 7, 7] = config.turn_radius_std_m ** 2
    if config.max_offset_m > 0.0:
        norm = np.hypot(x[:, 6], x[:, 7])
        x[:, 6:8] *= np.minimum(1.0, config.max_offset_m / np.maximum(norm, 1e-12))[:, None]
    for state, x_k, p_k in zip(states, x, covariance):
        state.x, state.P = x_k, p_k
