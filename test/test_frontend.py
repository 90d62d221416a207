"""The per-frame front end: pose history, stamp rules, update then answer then background."""
from __future__ import annotations

from dataclasses import replace
import math

from ellipsoid_common.sampling import strided_subsample
from ellipsoid_common.track import Track
from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_perception.frontend import (FrameResult, PerceptionFrontEnd, Rejection,
                                           row_problem)
from ellipsoid_perception.pipeline import EllipsoidPerception
from ellipsoid_perception.poses import compose, PoseHistory, transform_xy
import numpy as np
from numpy.testing import assert_allclose
import pytest

POINTS = np.array([[1.0, 0.0], [0.0, 2.0]])


class RecordingCore:
    """A stand-in core that records what the front end asks of it, in order."""

    def __init__(self, fail: bool = False) -> None:
        self.calls: list[tuple] = []
        self.fail = fail
        self.last_stats: dict[str, float] = {}

    def update(self, points: np.ndarray, stamp: float) -> list[Track]:
        self.calls.append(('update', stamp, np.array(points)))
        if self.fail:
            raise RuntimeError('broken frame')
        self.last_stats = {'total_ms': 1.0, 'background_ms': 0.0}
        return [Track(id=1, cx=float(stamp), cy=0.0, r1=1.0, r2=2.0, theta=0.0, vx=0.0,
                      vy=0.0, omega=0.0, stamp=stamp)]

    def reset(self) -> None:
        self.calls.append(('reset',))

    def run_background(self) -> float:
        self.calls.append(('background',))
        self.last_stats['background_ms'] = 7.0
        return 7.0

    def names(self) -> list[str]:
        return [call[0] for call in self.calls]


def test_compose_and_transform_agree_with_moving_twice():
    robot, sensor = (10.0, -2.0, math.pi / 2), (0.5, 0.25, math.pi)
    once = transform_xy(POINTS, compose(robot, sensor))
    twice = transform_xy(transform_xy(POINTS, sensor), robot)
    assert_allclose(once, twice, atol=1e-12)
    # (1, 0) in the sensor: behind it -> (-0.5, 0.25) on the robot -> rotated +90 deg, shifted.
    assert_allclose(once[0], (10.0 - 0.25, -2.0 - 0.5), atol=1e-12)


def test_pose_history_nearest_first_on_ties_and_cleared_by_older_stamps():
    history = PoseHistory(length=3)
    assert history.nearest(1.0) is None
    for stamp in (1.0, 2.0, 3.0, 4.0):             # 1.0 falls out of a 3-pose history
        assert history.add(stamp, (stamp, 0.0, 0.0)) is False
    assert len(history) == 3
    assert history.nearest(0.0) == (2.0, (2.0, 0.0, 0.0))
    assert history.nearest(2.5) == (0.5, (2.0, 0.0, 0.0))     # tie: the earlier pose
    assert history.add(0.5, (9.0, 0.0, 0.0)) is True           # a bag loop
    assert len(history) == 1 and history.nearest(3.0) == (2.5, (9.0, 0.0, 0.0))


def test_points_in_the_fixed_frame_are_used_as_they_are():
    front = PerceptionFrontEnd(RecordingCore())
    assert front.place(1.0, 'odom', POINTS) is POINTS


def test_robot_frame_needs_a_recent_pose_and_uses_the_sensor_offset():
    front = PerceptionFrontEnd(RecordingCore(), max_pose_age_s=0.2,
                               sensor_offsets={'laser': (0.5, 0.25, math.pi)})
    assert front.place(1.0, 'base_link', POINTS).reason == 'no_odometry'
    assert front.place(1.0, '', POINTS).reason == 'frame_id'
    assert front.add_pose(1.0, 'map', (0.0, 0.0, 0.0)).reason == 'odom_frame'
    assert front.add_pose(1.0, 'odom', (10.0, -2.0, math.pi / 2)) is False
    assert front.add_pose(1.5, '', (99.0, 0.0, 0.0)) is False      # empty frame: the fixed one
    assert front.place(2.0, 'base_link', POINTS).reason == 'stale_odometry'   # 0.5 s > 0.2 s
    assert_allclose(front.place(1.1, 'base_link', POINTS), [[10.0, -1.0], [8.0, -2.0]],
                    atol=1e-12)
    assert_allclose(front.place(1.1, 'laser', POINTS)[0], (9.75, -2.5), atol=1e-12)


def test_answer_before_background_and_stats_after_it():
    core = RecordingCore()
    front = PerceptionFrontEnd(core)
    answered: list[list[Track]] = []

    def publish(tracks: list[Track]) -> None:
        answered.append(tracks)
        core.calls.append(('answer',))

    result = front.process(1.0, 'odom', POINTS, on_answer=publish)
    assert isinstance(result, FrameResult)
    assert core.names() == ['update', 'answer', 'background']
    assert answered == [result.tracks] and result.tracks[0].cx == 1.0
    assert result.stats['background_ms'] == 7.0       # read after the background step
    assert result.points is POINTS                    # a core without last_points
    assert not result.tracker_reset and result.compute_ms >= 0.0


def test_duplicate_stamp_rejected_and_backwards_stamp_resets():
    core = RecordingCore()
    front = PerceptionFrontEnd(core)
    front.process(5.0, 'odom', POINTS)
    duplicate = front.process(5.0, 'odom', POINTS)
    assert isinstance(duplicate, Rejection) and duplicate.reason == 'duplicate_stamp'
    assert core.names() == ['update', 'background']           # the duplicate never ran
    back = front.process(2.0, 'odom', POINTS)
    assert back.tracker_reset and back.jump_from_s == 5.0
    assert core.names()[2:] == ['reset', 'update', 'background']
    assert not front.process(3.0, 'odom', POINTS).tracker_reset


def test_new_core_restarts_the_stamp_rules():
    front = PerceptionFrontEnd(RecordingCore())
    front.process(5.0, 'odom', POINTS)
    fresh = RecordingCore()
    front.replace_core(fresh)
    assert isinstance(front.process(5.0, 'odom', POINTS), FrameResult)
    assert fresh.names() == ['update', 'background']


def test_core_error_rejects_the_frame_and_resets_the_core():
    core = RecordingCore(fail=True)
    front = PerceptionFrontEnd(core)
    answered = []
    result = front.process(1.0, 'odom', POINTS, on_answer=answered.append)
    assert isinstance(result, Rejection) and result.reason == 'core_error'
    assert 'broken frame' in str(result) and isinstance(result.error, RuntimeError)
    assert core.names() == ['update', 'reset'] and answered == []


def test_rejected_frames_never_reach_the_core():
    core = RecordingCore()
    front = PerceptionFrontEnd(core)
    assert front.process(1.0, 'base_link', POINTS).reason == 'no_odometry'
    assert core.calls == []


@pytest.mark.parametrize('n_points', [250, 40])
def test_result_points_are_the_cores_cleaned_points(n_points):
    """Non-finite rows and the cap are the core's: the result reports what it used."""
    config = PerceptionConfig(max_points=100)
    config.clustering.method = 'kmeans'
    front = PerceptionFrontEnd(EllipsoidPerception(config))
    rng = np.random.default_rng(3)
    points = rng.normal(size=(n_points, 2))
    points[::7, 1] = np.nan
    result = front.process(1.0, 'odom', points)
    finite = points[np.isfinite(points).all(axis=1)]
    assert_allclose(result.points, strided_subsample(finite, 100))
    assert result.stats['n_dropped_nonfinite'] == len(points) - len(finite)
    assert result.stats['n_dropped_cap'] == len(finite) - len(result.points)
    assert (len(result.points) < len(finite)) == (len(finite) > 100)


class BadRowCore(RecordingCore):
    """A core whose tracks include rows nobody can keep clear of."""

    def update(self, points: np.ndarray, stamp: float) -> list[Track]:
        good = super().update(points, stamp)[0]
        return [good, replace(good, id=2, cx=math.nan), replace(good, id=3, r1=0.0),
                replace(good, id=4, var_vx=-1.0), replace(good, id=5, vy=math.inf)]


def test_unpublishable_rows_are_dropped_reported_and_the_core_reset():
    core = BadRowCore()
    front = PerceptionFrontEnd(core)
    answered: list[list[Track]] = []
    result = front.process(1.0, 'odom', POINTS, on_answer=answered.append)
    assert [t.id for t in answered[0]] == [1] and result.tracks == answered[0]
    assert [i for i, _ in result.dropped_rows] == [2, 3, 4, 5]
    reasons = dict(result.dropped_rows)
    assert reasons[2] == 'cx = nan' and 'must be > 0' in reasons[3]
    assert 'var_vx' in reasons[4] and reasons[5] == 'vy = inf'
    assert core.names() == ['update', 'reset']      # reset instead of the background step
    assert row_problem(answered[0][0]) == ''


def test_a_simulators_first_frame_at_zero_keeps_its_stamp_and_its_tracks():
    """Sim time starts at 0: replacing that stamp switched clocks on frame 2 and reset."""
    front = PerceptionFrontEnd(RecordingCore())
    assert front.frame_stamp(0.0, 0.004) == (0.0, '')
    assert isinstance(front.process(0.0, 'odom', POINTS), FrameResult)
    assert front.frame_stamp(0.05, 0.052) == (0.05, '')
    assert not front.process(0.05, 'odom', POINTS).tracker_reset


def test_zero_and_repeated_stamps_take_the_receive_time():
    front = PerceptionFrontEnd(RecordingCore())
    assert front.frame_stamp(0.0, 10.0) == (10.0, 'zero_stamp')
    assert isinstance(front.process(10.0, 'odom', POINTS), FrameResult)
    assert front.frame_stamp(0.0, 10.1) == (10.1, 'zero_stamp')
    assert isinstance(front.process(10.1, 'odom', POINTS), FrameResult)
    assert front.frame_stamp(7.0, 10.2) == (7.0, '')           # a real stamp is kept...
    assert front.process(7.0, 'odom', POINTS).tracker_reset     # ...and is earlier: reset
    assert front.frame_stamp(7.0, 10.3) == (10.3, 'repeated_stamp')
    switched = front.process(10.3, 'odom', POINTS)        # sensor clock -> receive time
    assert switched.tracker_reset and switched.jump_from_s == 7.0
    assert front.frame_stamp(7.0, 10.4) == (10.4, 'repeated_stamp')
    assert not front.process(10.4, 'odom', POINTS).tracker_reset
    # The node clock stopped too: no time step to use, a duplicate as in replay.
    assert front.frame_stamp(7.0, 10.4) == (10.4, 'repeated_stamp')
    assert front.process(10.4, 'odom', POINTS).reason == 'duplicate_stamp'
    assert front.frame_stamp(10.45, 10.5) == (10.45, '')   # stamped again: the sensor's clock
    assert front.process(10.45, 'odom', POINTS).tracker_reset


def test_nan_never_means_fresh():
    front = PerceptionFrontEnd(RecordingCore(), max_pose_age_s=math.nan)
    assert front.add_pose(1.0, 'odom', (0.0, 0.0, 0.0)) is False
    assert front.place(1.0, 'base_link', POINTS).reason == 'stale_odometry'
    front.max_pose_age_s = 0.5
    assert isinstance(front.place(1.0, 'base_link', POINTS), np.ndarray)
    assert front.place(math.nan, 'base_link', POINTS).reason == 'stale_odometry'
    assert front.add_pose(math.nan, 'odom', (0.0, 0.0, 0.0)).reason == 'odom_stamp'
    assert front.process(math.nan, 'odom', POINTS).reason == 'stamp_nonfinite'
