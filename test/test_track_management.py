"""
Track management for a moving laser (issue 16): coasting by time and held-back pieces.

A laser loses an obstacle for a moment whenever another passes in front of it, and its
clustering cuts one obstacle into a different number of pieces from frame to frame. Both made
new ids (``bench tracking``: 1.2 switches per part per 100 frames at 20 Hz, 3.4 at 5 Hz).
``max_coast_s`` keeps an unseen track for a time, not a frame count; ``confirm_frames`` holds
back a new track that is only a piece of an obstacle already tracked; ``reacquire_missed``
drops the old velocity of a track seen again after a long coast; ``moving_prior_speed`` keeps
a mover's motion where its points cannot show it.
"""
from __future__ import annotations

from ellipsoid_perception.config import TrackerConfig
from ellipsoid_perception.geometry import Ellipse
from ellipsoid_perception.mvee import mvee
from ellipsoid_perception.registration import RigidMotion
from ellipsoid_perception.tracking import Tracker
import numpy as np

RATE_HZ = 5.0


def _box_points(cx: float, cy: float, length: float = 1.0, width: float = 0.2,
                spacing: float = 0.05) -> np.ndarray:
    """Return a filled axis-aligned box of points [m] (length along x)."""
    xs = np.arange(-length / 2, length / 2 + 1e-9, spacing)
    ys = np.arange(-width / 2, width / 2 + 1e-9, spacing)
    grid = np.array([(cx + x, cy + y) for x in xs for y in ys])
    return grid


def _ellipse_of(points: np.ndarray) -> Ellipse:
    return mvee(points)


def _points_config(**changes) -> TrackerConfig:
    return TrackerConfig(motion_source='points', max_missed_frames=3, **changes)


def _run(tracker: Tracker, frames: list[list[np.ndarray]]) -> list[list]:
    """Feed frames of point sets (one ellipse per set) at RATE_HZ; return the outputs."""
    outputs = []
    for index, sets in enumerate(frames):
        outputs.append(tracker.update([_ellipse_of(p) for p in sets], index / RATE_HZ,
                                      [np.asarray(p) for p in sets]))
    return outputs


def _occluded_sequence(hidden_frames: int) -> list[list[np.ndarray]]:
    """Return a static box seen 5 frames, hidden ``hidden_frames``, then seen 5 frames."""
    box = _box_points(2.0, 1.0)
    return [[box]] * 5 + [[]] * hidden_frames + [[box]] * 5


def _ids(outputs: list[list]) -> set[int]:
    return {track.id for tracks in outputs for track in tracks}


def test_an_obstacle_hidden_longer_than_the_frame_count_keeps_its_id_by_time():
    frames = _occluded_sequence(hidden_frames=4)     # 0.8 s at 5 Hz: past 3 missed frames
    by_frames = _ids(_run(Tracker(_points_config()), frames))
    by_time = _ids(_run(Tracker(_points_config(max_coast_s=1.0)), frames))
    assert len(by_frames) == 2, 'without max_coast_s the 4-frame gap must cost the id'
    assert by_time == {0}


def test_a_track_unseen_longer_than_max_coast_s_is_dropped():
    frames = _occluded_sequence(hidden_frames=8)     # 1.6 s hidden
    assert len(_ids(_run(Tracker(_points_config(max_coast_s=1.0)), frames))) == 2


def test_coasting_keeps_the_frame_count_as_a_floor():
    # At 5 Hz, 3 missed frames (0.6 s) are kept whatever max_coast_s says.
    frames = _occluded_sequence(hidden_frames=3)
    assert _ids(_run(Tracker(_points_config(max_coast_s=0.1)), frames)) == {0}


def _split_for_one_frame() -> list[list[np.ndarray]]:
    """Return a box seen whole, cut in two pieces in one frame, then whole again."""
    whole = _box_points(2.0, 1.0, length=1.6)
    left, right = whole[whole[:, 0] < 1.6], whole[whole[:, 0] >= 1.6]
    return [[whole]] * 4 + [[right, left]] + [[whole]] * 4


def test_a_one_frame_piece_never_becomes_a_published_id():
    frames = _split_for_one_frame()
    every = _ids(_run(Tracker(_points_config()), frames))
    held = _ids(_run(Tracker(_points_config(confirm_frames=2)), frames))
    assert len(every) == 2, 'without confirm_frames the piece is published as a new id'
    assert held == {0}


def test_a_piece_seen_again_is_published_once_confirmed():
    whole = _box_points(2.0, 1.0, length=1.6)
    left, right = whole[whole[:, 0] < 1.6], whole[whole[:, 0] >= 1.6]
    outputs = _run(Tracker(_points_config(confirm_frames=2)),
                   [[whole]] * 4 + [[right, left]] * 3)
    assert [len(tracks) for tracks in outputs[4:]] == [1, 2, 2]


def test_a_new_obstacle_far_from_tracked_points_is_published_at_once():
    box, other = _box_points(2.0, 1.0), _box_points(-2.0, -1.0)
    outputs = _run(Tracker(_points_config(confirm_frames=3)),
                   [[box]] * 3 + [[box, other]])
    assert len(outputs[-1]) == 2


def test_defaults_keep_the_old_behaviour():
    config = TrackerConfig()
    assert config.max_coast_s == 0.0 and config.confirm_frames == 1


def _mover_then_still_box() -> list[list[np.ndarray]]:
    """Return a box moving at 2 m/s for 6 frames, 4 frames unseen, then a still box near."""
    moving = [[_box_points(0.4 * k, 1.0)] for k in range(6)]   # 0.4 m per frame at 5 Hz
    # Near where the coasting track predicts the mover, a still box appears.
    return moving + [[]] * 4 + [[_box_points(4.4, 1.0)]] * 4


def _speeds(outputs: list[list]) -> list[float]:
    return [max(float(np.hypot(t.vx, t.vy)) for t in tracks) for tracks in outputs]


def test_a_track_matched_again_after_a_long_coast_drops_its_old_velocity():
    frames = _mover_then_still_box()
    kept = _run(Tracker(_points_config(max_coast_s=1.0)), frames)
    reset = _run(Tracker(_points_config(max_coast_s=1.0, reacquire_missed=4)), frames)
    assert {t.id for t in reset[-1]} == {t.id for t in reset[5]} == {0}, 'the id is kept'
    # From the second frame on the still box (its first registration) on:
    assert min(_speeds(kept[11:])) > 0.3, 'without the reset the old velocity lingers'
    assert max(_speeds(reset[11:])) < 0.1


def test_a_short_gap_keeps_the_velocity():
    moving = [[_box_points(0.4 * k, 1.0)] for k in range(10)]
    frames = moving[:6] + [[]] * 2 + moving[8:]
    speeds = _speeds(_run(Tracker(_points_config(max_coast_s=1.0, reacquire_missed=4)),
                          frames)[8:])
    assert np.allclose(speeds, 2.0, atol=0.2)


def _l_shape_then_leg_only(speed_mps: float = 2.0, rate_hz: float = 20.0
                           ) -> tuple[list[list[np.ndarray]], float]:
    """
    Return laser-like hits on an L moving along its long leg (x); after 8 frames only the leg.

    The hits are drawn anew each frame (a laser's points are where beams land, not marks), so
    along the leg alone the motion is unobservable; the short leg (along y) pins it.
    """
    rng = np.random.default_rng(3)
    frames = []
    for k in range(20):
        x0 = speed_mps * k / rate_hz
        leg = np.column_stack((rng.uniform(x0 - 0.8, x0 + 0.8, 40), np.zeros(40)))
        foot = np.column_stack((np.full(15, x0 - 0.8), rng.uniform(0.05, 0.8, 15)))
        frames.append([np.vstack((leg, foot)) if k < 8 else leg])
    return frames, rate_hz


def _run_at(tracker: Tracker, frames: list[list[np.ndarray]], rate_hz: float) -> list[list]:
    return [tracker.update([_ellipse_of(p) for p in sets], k / rate_hz, sets)
            for k, sets in enumerate(frames)]


def test_a_mover_keeps_the_motion_its_points_cannot_show():
    frames, rate = _l_shape_then_leg_only()
    to_rest = _speeds(_run_at(Tracker(_points_config()), frames, rate)[12:])
    kept = _speeds(_run_at(Tracker(_points_config(moving_prior_speed=1.0)), frames, rate)[12:])
    assert max(to_rest) < 1.6, 'pulled to rest, the motion along the leg is lost'
    assert np.percentile(np.abs(np.asarray(kept) - 2.0), 90) < 0.1


def test_only_a_track_faster_than_the_threshold_is_pulled_toward_its_prediction():
    tracker = Tracker(_points_config(moving_prior_speed=1.0))
    tracker.update([_ellipse_of(_box_points(0.0, 0.0))], 0.0, [_box_points(0.0, 0.0)])
    (track,) = tracker._tracks
    predicted = RigidMotion(0.1, 0.0)
    track.kf.x[3:5] = (0.9, 0.0)     # [m/s] a wall's phantom drift: pulled to rest
    assert tracker._weak_prior(track, predicted) is None
    track.kf.x[3:5] = (0.0, 1.2)     # a mover
    assert tracker._weak_prior(track, predicted) is predicted


def test_predicted_ellipses_carry_the_tracks_to_the_stamp_and_change_nothing():
    tracker = Tracker(TrackerConfig(measurement_noise_pos=0.01))
    assert tracker.predicted_ellipses(0.0) == []                  # no frame yet
    for k in range(6):                                            # 1 m/s along x
        tracker.update([Ellipse(0.2 * k, 0.0, 0.1, 0.3, 0.0)], k * 0.2)
    before = tracker.update([Ellipse(1.2, 0.0, 0.1, 0.3, 0.0)], 1.2)
    state = tracker._tracks[0].kf.x.copy()
    (ahead,) = tracker.predicted_ellipses(1.4)
    assert abs(ahead.cx - (state[0] + 0.2 * state[3])) < 1e-9
    assert abs(ahead.cx - 1.4) < 0.1 and abs(ahead.cy) < 0.05   # where it will be
    assert (ahead.r1, ahead.r2) == (0.1, 0.3)
    assert np.array_equal(tracker._tracks[0].kf.x, state)        # the state is untouched
    assert tracker.predicted_ellipses(1.4, min_age=8) == []      # seen 7 frames only
    assert tracker.predicted_ellipses(1.0) == []                  # before the last frame
    assert [t.id for t in before] == [0]
