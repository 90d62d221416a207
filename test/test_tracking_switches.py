"""The switch classifier of ``ellipsoid_tools.tracking_switches`` on hand-made frames."""
from ellipsoid_common.track import Track
from ellipsoid_tools.tracking_sources import Sequence, TruthFrame, TruthObject
from ellipsoid_tools.tracking_switches import switch_events
import numpy as np


def _ring(x: float, y: float) -> np.ndarray:
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    return np.column_stack([x + 0.1 * np.cos(angles), y + 0.1 * np.sin(angles)])


def _sequence(n: int) -> Sequence:
    """Two static boxes (one part each), far apart, seen in every frame."""
    frames = [TruthFrame(0.1 * k, np.vstack([_ring(0.0, 0.0), _ring(5.0, 0.0)]),
                         np.array([1] * 8 + [2] * 8)) for k in range(n)]
    return Sequence('two', frames, {1: TruthObject(1, True), 2: TruthObject(2, True)})


def _track(track_id: int, x: float) -> Track:
    return Track(track_id, 0.0, x, 0.0, 0.2, 0.2, 0.0, 0.0, 0.0, 0.0, age=10)


def _state(seen: bool) -> dict:
    return {'seen': seen, 'missed': 0 if seen else 1, 'age': 10, 'xy': np.zeros(2)}


def test_each_switch_gets_its_cause():
    outputs = [[_track(0, 0.0), _track(1, 5.0)],
               [_track(0, 0.0), _track(2, 0.0), _track(1, 5.0)],   # a second piece on 1
               [_track(3, 0.0), _track(1, 5.0)],                    # 0 coasting, 3 new
               [_track(1, 0.0)]]                                    # 1 leaves 2 for 1
    states = [{0: _state(True), 1: _state(True)},
              {0: _state(True), 1: _state(True), 2: _state(True)},
              {0: _state(False), 1: _state(True), 3: _state(True)},
              {1: _state(True)}]
    events = switch_events(_sequence(4), outputs, states)
    causes = {(e['frame'], e['object'], e['new']): e['cause'] for e in events}
    assert causes == {(1, 1, 2): 'extra-piece>parts', (2, 1, 3): 'gate',
                      (3, 1, 1): 'id-from-other'}
