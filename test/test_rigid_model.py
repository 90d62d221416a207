"""
The rigid-body motion model (``tracker.motion.model: rigid_body``, issue 16).

A track follows a point of a rigid body; when the body turns, that point's velocity turns
with it (``dv/dt = omega J (v - V)``), which a constant-velocity filter can only trail. The
model's prediction is checked against the exact motion of a material point, its Jacobian
against finite differences, and the tracker (the shipped laser settings,
``config/perception_lidar.yaml``) against synthetic hits: a bar piece turning about one end,
a bar translating and turning, a wall and a walker, where the turn-free cases must stay as
the constant-velocity model has them.
"""
from __future__ import annotations

import copy
import math
from pathlib import Path

from ellipsoid_perception.config import PerceptionConfig, TrackerConfig
from ellipsoid_perception.kalman import KalmanState, new_filter
from ellipsoid_perception.mvee import mvee
from ellipsoid_perception.rigid_model import (MotionModelConfig, pose_step, rigid_transition,
                                              transport_velocities)
from ellipsoid_perception.tracking import Tracker
import numpy as np
import pytest

LIDAR_YAML = Path(__file__).resolve().parents[1] / 'config' / 'perception_lidar.yaml'
RATE_HZ = 20.0
OMEGA = math.pi / 2           # [rad/s] the sim maps' turn rate
J = np.array([[0.0, -1.0], [1.0, 0.0]])


def _rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def _lidar_tracker_config(model: str) -> TrackerConfig:
    """Return the shipped laser tracker with the motion model ``model``."""
    config = copy.deepcopy(PerceptionConfig.from_yaml(LIDAR_YAML).tracker)
    config.motion.model = model
    return config


# ---- the model ---------------------------------------------------------------------------
def test_prediction_follows_a_material_point_of_a_turning_body():
    body_v, omega, centre = np.array([1.0, 2.0]), 1.3, np.array([0.5, -0.2])
    point = np.array([1.2, 0.4])
    offset = point - centre
    x = np.array([[*point, 0.0, *(body_v + omega * J @ offset), omega, *offset]])
    for _ in range(10):
        x, _ = rigid_transition(x, 0.05)
    t = 0.5
    truth_offset = _rotation(omega * t) @ offset
    truth_p = centre + body_v * t + truth_offset
    assert np.allclose(x[0, 3:5], body_v + omega * J @ truth_offset, atol=1e-9)
    assert np.allclose(x[0, 6:8], truth_offset, atol=1e-9)
    assert np.allclose(x[0, :2], truth_p, atol=2e-4)     # the midpoint rule's error
    assert x[0, 2] == pytest.approx(omega * t)


def test_jacobian_is_the_derivative_of_the_prediction():
    x = np.random.default_rng(0).normal(size=(4, 8))
    _, f = rigid_transition(x, 0.2)
    numeric = np.zeros_like(f)
    for j in range(8):
        step = np.zeros(8)
        step[j] = 1e-6
        numeric[:, :, j] = (rigid_transition(x + step, 0.2)[0]
                            - rigid_transition(x - step, 0.2)[0]) / 2e-6
    assert np.max(np.abs(numeric - f)) < 1e-7


def test_no_turn_is_constant_velocity():
    x = np.array([[1.0, 2.0, 0.3, 1.5, -0.5, 0.0, 0.7, -0.4]])
    out, _ = rigid_transition(x, 0.2)
    assert np.allclose(out[0, :2], [1.3, 1.9]) and np.allclose(out[0, 3:5], [1.5, -0.5])
    assert np.allclose(pose_step(x[0], 0.2), [0.3, -0.1, 0.0])
    cv = np.array([1.0, 2.0, 0.3, 1.5, -0.5, 0.2])
    assert np.array_equal(pose_step(cv, 0.2), cv[3:6] * 0.2)


def test_transport_moves_the_velocity_along_the_rigid_field():
    motion = MotionModelConfig(model='rigid_body', max_offset_m=1.0, min_turn_sd=0.0)
    states = [new_filter(0.0, 0.0, 0.0, TrackerConfig(motion=motion)) for _ in range(2)]
    for state in states:
        state.x[3:6] = [1.0, 0.0, 2.0]
    covariance = np.array(states[0].P)
    transport_velocities(states, np.array([[0.5, 0.0], [3.0, 0.0]]), motion)
    assert np.allclose(states[0].x[3:5], [1.0, 1.0])        # + omega J delta
    assert np.allclose(states[0].x[6:8], [0.5, 0.0])        # the offset moved with the point
    assert np.allclose(states[1].x[6:8], [1.0, 0.0])        # ... within max_offset_m
    jacobian = np.eye(8)
    jacobian[3:5, 5] = [0.0, 0.5]
    assert np.allclose(states[0].P, jacobian @ covariance @ jacobian.T)
    cv = KalmanState(np.array([0.0, 0.0, 0.0, 1.0, 0.0, 2.0]), np.eye(6))
    transport_velocities([cv], np.array([[0.5, 0.0]]), motion)
    assert np.array_equal(cv.x, [0.0, 0.0, 0.0, 1.0, 0.0, 2.0])


def test_rigid_body_needs_the_batch_filter():
    with pytest.raises(ValueError):
        Tracker(TrackerConfig(kalman='filterpy', motion=MotionModelConfig(model='rigid_body')))


# ---- the tracker on synthetic hits --------------------------------------------------------
def _bar_hits(rng, centre, angle, start_m, end_m, count=40):
    """Hits along a bar through ``centre`` at ``angle`` from ``start_m`` to ``end_m`` on it."""
    along = rng.uniform(start_m, end_m, count)
    across = rng.normal(0.0, 0.005, count)
    axis = np.array([math.cos(angle), math.sin(angle)])
    normal = np.array([-axis[1], axis[0]])
    return centre + along[:, None] * axis + across[:, None] * normal


def _run(model, frames, truth_at):
    """
    Feed ``frames`` (one point set each) to a tracker; return the velocity errors [m/s].

    ``truth_at(k, xy)``: the true velocity at ``xy`` in frame ``k``. From frame 20 on (1 s).
    """
    tracker = Tracker(_lidar_tracker_config(model))
    errors = []
    for k, points in enumerate(frames):
        tracks = tracker.update([mvee(points)], k / RATE_HZ, [points])
        assert len(tracks) == 1
        track = tracks[0]
        truth = truth_at(k, np.array([track.cx, track.cy]))
        errors.append(math.hypot(track.vx - truth[0], track.vy - truth[1]))
    return np.asarray(errors[20:])


def _spinning_arm(frames=80, seed=1):
    """Return hits on a 1.2 m arm of a plus turning in place about its inner end (the origin)."""
    rng = np.random.default_rng(seed)
    return [_bar_hits(rng, np.zeros(2), OMEGA * k / RATE_HZ, 0.1, 1.2) for k in range(frames)]


def _spin_truth(_k, xy):
    return OMEGA * J @ xy


def test_a_spinning_arm_is_followed_where_constant_velocity_lags():
    frames = _spinning_arm()
    rigid = _run('rigid_body', frames, _spin_truth)
    constant = _run('constant_velocity', frames, _spin_truth)
    assert np.percentile(constant, 90) > 1.0, 'the constant-velocity lag'
    assert np.percentile(rigid, 90) < 0.35, rigid
    assert np.max(rigid) < 0.45


BODY_V = np.array([2.0, 0.5])     # [m/s]


def _translating_turning_bar(frames=80, seed=2):
    """Return hits on the visible half of a bar moving at BODY_V and turning at OMEGA."""
    rng = np.random.default_rng(seed)
    return [_bar_hits(rng, BODY_V * k / RATE_HZ, OMEGA * k / RATE_HZ, 0.05, 0.8)
            for k in range(frames)]


def _bar_truth(k, xy):
    return BODY_V + OMEGA * J @ (xy - BODY_V * k / RATE_HZ)


def test_a_translating_and_turning_bar_is_followed():
    frames = _translating_turning_bar()
    rigid = _run('rigid_body', frames, _bar_truth)
    constant = _run('constant_velocity', frames, _bar_truth)
    # A straight piece shows its motion along itself only as it turns (the aperture): the
    # rigid model halves the error, it does not remove it.
    assert np.percentile(constant, 90) > 0.9
    assert np.percentile(rigid, 90) < 0.6, rigid
    assert np.median(rigid) < 0.5


def test_a_wall_stays_static():
    rng = np.random.default_rng(4)
    wall = [_bar_hits(rng, np.array([3.0, 0.0]), 1.2, -1.5, 1.5, 60) for _ in range(60)]
    errors = _run('rigid_body', wall, lambda _k, _xy: np.zeros(2))
    assert np.max(errors) < 0.05, errors


def test_a_walker_keeps_its_speed():
    rng = np.random.default_rng(5)
    walker_v = np.array([1.2, 0.3])
    frames = []
    for k in range(60):
        centre = np.array([2.0, 1.0]) + walker_v * k / RATE_HZ
        angles = rng.uniform(-2.0, 2.0, 12) + math.pi      # the side facing the sensor
        frames.append(centre + 0.18 * np.column_stack((np.cos(angles), np.sin(angles))))
    rigid = _run('rigid_body', frames, lambda _k, _xy: walker_v)
    constant = _run('constant_velocity', frames, lambda _k, _xy: walker_v)
    # A noisy arc's registered turns are noise the rigid model turns into some velocity.
    assert np.percentile(rigid, 90) < 0.25, rigid
    assert np.percentile(rigid, 90) < np.percentile(constant, 90) + 0.1
