"""
A track's velocity from its registered points (issue 16): displacements, not positions.

With ``motion_source='points'`` each frame's registration measures how far the track's last
points moved. ``displacement_measurement`` makes the filter read that as a velocity
measurement (the pose is an exact anchor after each update) with ``registration_noise_m`` / dt
noise; ``unobserved_noise_m`` leaves out what the points cannot show (along a straight bar,
where the registration returns its prior, rest for a new track). Before, the first frames of a
fast bar seen only along itself read as rest and, taken as precise positions, made the filter
so sure of it that later frames took a second or more to pull the velocity (bench tracking,
Map-2's 5 m/s plus: v RMSE 2.8 m/s).
"""
from __future__ import annotations

from ellipsoid_perception.config import TrackerConfig
from ellipsoid_perception.mvee import mvee
from ellipsoid_perception.tracking import Tracker
from moving_l import bar_then_l, vx_errors
import numpy as np

RATE_HZ = 20.0
SPEED_MPS = 3.0
BAR_ONLY_FRAMES = 3


def _bar_then_l(seed: int = 3) -> list[np.ndarray]:
    """Return the L's frames (:func:`moving_l.bar_then_l`), its foot seen from BAR_ONLY_FRAMES."""
    return bar_then_l(SPEED_MPS, RATE_HZ, BAR_ONLY_FRAMES, BAR_ONLY_FRAMES + 15, seed)


def _vx_errors(config: TrackerConfig) -> np.ndarray:
    """Return |vx - SPEED_MPS| of the one track from the 5th frame showing the L on."""
    return vx_errors(config, _bar_then_l(), SPEED_MPS, RATE_HZ)[BAR_ONLY_FRAMES + 4:]


def _config(**changes) -> TrackerConfig:
    return TrackerConfig(motion_source='points', moving_prior_speed=1.0, **changes)


def test_displacements_reach_the_velocity_the_first_frames_could_not_show():
    old = _vx_errors(_config())
    # The registrations whose last points are the bar alone are those of the first
    # BAR_ONLY_FRAMES + 1 frames of the track: young, so their rest along the bar is no
    # measurement.
    anchored = _config(displacement_measurement=True, registration_noise_m=0.05)
    new = _vx_errors(_config(displacement_measurement=True, registration_noise_m=0.05,
                             unobserved_noise_m=1.0, rest_prior_min_age=BAR_ONLY_FRAMES + 1))
    assert np.min(old) > 0.8, 'as position measurements the rest read lingers'
    assert np.max(new) < 0.3, new
    assert np.all(new < _vx_errors(anchored) - 0.1), 'the rest prior taken as measured'


def test_defaults_keep_the_position_measurement():
    config = TrackerConfig()
    assert not config.displacement_measurement and config.unobserved_noise_m == 0.0


def _hop_speeds(min_pairs: int) -> np.ndarray:
    """
    Return the speeds [m/s] of a static far piece seen as 1 return, then as 7 a bit aside.

    The Neato scan path's phantom (issue 16): one return of a sparse structure 4 frames, then
    7 returns of it 0.65 m away; the lone point pairs with whichever of them the centroid start
    puts it on, at full inlier share.
    """
    tracker = Tracker(_config(displacement_measurement=True, registration_noise_m=0.05,
                              match_gate=2.0, registration_min_pairs=min_pairs))
    lone = np.array([[4.0, 0.0]])
    piece = np.column_stack((np.full(7, 4.65), np.linspace(-0.21, 0.21, 7)))
    speeds = []
    for k, points in enumerate([lone] * 4 + [piece] * 4):
        tracks = tracker.update([mvee(points)], k / RATE_HZ, [points])
        assert len(tracks) == 1
        speeds.append(float(np.hypot(tracks[0].vx, tracks[0].vy)))
    return np.asarray(speeds)


def test_a_lone_return_is_no_displacement_evidence():
    assert np.max(_hop_speeds(0)) > 1.0, 'the hop is read as motion without the rule'
    assert np.max(_hop_speeds(5)) < 0.1


def test_min_pairs_keeps_a_dense_bar_measured():
    errors = _vx_errors(_config(displacement_measurement=True, registration_noise_m=0.05,
                                unobserved_noise_m=1.0, rest_prior_min_age=BAR_ONLY_FRAMES + 1,
                                registration_min_pairs=5))
    assert np.max(errors) < 0.3, errors


def _coast_speeds(evidence_s: float) -> np.ndarray:
    """
    Return the speeds [m/s] of a 2-return piece after a registered hop, then still, 1.5 s.

    The 9-return piece moves 0.05 m in one frame (1 m/s, registered), then only its 2 returns
    are seen, in place: below ``registration_min_pairs`` nothing is measured.
    """
    tracker = Tracker(_config(displacement_measurement=True, registration_noise_m=0.05,
                              match_gate=2.0, registration_min_pairs=5,
                              velocity_evidence_max_s=evidence_s))
    piece = np.column_stack((np.full(9, 4.0), np.linspace(-0.28, 0.28, 9)))
    moved = piece + np.array([0.05, 0.0])
    frames = [piece] * 3 + [moved] + [moved[3:5]] * 30
    speeds = []
    for k, points in enumerate(frames):
        tracks = tracker.update([mvee(points)], k / RATE_HZ, [points])
        assert len(tracks) == 1
        speeds.append(float(np.hypot(tracks[0].vx, tracks[0].vy)))
    return np.asarray(speeds)


def test_a_velocity_without_evidence_is_forgotten():
    kept, forgotten = _coast_speeds(0.0), _coast_speeds(0.5)
    assert kept[3] > 0.2 and forgotten[3] > 0.2, 'the hop is measured'
    assert np.min(kept[-10:]) > 0.2, 'without the reset the velocity coasts on'
    assert np.max(forgotten[-10:]) < 0.05
