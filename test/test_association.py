"""
Association refinements of a laser's tracks (issue 16, ``tracker.association``).

Classified on ``bench tracking`` frames (sim lidar, perception_lidar.yaml): a mover passing
a wall piece it hid took the piece's id when both tracks' points held the piece (a tie at
cost 0), and a wall hidden behind a passing obstacle for longer than ``max_coast_s`` came
back under a new id. ``fit_weight`` and ``static_coast_s`` address them; each test fails with
its field at the default (off).
"""
from __future__ import annotations

from ellipsoid_perception.association import AssociationConfig
from ellipsoid_perception.config import TrackerConfig
from ellipsoid_perception.mvee import mvee
from ellipsoid_perception.tracking import Tracker
import numpy as np
import pytest

DT_S = 0.05   # 20 Hz


def _segment(x0: float, y0: float, x1: float, y1: float, n: int) -> np.ndarray:
    """Return ``n`` points [m] on the segment from (x0, y0) to (x1, y1)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.array([x0, y0]) * (1.0 - t) + np.array([x1, y1]) * t


def _tracker(**association) -> Tracker:
    return Tracker(TrackerConfig(motion_source='points', max_missed_frames=3, max_coast_s=1.0,
                                 association=AssociationConfig(**association)))


def _step(tracker: Tracker, index: int, sets: list[np.ndarray]) -> dict[int, tuple]:
    """Run one frame of point sets (one ellipse each); return id -> published centre."""
    tracks = tracker.update([mvee(p) for p in sets], index * DT_S, sets)
    return {t.id: (t.cx, t.cy) for t in tracks}


def _owner_of(published: dict[int, tuple], x: float, y: float) -> int:
    """Return the id of the published track whose centre is nearest (x, y)."""
    return min(published, key=lambda i: np.hypot(published[i][0] - x, published[i][1] - y))


def _mover_over_wall_piece(tracker: Tracker) -> tuple[int, int]:
    """
    Drive a 2 m/s bar past a small static wall piece that it hides; return (wall id, owner).

    The bar's last points, carried by its prediction, lie within the registration gate of the
    piece when the piece reappears and the bar is not measured (it left the view): both
    tracks' points hold the piece.
    """
    wall = _segment(1.0, 0.5, 1.1, 0.5, 4)
    bar0 = _segment(0.0, 0.42, 0.3, 0.42, 7)
    first = _step(tracker, 0, [bar0, wall])
    wall_id = _owner_of(first, 1.05, 0.5)
    for frame in range(1, 8):                        # the bar moves on, the piece is hidden
        _step(tracker, frame, [bar0 + np.array([2.0 * frame * DT_S, 0.0])])
    published = _step(tracker, 8, [wall])             # the bar gone, the piece seen again
    return wall_id, _owner_of(published, 1.05, 0.5)


def test_without_point_fit_the_passing_mover_takes_the_wall_piece():
    wall_id, owner = _mover_over_wall_piece(_tracker())
    assert owner != wall_id


def test_point_fit_gives_the_piece_back_to_the_track_it_lies_on():
    wall_id, owner = _mover_over_wall_piece(_tracker(fit_weight=1.0))
    assert owner == wall_id


def _hidden(tracker: Tracker, points: np.ndarray, held_static: bool) -> set[int]:
    """
    Return the ids of ``points`` seen 10 frames, hidden 2 s (40 frames), seen 5 frames.

    With ``held_static`` the tracks are held static after every seen frame, as the beams'
    evidence does (``StaticEvidence.apply``).
    """
    ids: set[int] = set()
    frames = [[points]] * 10 + [[]] * 40 + [[points]] * 5
    for index, sets in enumerate(frames):
        seen = _step(tracker, index, sets)
        if held_static and seen:
            tracker.set_velocity_uncertainty(sorted(seen), 0.05, zero=True)
        ids |= set(seen)
    return ids


WALL = _segment(2.0, 1.0, 3.0, 1.0, 21)


@pytest.mark.parametrize('static_coast_s, expected_ids', [(0.0, 2), (3.0, 1)])
def test_a_static_track_hidden_for_two_seconds_keeps_its_id_with_static_coast(
        static_coast_s, expected_ids):
    ids = _hidden(_tracker(static_coast_s=static_coast_s), WALL, held_static=True)
    assert len(ids) == expected_ids


def test_static_coast_keeps_only_what_the_evidence_held_static():
    assert len(_hidden(_tracker(static_coast_s=3.0), WALL, held_static=False)) == 2


def test_static_coast_does_not_keep_a_mover():
    tracker = _tracker(static_coast_s=3.0)
    bar = _segment(0.0, 0.0, 0.5, 0.0, 11)
    ids: set[int] = set()
    for index in range(10):
        ids |= set(_step(tracker, index, [bar + np.array([1.0 * index * DT_S, 0.0])]))
    for index in range(10, 50):                           # 2 s unseen: beyond max_coast_s
        _step(tracker, index, [])
    ids |= set(_step(tracker, 50, [bar + np.array([2.5, 0.0])]))
    assert len(ids) == 2
