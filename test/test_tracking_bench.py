"""Tracking metrics on hand-made sequences with known answers, and a quick benchmark run."""
from ellipsoid_common.track import Track
from ellipsoid_tools import report_sections, tracking_bench, tracking_labels
from ellipsoid_tools.tracking_metrics import evaluate, pool
from ellipsoid_tools.tracking_sources import bag_frames, Sequence, TruthFrame, TruthObject
import numpy as np
import pytest


def _frame(t, centres, ids, velocities=None):
    points, owner, states = [], [], {}
    for (x, y), obj_id, v in zip(centres, ids, velocities or [(0.0, 0.0)] * len(ids)):
        ring = np.array([[x + 0.1 * np.cos(a), y + 0.1 * np.sin(a)]
                         for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)])
        points.append(ring)
        owner += [obj_id] * len(ring)
        states[obj_id] = np.array([obj_id, x, y, 0.0, v[0], v[1], 0.0])
    return TruthFrame(t, np.vstack(points), np.array(owner), states)


def _track(track_id, x, y, vx=0.0, vy=0.0, age=10):
    return Track(track_id, 0.0, x, y, 0.2, 0.2, 0.0, vx, vy, 0.0, age=age)


def _static_sequence(n=10):
    frames = [_frame(0.1 * k, [(0.0, 0.0)], [1]) for k in range(n)]
    return Sequence('static', frames, {1: TruthObject(1, static=True)})


def test_a_perfect_static_track_scores_perfectly():
    seq = _static_sequence()
    m = evaluate(seq, [[_track(7, 0.0, 0.0)] for _ in seq.frames], [1.0] * 10)
    assert m['ids_per_part'] == 1.0 and m['switches_per_part_100f'] == 0.0
    assert m['idf1'] == 1.0 and m['static_median'] == 0.0 and m['static_p90'] == 0.0
    assert m['static_moving_share'] == 0.0 and m['false_per_frame'] == 0.0
    assert m['coverage'] == 1.0 and m['ms_median'] == 1.0


def test_an_id_switch_is_counted_and_lowers_idf1():
    seq = _static_sequence()
    outputs = [[_track(1 if k < 5 else 2, 0.0, 0.0)] for k in range(10)]
    m = evaluate(seq, outputs, [1.0] * 10)
    assert m['counts']['switches'] == 1 and m['ids_per_part'] == 2.0
    assert m['switches_per_part_100f'] == 10.0
    assert abs(m['idf1'] - 0.5) < 1e-12
    assert m['main_id_share'][1] == 0.5 and m['longest_run'][1] == 5


def test_a_fragmenting_tracker_is_penalised():
    seq = _static_sequence()
    steady = evaluate(seq, [[_track(1, 0.0, 0.0)] for _ in range(10)], [1.0] * 10)
    fragmenting = evaluate(seq, [[_track(k + 1, 0.0, 0.0)] for k in range(10)], [1.0] * 10)
    assert fragmenting['ids_per_part'] == 10.0 and fragmenting['counts']['switches'] == 9
    assert fragmenting['idf1'] < 0.2 < steady['idf1']


def test_phantom_static_motion_and_false_tracks_and_velocity_error():
    seq = _static_sequence()
    outputs = [[_track(1, 0.0, 0.0, vx=0.5), _track(2, 5.0, 5.0)] for _ in range(10)]
    m = evaluate(seq, outputs, [1.0] * 10)
    assert m['static_median'] == 0.5 and m['static_moving_share'] == 1.0
    assert m['static_moving_per_frame'] == 1.0 and m['false_per_frame'] == 1.0
    moving = Sequence('moving', [_frame(0.1 * k, [(0.1 * k, 0.0)], [3], [(1.0, 0.0)])
                                 for k in range(10)], {3: TruthObject(3, static=False)})
    young = [[_track(1, 0.1 * k, 0.0, vx=1.3, age=k + 1)] for k in range(10)]
    m = evaluate(moving, young, [1.0] * 10)
    assert m['v_samples'] == 6 and abs(m['v_rmse'] - 0.3) < 1e-9   # ages 5..10 only
    pooled = pool([m, m])
    assert pooled['v_samples'] == 12 and abs(pooled['v_rmse'] - 0.3) < 1e-9


def test_a_plus_has_two_parts_and_two_arm_tracks_are_not_fragmentation():
    frames = [_frame(0.1 * k, [(0.0, 0.0), (1.0, 0.0)], [1, 1]) for k in range(10)]
    seq = Sequence('plus', frames, {1: TruthObject(1, static=True, parts=2)})
    m = evaluate(seq, [[_track(1, 0.0, 0.0), _track(2, 1.0, 0.0)] for _ in range(10)],
                 [1.0] * 10)
    assert m['ids_per_part'] == 1.0 and m['idf1'] == 1.0


def test_section_replaces_only_between_the_markers(tmp_path):
    path = tmp_path / 'results.md'
    path.write_text('# Results\n\nbefore\n', encoding='utf-8')
    report_sections.write_section(path, report_sections.TRACKING, 'first')
    report_sections.write_section(path, report_sections.TRACKING, 'second')
    text = path.read_text(encoding='utf-8')
    assert text.startswith('# Results\n\nbefore\n')
    assert text.count(tracking_bench.MARK_BEGIN) == 1 and 'second' in text
    assert 'first' not in text


def test_quick_run_on_one_map(tmp_path, capsys):
    out = tmp_path / 'report.md'
    argv = ['--quick', '--random', '0', '--no-real', '--out', str(out)]
    assert tracking_bench.main(argv) == 0
    text = out.read_text(encoding='utf-8')
    assert 'sim maps, 20 Hz' in text and 'sim maps, 5 Hz' in text
    for label in tracking_bench.METHOD_LABELS.values():
        assert label in text
    assert 'classic' in capsys.readouterr().out


def test_a_wall_cut_in_three_counts_two_extra_tracks():
    frames = [_frame(0.1 * k, [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)], [1, 1, 1])
              for k in range(4)]
    seq = Sequence('wall', frames, {1: TruthObject(1, static=True)})
    pieces = [[_track(1, 0.0, 0.0), _track(2, 1.0, 0.0), _track(3, 2.0, 0.0)]] * 4
    assert evaluate(seq, pieces, [1.0] * 4)['extra_per_frame'] == 2.0


@pytest.mark.skipif(not tracking_bench.BAG.is_dir(), reason='real bag not present')
def test_committed_labels_are_reproduced_by_the_documented_rule():
    frames = bag_frames(tracking_bench.BAG, tracking_labels.TOPIC)
    made = tracking_labels.label_frames(frames)
    committed = tracking_labels.read_labels(tracking_bench.LABELS)
    assert [s for s, _ in made] == pytest.approx([s for s, _ in committed], abs=1e-6)
    for (_, a), (_, b) in zip(made, committed):
        assert (a is None) == (b is None)
        if a is not None:
            assert np.allclose(a, b, atol=1e-3)
    speeds = tracking_labels.label_speeds(committed)
    assert np.nanmax(speeds) < 2.0      # a walking person, no jump to another object


def test_a_paper_report_keeps_the_tracking_section(tmp_path):
    path = tmp_path / 'results.md'
    report_sections.write_section(path, report_sections.TRACKING, 'tracking table')
    kept = report_sections.keep_sections(path, '# Results\n\nnew paper tables\n')
    assert kept.startswith('# Results') and 'new paper tables' in kept
    assert report_sections.section_of(kept, report_sections.TRACKING) == 'tracking table'


def test_a_candidate_config_runs_beside_the_chosen_methods(tmp_path):
    out = tmp_path / 'report.md'
    candidate = tmp_path / 'candidate.yaml'
    candidate.write_text((tracking_bench.CONFIGS['ours-lidar']).read_text(encoding='utf-8'),
                         encoding='utf-8')
    argv = ['--quick', '--random', '0', '--no-real', '--methods', 'classic',
            '--config', str(candidate), '--out', str(out)]
    assert tracking_bench.main(argv) == 0
    text = out.read_text(encoding='utf-8')
    assert 'ours, candidate.yaml (candidate)' in text
    assert tracking_bench.METHOD_LABELS['classic'] in text
    assert tracking_bench.METHOD_LABELS['ours-lidar'] not in text


def test_a_later_seen_part_gets_its_own_id_without_a_switch():
    # a two-part object: the second part's first id (frame 3) is owed, a third id is a switch
    frames = [_frame(0.1 * k, [(0.0, 0.0)], [1]) for k in range(10)]
    seq = Sequence('plus', frames, {1: TruthObject(1, static=True, parts=2)})
    outputs = [[_track(1, 0.0, 0.0)] + ([_track(2, 0.0, 0.0)] if 3 <= k < 6 else [])
               + ([_track(3, 0.0, 0.0)] if k >= 6 else []) for k in range(10)]
    m = evaluate(seq, outputs, [1.0] * 10)
    assert m['counts']['switches'] == 1 and m['counts']['distinct'] == 3
    assert m['ids_per_part'] == 1.5
