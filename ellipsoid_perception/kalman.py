"""
A track's Kalman model: constant velocity on (x, y, theta, vx, vy, omega), seeing (x, y, theta).

One filter per track, filterpy's ``KalmanFilter`` or (``kalman='batch'``) a plain
:class:`KalmanState` run through :func:`predict_batch` / :func:`update_batch`, which compute
filterpy's equations on all tracks at once (the tracker's per-frame cost at many tracks).
``tracker.motion.model: rigid_body`` appends the point's offset from the turn centre and
predicts with :mod:`.rigid_model`'s EKF (batch states only).
"""
from __future__ import annotations

from dataclasses import dataclass

from ellipsoid_perception.config import TrackerConfig
from ellipsoid_perception.rigid_model import (is_rigid, rigid_prior, rigid_process_noise,
                                              rigid_transition)
from filterpy.kalman import KalmanFilter
import numpy as np


def transition(dt: float) -> np.ndarray:
    """Constant-velocity transition ``F(dt)`` (6x6)."""
    f = np.eye(6)
    f[0, 3] = f[1, 4] = f[2, 5] = dt
    return f


def process_noise(dt: float, accel_std: float, alpha_std: float) -> np.ndarray:
    """
    Piecewise-constant white acceleration noise ``Q(dt)`` (6x6).

    Per axis with acceleration std ``s``: ``[[dt^4/4, dt^3/2], [dt^3/2, dt^2]] * s^2`` on
    (position, velocity); ``accel_std`` [m/s^2] for x and y, ``alpha_std`` [rad/s^2] for theta.
    """
    q = np.zeros((6, 6))
    for axis, std in ((0, accel_std), (1, accel_std), (2, alpha_std)):
        var = std * std
        q[axis, axis] = 0.25 * dt ** 4 * var
        q[axis, axis + 3] = q[axis + 3, axis] = 0.5 * dt ** 3 * var
        q[axis + 3, axis + 3] = dt * dt * var
    return q


@dataclass
class KalmanState:
    """
    One track's state ``x`` (6,) and covariance ``P`` (6, 6) for the batch filter.

    The attribute names are filterpy's ``KalmanFilter``'s, so tracks read either the same way.
    """

    x: np.ndarray
    P: np.ndarray


_H = np.hstack((np.eye(3), np.zeros((3, 3))))   # measurement [x, y, theta] of the state


def _measurement_matrix(dim: int) -> np.ndarray:
    """Return ``H = [I 0]`` (3, dim): the pose is the state's first three entries."""
    return _H if dim == _H.shape[1] else np.hstack((np.eye(3), np.zeros((3, dim - 3))))


def new_filter(cx: float, cy: float, theta: float, config: TrackerConfig
               ) -> KalmanFilter | KalmanState:
    """
    Return a filter at the first sighting: zero velocity with a large velocity variance.

    A filterpy ``KalmanFilter``, or a ``KalmanState`` when ``config.kalman == 'batch'``.
    """
    x = np.array([cx, cy, theta, 0.0, 0.0, 0.0])
    pos_var = config.measurement_noise_pos ** 2
    theta_var = config.measurement_noise_theta ** 2
    covariance = np.diag([pos_var, pos_var, theta_var, config.initial_velocity_std ** 2,
                          config.initial_velocity_std ** 2, config.initial_omega_std ** 2])
    if config.motion.model == 'rigid_body':
        return KalmanState(np.concatenate((x, [0.0, 0.0])), rigid_prior(covariance,
                                                                        config.motion))
    if config.kalman == 'batch':
        return KalmanState(x, covariance)
    kf = KalmanFilter(dim_x=6, dim_z=3)
    kf.x = x
    kf.P = covariance
    kf.H = _H.copy()
    kf.R = np.diag([pos_var, pos_var, theta_var])
    return kf


def predict_all(filters: list[KalmanFilter | KalmanState], dt: float,
                config: TrackerConfig) -> None:
    """Predict every track's filter ``dt`` [s] ahead (the configured model and implementation)."""
    if not filters:
        return
    q = process_noise(dt, config.process_noise_accel, config.process_noise_alpha)
    if is_rigid(filters[0].x):
        predict_rigid(filters, dt, rigid_process_noise(q, dt, config.motion))
    elif config.kalman == 'batch':
        predict_batch(filters, transition(dt), q)
    else:
        f = transition(dt)
        for kf in filters:
            kf.predict(F=f, Q=q)


def predict_rigid(states: list[KalmanState], dt: float, q: np.ndarray) -> None:
    """Run the rigid-body EKF prediction on every state at once (``P = F P F^T + Q``)."""
    x, f = rigid_transition(np.stack([state.x for state in states]), dt)
    covariance = f @ np.stack([state.P for state in states]) @ f.transpose(0, 2, 1) + q
    for state, x_k, p_k in zip(states, x, covariance):
        state.x, state.P = x_k, p_k


def predict_batch(states: list[KalmanState], f: np.ndarray, q: np.ndarray) -> None:
    """
    Run filterpy's ``predict(F=f, Q=q)`` on every state at once.

    ``x = F x``, ``P = F P F^T + Q``.
    """
    x = np.stack([state.x for state in states]) @ f.T
    covariance = f @ np.stack([state.P for state in states]) @ f.T + q
    for state, x_k, p_k in zip(states, x, covariance):
        state.x, state.P = x_k, p_k


def update_batch(states: list[KalmanState], z: np.ndarray, r: np.ndarray) -> None:
    """
    Run filterpy's ``update(z, R=r)`` with ``H = [I 0]`` on every state at once.

    ``y = z - H x``, ``S = H P H^T + R``, ``K = P H^T S^-1``, ``x += K y`` and the Joseph form
    ``P = (I - K H) P (I - K H)^T + K R K^T``, as filterpy computes them.

    :param z: (M, 3) measurements, one per state.
    :param r: (M, 3, 3) measurement noise covariances.
    """
    x = np.stack([state.x for state in states])
    covariance = np.stack([state.P for state in states])
    residual = z - x[:, :3]
    p_ht = covariance[:, :, :3]                                   # P H^T
    gain = p_ht @ np.linalg.inv(covariance[:, :3, :3] + r)       # K = P H^T S^-1
    x = x + (gain @ residual[:, :, None])[:, :, 0]
    i_kh = np.eye(x.shape[1]) - gain @ _measurement_matrix(x.shape[1])
    covariance = (i_kh @ covariance @ i_kh.transpose(0, 2, 1)
                  + gain @ r @ gain.transpose(0, 2, 1))
    for state, x_k, p_k in zip(states, x, covariance):
        state.x, state.P = x_k, p_k


def reset_velocity_covariance(kf: KalmanFilter | KalmanState, config: TrackerConfig) -> None:
    """
    Give a filter a new track's velocity variances (and no pose-velocity coupling).

    A rigid-body state's offset from the turn centre gets a new track's prior (mean 0).
    """
    covariance = np.array(kf.P, dtype=float)
    covariance[3:, :] = 0.0
    covariance[:, 3:] = 0.0
    covariance[3, 3] = covariance[4, 4] = config.initial_velocity_std ** 2
    covariance[5, 5] = config.initial_omega_std ** 2
    if is_rigid(kf.x):
        kf.x[6:8] = 0.0
        covariance = rigid_prior(covariance[:6, :6], config.motion)
    kf.P = covariance


def anchor_pose(kf: KalmanFilter | KalmanState, with_angle: bool = False) -> None:
    """
    Make the filter's position an exact anchor: zero variance, no coupling to the rest.

    For a position that is re-set to this frame's ellipse after each update and measured next
    frame as that position moved by a registered displacement: the measurement is relative to
    the anchor, so the next update reads it as a velocity measurement with the displacement's
    noise / dt. Kept as a position with its own small variance, consecutive displacements
    were treated as independent positions (velocity evidence growing with n^1.5, not n^0.5):
    a new track's first registrations (a fast bar read as resting along itself) became so
    certain that correct ones took 20+ frames to pull the velocity (issue 16). The angle is
    not anchored: a partial view's registered turn is too noisy for that (bench tracking,
    5 Hz maps: omega RMSE 0.75 -> 1.8 rad/s when it was, constant velocity; ``with_angle``:
    anchored too, ``tracker.motion.anchor_turn``).
    """
    anchored = 3 if with_angle else 2
    covariance = np.array(kf.P, dtype=float)
    covariance[:anchored, :] = 0.0
    covariance[:, :anchored] = 0.0
    kf.P = covariance
