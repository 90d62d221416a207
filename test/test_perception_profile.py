"""
Check the perception profile's pieces on a short replay through the front end.

The stage timers leave the code as they found it, and the track comparison between two
checkouts finds a change.
"""
from ellipsoid_perception import pipeline
from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_tools import perception_profile
import numpy as np


def _frames(count: int = 4) -> list:
    """Return ``count`` frames of a wall and a box seen from a sensor at the origin."""
    rng = np.random.default_rng(0)
    wall = np.column_stack((np.linspace(-2.0, 2.0, 60), np.full(60, 3.0)))
    box = np.column_stack((np.linspace(0.5, 1.0, 12), np.full(12, 1.5)))
    return [(0.05 * k, np.vstack((wall, box + [0.02 * k, 0.0]))
             + rng.normal(0.0, 0.01, (72, 2)), np.zeros(2)) for k in range(count)]


def test_stage_timers_time_each_frame_and_restore_the_functions() -> None:
    original = pipeline.segment_labels
    config = PerceptionConfig.from_yaml(perception_profile.LIDAR_CONFIG)
    timer = perception_profile.StageTimer('cpu')
    with perception_profile.stages_timed(timer):
        assert pipeline.segment_labels is not original
        rows, ms = perception_profile.replay(_frames(), config, timer)
    assert pipeline.segment_labels is original
    assert len(timer.rows) == len(ms) == 4 and all(rows[1:])     # tracks from frame 2 on
    assert all('segmentation: segment_labels' in row and 'tracking (all)' in row
               for row in timer.rows)
    assert all(row['tracking (all)'] <= row['total (process)'] for row in timer.rows)
    table = perception_profile.stage_table(timer.rows)
    assert table.count('\n') == len(perception_profile.STAGES) + 2


def test_the_same_frames_give_the_same_tracks_and_a_change_is_found() -> None:
    config = PerceptionConfig.from_yaml(perception_profile.LIDAR_CONFIG)
    first = {'a': perception_profile.replay(_frames(), config)[0]}
    second = {'a': perception_profile.replay(_frames(), config)[0]}
    assert perception_profile.largest_difference(first, second) == (0.0, '')
    moved = {'a': [list(frame) for frame in second['a']]}
    row = list(moved['a'][2][0])
    row[2] += 1e-6                                    # cx of one track in frame 2
    moved['a'][2][0] = tuple(row)
    gap, where = perception_profile.largest_difference(first, moved)
    assert gap == np.float64(1e-6) or abs(gap - 1e-6) < 1e-12
    assert where == 'a frame 2'
    assert perception_profile.largest_difference(first, {'a': moved['a'][:2]})[0] == np.inf


def test_sequences_pool_into_the_bench_rows() -> None:
    assert perception_profile.bench_row('map-5@20Hz') == 'sim maps, 20 Hz'
    assert perception_profile.bench_row('random-11@5Hz') == 'sim random, 5 Hz'
    assert perception_profile.bench_row('bag-scan') == 'real bag, scan'
    table = perception_profile.row_table({'map-2@20Hz': [1.0, 2.0], 'map-5@20Hz': [30.0],
                                          'random-0@20Hz': [4.0]})
    lines = table.splitlines()
    assert len(lines) == 4                                      # header, rule, two rows
    assert lines[2] == '| sim maps, 20 Hz | 3 | 2.00 | 27.20 |'  # pooled: median of 1, 2, 30
    assert lines[3].startswith('| sim random, 20 Hz | 1 | 4.00 |')
