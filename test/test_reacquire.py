"""
Re-identification of a track left unmatched, with a gate that grows with its unseen time.

Classified on ``bench tracking``'s 5 Hz sim lidar frames (``tracking_switches``): a piece of a
spinning or partly hidden obstacle that coasted 0.4-0.8 s came back 2.0-2.8 (feature
distance) from its prediction, just beyond ``match_gate`` 2, and started a new id beside its
old, still coasting track. ``association.reacquire_speed_mps`` gives such left-overs a second
assignment within ``match_gate`` + speed x unseen time; each test fails with it off (0).
"""
from __future__ import annotations

from ellipsoid_perception.association import AssociationConfig, reacquired
from ellipsoid_perception.config import TrackerConfig
from ellipsoid_perception.mvee import mvee
from ellipsoid_perception.tracking import Tracker
import numpy as np
import pytest

DT_S = 0.2   # 5 Hz


def _bar(x0: float, y0: float, length_m: float = 0.6, n: int = 13) -> np.ndarray:
    """Return ``n`` points [m] of a bar along x from (x0, y0)."""
    return np.column_stack([np.linspace(x0, x0 + length_m, n), np.full(n, y0)])


def _tracker(speed_mps: float) -> Tracker:
    return Tracker(TrackerConfig(motion_source='points', max_missed_frames=3, max_coast_s=1.0,
                                 association=AssociationConfig(reacquire_speed_mps=speed_mps)))


def _ids(tracker: Tracker, frames: list[list[np.ndarray]]) -> list[set[int]]:
    """Run frames of point sets (one ellipse each) at 5 Hz; return the ids published per frame."""
    out = []
    for index, sets in enumerate(frames):
        tracks = tracker.update([mvee(p) for p in sets], index * DT_S, sets)
        out.append({t.id for t in tracks})
    return out


def _hidden_then_jumped(jump_m: float) -> list[list[np.ndarray]]:
    """Return a bar seen 5 frames, hidden 2 (0.6 s unseen), then ``jump_m`` further along x."""
    return [[_bar(0.0, 0.0)]] * 5 + [[]] * 2 + [[_bar(jump_m, 0.0)]] * 3


@pytest.mark.parametrize('speed_mps, expected_ids', [(0.0, 2), (1.5, 1)])
def test_a_piece_back_beyond_the_gate_after_a_coast_keeps_its_id(speed_mps, expected_ids):
    # 2.4 m off after 0.6 s unseen: beyond the gate 2, within 2 + min(1.5 x 0.6, 0.6) = 2.6.
    per_frame = _ids(_tracker(speed_mps), _hidden_then_jumped(2.4))
    assert len(set().union(*per_frame)) == expected_ids
    assert all(len(ids) == 1 for ids in per_frame if ids)


def test_the_grown_gate_still_refuses_what_the_unseen_time_cannot_explain():
    # 2.8 m off after 0.6 s: beyond 2.6, a new obstacle.
    per_frame = _ids(_tracker(1.5), _hidden_then_jumped(2.8))
    assert len(set().union(*per_frame)) == 2


ON = AssociationConfig(reacquire_speed_mps=1.5, reacquire_max_extra=0.6)


def test_reacquired_never_changes_a_pair_of_the_first_assignment():
    cost = np.array([[0.5, 2.5],       # track 0 matched to measurement 0 by the assignment
                     [2.2, 9.0]])      # track 1 left over, unseen 0.3 s: gate 2.45
    pairs = [(0, 0)]
    assert reacquired(cost, pairs, np.array([0.2, 0.3]), 2.0, ON) == []
    cost[1, 1] = 2.4
    assert reacquired(cost, pairs, np.array([0.2, 0.3]), 2.0, ON) == [(1, 1)]


def test_the_gate_grows_with_the_unseen_time_up_to_its_cap():
    cost = np.array([[2.5]])
    assert reacquired(cost, [], np.array([0.2]), 2.0, ON) == []        # 2.3
    assert reacquired(cost, [], np.array([0.4]), 2.0, ON) == [(0, 0)]  # 2.6
    cost[0, 0] = 2.7
    assert reacquired(cost, [], np.array([2.0]), 2.0, ON) == []        # capped at 2.6


def test_a_track_unseen_longer_than_the_limit_is_not_reacquired():
    limited = AssociationConfig(reacquire_speed_mps=1.5, reacquire_max_extra=0.6,
                                reacquire_max_unseen_s=0.6)
    cost = np.array([[2.3]])
    assert reacquired(cost, [], np.array([0.5]), 2.0, limited) == [(0, 0)]
    assert reacquired(cost, [], np.array([0.8]), 2.0, limited) == []
    assert reacquired(cost, [], np.array([0.8]), 2.0, ON) == [(0, 0)]


def test_reacquired_is_off_at_zero_speed():
    cost = np.array([[2.1]])
    assert reacquired(cost, [], np.array([1.0]), 2.0, AssociationConfig()) == []


def test_a_reacquired_track_restarts_its_velocity_variance():
    tracker = _tracker(1.5)
    _ids(tracker, _hidden_then_jumped(2.4)[:8])     # re-identified in frame 7
    (track,) = tracker._tracks                      # noqa: SLF001 (the filter's state)
    kept = _tracker(1.5)
    kept.config.association.reacquire_velocity = 'keep'
    _ids(kept, _hidden_then_jumped(2.4)[:8])
    (kept_track,) = kept._tracks                    # noqa: SLF001
    assert track.kf.P[3, 3] > 10.0 * kept_track.kf.P[3, 3]


def test_a_reacquired_track_may_restart_its_velocity_at_zero():
    # A bar moving 1.5 m/s across itself, hidden 2 frames (predicted 0.9 m on), then seen
    # 2.3 m beyond its prediction: re-identified, its velocity set to zero.
    frames = [[_bar(0.0, 0.3 * k)] for k in range(5)] + [[]] * 2 + [[_bar(0.0, 4.4)]]
    moving = _tracker(1.5)
    _ids(moving, frames[:-1])
    (before,) = moving._tracks                      # noqa: SLF001 (the filter's state)
    assert before.kf.x[4] > 1.0
    zeroed = _tracker(1.5)
    zeroed.config.association.reacquire_velocity = 'zero'
    assert len(set().union(*_ids(zeroed, frames))) == 1
    (track,) = zeroed._tracks                       # noqa: SLF001
    assert abs(track.kf.x[4]) < 0.5 * before.kf.x[4]
