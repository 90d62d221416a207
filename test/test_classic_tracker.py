"""The classic reference tracker: clusters, stable ids, alpha-beta velocity, covering ellipses."""
from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_perception.classic_tracker import ClassicTracker, covering_ellipse
import numpy as np


def _blob(centre, n=12, radius=0.1):
    angles = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.asarray(centre) + radius * np.column_stack((np.cos(angles), np.sin(angles)))


def test_two_blobs_keep_their_ids_and_velocity_converges():
    tracker = ClassicTracker()
    ids = []
    for k in range(40):
        t = 0.1 * k
        points = np.vstack((_blob([0.0, 0.0]), _blob([3.0 + 1.0 * t, 0.0])))
        tracks = tracker.update(points, t)
        assert len(tracks) == 2
        ids.append(sorted(tr.id for tr in tracks))
    assert all(i == ids[0] for i in ids)
    moving = max(tracks, key=lambda tr: tr.cx)
    still = min(tracks, key=lambda tr: tr.cx)
    assert abs(moving.vx - 1.0) < 0.05 and abs(moving.vy) < 0.05
    assert np.hypot(still.vx, still.vy) < 1e-9
    assert moving.age == 40 and moving.omega == 0.0


def test_a_jump_beyond_the_gate_is_a_new_id():
    tracker = ClassicTracker()
    first = tracker.update(_blob([0.0, 0.0]), 0.0)[0].id
    second = tracker.update(_blob([1.0, 0.0]), 0.1)[0].id
    assert second != first


def test_ellipse_covers_its_points_with_the_axis_convention():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 2)) * [1.0, 0.2] @ np.array([[0.6, 0.8], [-0.8, 0.6]])
    e = covering_ellipse(points, 0.05)
    assert e.r1 <= e.r2 and 0.0 <= e.theta < np.pi
    assert np.all(ellipse_level(points[:, 0], points[:, 1], e.cx, e.cy, e.r1, e.r2,
                                e.theta) <= 1.0 + 1e-6)
    assert abs(np.cos(e.theta) * 0.6 + np.sin(e.theta) * 0.8) > 0.95   # major along (0.6, 0.8)


def test_isolated_points_are_noise_and_empty_frames_age_tracks_out():
    tracker = ClassicTracker()
    assert tracker.update(np.array([[0.0, 0.0], [5.0, 5.0]]), 0.0) == []
    tracker.update(_blob([0.0, 0.0]), 0.0)
    for k in range(1, 4):
        assert tracker.update(np.zeros((0, 2)), 0.1 * k) == []
    assert tracker.update(_blob([0.0, 0.0]), 0.4)[0].age == 1     # dropped, born again
