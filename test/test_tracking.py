"""Tracking (§IV.B): feature-vector matching, gating, missed frames, time, Kalman velocities."""
from __future__ import annotations

import logging
import math

from ellipsoid_common.ellipse import wrap_angle_pi
from ellipsoid_perception.config import TrackerConfig
from ellipsoid_perception.geometry import Ellipse
from ellipsoid_perception.tracking import shape_change_covariance, Tracker, wrap_half_pi
import numpy as np
import pytest


V_TRUE = np.array([5.0, 2.0])    # [m/s]
OMEGA_TRUE = math.pi / 2         # [rad/s] CCW
RATE = 10.0                      # [Hz]
BAR_LENGTH, BAR_WIDTH = 4.0, 0.4  # [m]


def bar_ellipse(cx: float, cy: float, angle: float) -> Ellipse:
    """Return the minimum-area ellipse of a BAR_LENGTH x BAR_WIDTH bar (half-sides * sqrt 2)."""
    return Ellipse(cx, cy, BAR_WIDTH / math.sqrt(2), BAR_LENGTH / math.sqrt(2),
                   wrap_angle_pi(angle))


def plus_shape_frames(n_frames: int, noise: float = 0.01, seed: int = 0):
    """
    Yield ``(stamp, ellipses)`` of a rigid plus-shape (two crossing bars).

    It moves at V_TRUE and rotates at OMEGA_TRUE, with Gaussian noise on every ellipse
    parameter.
    """
    rng = np.random.RandomState(seed)
    centre0 = np.array([-5.0, -2.0])
    for k in range(n_frames):
        t = k / RATE
        centre = centre0 + V_TRUE * t
        phi = 0.3 + OMEGA_TRUE * t
        ellipses = []
        for angle in (phi, phi + math.pi / 2):
            e = bar_ellipse(*(centre + rng.normal(0.0, noise, 2)),
                            angle + rng.normal(0.0, noise))
            ellipses.append(Ellipse(e.cx, e.cy, e.r1 + rng.normal(0.0, noise),
                                    e.r2 + rng.normal(0.0, noise), e.theta))
        # the clustering gives no order guarantee
        yield t, ellipses[::-1] if k % 2 else ellipses


def test_plus_shape_velocities_and_stable_ids():
    tracker = Tracker(TrackerConfig())
    ids_by_bar: list[tuple[int, int]] = []
    for k, (stamp, ellipses) in enumerate(plus_shape_frames(12)):
        tracks = tracker.update(ellipses, stamp)
        assert len(tracks) == 2
        assert [t.id for t in tracks] == sorted(t.id for t in tracks)
        # which track is the bar at phi (the first bar) in this frame
        phi = wrap_angle_pi(0.3 + OMEGA_TRUE * stamp)
        first = min(tracks, key=lambda t: abs(wrap_half_pi(t.theta - phi)))
        second = next(t for t in tracks if t is not first)
        ids_by_bar.append((first.id, second.id))
        if k >= 5:
            for track in tracks:
                assert np.hypot(track.vx - V_TRUE[0], track.vy - V_TRUE[1]) < 0.3
                assert abs(track.omega - OMEGA_TRUE) < 0.15
                assert track.age == k + 1
                assert 0.0 < track.var_vx < 1.0 and 0.0 < track.var_omega < 1.0
    assert len(set(ids_by_bar)) == 1


def test_new_tracks_start_still_with_large_velocity_variance():
    tracks = Tracker(TrackerConfig()).update([bar_ellipse(1.0, 2.0, 0.5)], 3.0)
    (track,) = tracks
    assert (track.vx, track.vy, track.omega) == (0.0, 0.0, 0.0)
    assert track.var_vx >= 25.0 and track.var_omega >= 1.0
    assert track.age == 1 and track.stamp == 3.0


def test_output_is_canonical_and_the_measured_shape():
    # r1 > r2 given: swapped, theta moved by pi/2, wrapped into [0, pi)
    (track,) = Tracker(TrackerConfig()).update([Ellipse(1.0, 2.0, 3.0, 1.0, -0.2)], 0.0)
    assert track.r1 == 1.0 and track.r2 == 3.0
    assert track.theta == pytest.approx(math.pi / 2 - 0.2)
    assert (track.cx, track.cy) == (1.0, 2.0)


def test_far_ellipse_gets_a_new_id_instead_of_stealing_one():
    tracker = Tracker(TrackerConfig(match_gate=2.0))
    (first,) = tracker.update([bar_ellipse(0.0, 0.0, 0.0)], 0.0)
    (second,) = tracker.update([bar_ellipse(10.0, 10.0, 0.0)], 0.1)
    assert second.id != first.id
    assert second.age == 1
    # a near one is matched to its track even when a far newcomer appears beside it
    tracks = tracker.update([bar_ellipse(10.1, 10.0, 0.0), bar_ellipse(-20.0, 0.0, 0.0)], 0.2)
    assert {t.id for t in tracks} == {second.id, second.id + 1}
    assert next(t for t in tracks if t.id == second.id).age == 2


def test_prediction_keeps_a_fast_mover_inside_the_gate():
    """
    Check that the prediction keeps a fast mover inside the gate.

    At 15 m/s and 10 Hz the bar moves 1.5 m per frame; once its velocity is known the
    prediction matches it even with a gate (0.8) smaller than the step.
    """
    tracker = Tracker(TrackerConfig(match_gate=0.8, initial_velocity_std=20.0))
    tracker.update([bar_ellipse(0.0, 0.0, 0.0)], 0.0)
    tracker.config.match_gate = 2.0      # first step: no velocity known yet
    tracker.update([bar_ellipse(1.5, 0.0, 0.0)], 0.1)
    tracker.config.match_gate = 0.8
    ids = set()
    for k in range(2, 8):
        (track,) = tracker.update([bar_ellipse(1.5 * k, 0.0, 0.0)], 0.1 * k)
        ids.add(track.id)
    assert ids == {0}
    assert track.vx == pytest.approx(15.0, abs=0.5)


def test_missed_tracks_survive_then_are_dropped():
    tracker = Tracker(TrackerConfig(max_missed_frames=2, publish_missed=True))
    (track,) = tracker.update([bar_ellipse(0.0, 0.0, 0.0)], 0.0)
    tracker.update([bar_ellipse(0.5, 0.0, 0.0)], 0.1)
    coasting = tracker.update([], 0.2)
    assert [t.id for t in coasting] == [track.id]
    assert coasting[0].cx == pytest.approx(1.0, abs=0.2)      # predicted forward
    (back,) = tracker.update([bar_ellipse(1.5, 0.0, 0.0)], 0.3)
    assert back.id == track.id                                 # seen again in time: same id
    assert tracker.update([], 0.4) and tracker.update([], 0.5)
    assert tracker.update([], 0.6) == []                       # third miss: dropped
    (new,) = tracker.update([bar_ellipse(3.0, 0.0, 0.0)], 0.7)
    assert new.id != track.id


def test_missed_tracks_are_not_published_by_default():
    tracker = Tracker(TrackerConfig(max_missed_frames=3))
    tracker.update([bar_ellipse(0.0, 0.0, 0.0)], 0.0)
    assert tracker.update([], 0.1) == []
    (track,) = tracker.update([bar_ellipse(0.0, 0.0, 0.0)], 0.2)
    assert track.id == 0 and track.age == 2


def test_theta_wraps_across_zero_and_pi():
    omega = 1.0   # [rad/s]
    tracker = Tracker(TrackerConfig())
    for k in range(15):
        t = k / RATE
        (track,) = tracker.update([bar_ellipse(0.0, 0.0, 2.8 + omega * t)], t)  # crosses pi
        assert track.id == 0
        assert 0.0 <= track.theta < math.pi
    assert track.omega == pytest.approx(omega, abs=0.05)
    tracker = Tracker(TrackerConfig())
    for k in range(15):
        t = k / RATE
        (track,) = tracker.update([bar_ellipse(0.0, 0.0, 0.4 - omega * t)], t)  # crosses 0
        assert track.id == 0
    assert track.omega == pytest.approx(-omega, abs=0.05)


def test_near_circular_ellipse_angle_is_ignored():
    rng = np.random.RandomState(1)
    tracker = Tracker(TrackerConfig())
    for k in range(10):
        t = k / RATE
        circle = Ellipse(1.0 * t, 0.0, 1.0, 1.02, rng.uniform(0.0, math.pi))
        (track,) = tracker.update([circle], t)
        assert track.id == 0
    assert abs(track.omega) < 0.1
    assert track.var_omega > 1.0            # never measured: stays uncertain
    assert track.vx == pytest.approx(1.0, abs=0.1)


def test_stamp_going_backwards_resets_with_a_warning(caplog):
    tracker = Tracker(TrackerConfig())
    for k in range(4):
        tracker.update([bar_ellipse(0.5 * k, 0.0, 0.0)], 10.0 + 0.1 * k)
    with caplog.at_level(logging.WARNING, logger='ellipsoid_perception.tracking'):
        (track,) = tracker.update([bar_ellipse(2.0, 0.0, 0.0)], 5.0)
    assert 'backwards' in caplog.text
    assert tracker.resets == 1
    assert track.age == 1 and track.vx == 0.0 and track.id != 0
    (track,) = tracker.update([bar_ellipse(2.5, 0.0, 0.0)], 5.1)
    assert track.vx > 1.0


def test_duplicate_stamp_is_skipped(caplog):
    tracker = Tracker(TrackerConfig())
    tracker.update([bar_ellipse(0.0, 0.0, 0.0)], 1.0)
    first = tracker.update([bar_ellipse(0.5, 0.0, 0.0)], 1.1)
    with caplog.at_level(logging.WARNING, logger='ellipsoid_perception.tracking'):
        again = tracker.update([bar_ellipse(9.0, 9.0, 0.0)], 1.1)
    assert again == first
    assert 'duplicate' in caplog.text


def test_reset_clears_tracks_but_never_reuses_ids():
    tracker = Tracker(TrackerConfig())
    (a,) = tracker.update([bar_ellipse(0.0, 0.0, 0.0)], 0.0)
    tracker.reset()
    (b,) = tracker.update([bar_ellipse(0.0, 0.0, 0.0)], 0.0)
    assert b.id == a.id + 1 and b.age == 1


def test_wrap_half_pi_range():
    angles = np.linspace(-10.0, 10.0, 2001)
    wrapped = wrap_half_pi(angles)
    assert np.all(wrapped > -math.pi / 2 - 1e-12) and np.all(wrapped <= math.pi / 2 + 1e-12)
    np.testing.assert_allclose(np.sin(angles - wrapped), 0.0, atol=1e-9)   # k * pi apart
    assert wrap_half_pi(math.pi / 2) == pytest.approx(math.pi / 2)
    assert wrap_half_pi(math.pi - 0.1) == pytest.approx(-0.1)
    assert wrap_angle_pi(-1e-20) < math.pi and wrap_angle_pi(math.pi) == 0.0


def refit_bar_frames(n_frames: int, jump: float, dt: float = 0.05):
    """
    Yield ``(stamp, [ellipse])`` of a bar moving at V_TRUE whose first fit is ``jump`` longer.

    The first fit reaches ``jump`` [m] farther at one end (a cold refit; the later warm fits
    agree): its major semi-axis is ``jump / 2`` longer and its centre ``jump / 2`` off along
    the bar, the obstacle unmoved.
    """
    angle = 1.2
    axis = np.array([math.cos(angle), math.sin(angle)])
    for k in range(n_frames):
        centre = np.array([-5.0, -2.0]) + V_TRUE * k * dt
        bar = bar_ellipse(*centre, angle)
        if k == 0:
            centre = centre + 0.5 * jump * axis
            bar = Ellipse(*centre, bar.r1, bar.r2 + 0.5 * jump, bar.theta)
        yield k * dt, [bar]


def velocity_errors_of(config: TrackerConfig, frames) -> list[float]:
    tracker = Tracker(config)
    errors = []
    for stamp, ellipses in frames:
        (track,) = tracker.update(ellipses, stamp)
        errors.append(float(np.hypot(track.vx - V_TRUE[0], track.vy - V_TRUE[1])))
    return errors


def test_a_refit_that_changes_the_shape_is_not_taken_as_velocity():
    # 0.3 m at 20 Hz would be a 3 m/s velocity jump; the filter puts it into the position.
    frames = list(refit_bar_frames(10, jump=0.3))
    with_shape = velocity_errors_of(TrackerConfig(), frames)
    every_shift_is_motion = velocity_errors_of(TrackerConfig(shape_change_noise=0.0), frames)
    assert max(with_shape[4:]) < 0.3            # from frame 5 on, as the Map-2 target
    assert every_shift_is_motion[4] > 0.3       # the old behaviour misses it
    assert with_shape[-1] < every_shift_is_motion[-1]


def test_batch_and_filterpy_agree_with_shape_changes():
    frames = list(refit_bar_frames(8, jump=0.3)) + [
        (0.4 + 0.05 * k, ellipses) for k, (_, ellipses) in enumerate(plus_shape_frames(6))]
    batch, reference = Tracker(TrackerConfig()), Tracker(TrackerConfig(kalman='filterpy'))
    for stamp, ellipses in frames:
        for a, b in zip(batch.update(ellipses, stamp), reference.update(ellipses, stamp)):
            assert a.id == b.id
            for name in ('cx', 'cy', 'vx', 'vy', 'omega', 'var_vx', 'var_vy', 'var_omega'):
                assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-9, abs=1e-9)


def test_shape_change_covariance_lies_along_the_changed_axis():
    angle = 0.7
    major = np.array([math.cos(angle), math.sin(angle)])
    minor = np.array([-major[1], major[0]])
    cov = shape_change_covariance((0, 0, 0.2, 1.0, angle), (0, 0, 0.2, 1.3, angle), 1.0, 0.1)
    assert major @ cov @ major == pytest.approx(0.09)
    assert minor @ cov @ minor == pytest.approx(0.0, abs=1e-12)
    unchanged = shape_change_covariance((0, 0, 0.2, 1.0, angle), (5, 5, 0.2, 1.0, 0.1), 1.0, 0.1)
    assert np.all(unchanged == 0.0)
    round_cov = shape_change_covariance((0, 0, 1.0, 1.0, 0.0), (0, 0, 1.1, 1.2, 0.0), 2.0, 0.1)
    np.testing.assert_allclose(round_cov, 2.0 * 0.04 * np.eye(2))
