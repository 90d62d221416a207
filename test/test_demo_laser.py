"""
Issue 14: ``make demo BASE=unicycle MAP=map-3`` with a laser frame 0.1 m ahead of base_link.

The unicycle demo senses with the sim's lidar from a ``laser`` frame (the cloud and the scan
are published in it), perception runs the laser configuration config/perception_lidar.yaml
(issue 16: it reads ``/scan``) and places that frame from ``sensor_frames`` / ``sensor_poses``
(no tf2 here), and the demo writes the perception parameters it used into the bag directory,
since nobody can record ``/tf_static``. End to end (the four node processes over Fast DDS, as
test_end_to_end.py) the vehicle reaches the goal with no ``unknown_frame`` rejection and every
scan answered, and ``ellipsoid-nav replay`` of the bag's scans with the recorded parameters
places the laser and gives the recorded ``/ellipses`` again (same counts, centres within 1e-4 m,
as test_replay.py). Without those parameters replay has nothing to place ``laser`` with and
rejects every cloud.
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
import shutil

from ellipsoid_nav.bag import open_bag
from ellipsoid_nav.ellipse_array import decode_tracks
from ellipsoid_tools import demo
from ellipsoid_tools.demo_frames import (LASER_FRAME, perception_input,
                                         RECORDED_PERCEPTION_PARAMS, resolve_sensing)
from ellipsoid_tools.replay import replay_bag, ReplayOptions
from ellipsoid_tools.replay_inputs import recorded_sensor_poses
from ellipsoid_tools.run_measurements import _pair_empty_answers, loop_timing
import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
E2E_TIMEOUT_S = 90.0          # wall clock for the whole episode incl. start-up [s]
CENTRE_TOLERANCE_M = 1e-4     # [m] as test_replay.py (cross-CPU rounding ~3e-6 m)


def _demo_options(argv: list[str]) -> demo.DemoOptions:
    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    return demo.options_from_args(parser.parse_args(argv))


def test_unicycle_implies_lidar_and_the_laser_unless_overridden():
    assert resolve_sensing('unicycle', None, None) == (True, 0.1)
    assert resolve_sensing('holonomic', None, None) == (False, 0.0)
    assert resolve_sensing('unicycle', 'map', 0.0) == (False, 0.0)
    options = _demo_options(['--base', 'unicycle', '--map', 'map-3'])
    assert options.lidar and options.laser_offset_m == 0.1
    assert _demo_options(['--lidar', '--laser-offset', '0.2']).laser_offset_m == 0.2
    sim = demo._sim_parameters(options)
    assert sim['sensing_mode'] == 'lidar' and sim['sensor_frame'] == LASER_FRAME
    assert sim['sensor_offset_x_m'] == 0.1 and sim['cloud_frame'] == 'sensor'
    assert demo._perception_parameters(options) == {'sensor_frames': [LASER_FRAME],
                                                    'sensor_poses': [0.1, 0.0, 0.0]}
    assert demo._perception_parameters(_demo_options([])) == {}


@pytest.mark.parametrize('argv, expected', [
    ([], 'perception.yaml'),                                   # map sensing: as it was
    (['--sensing', 'lidar'], 'perception_lidar.yaml'),
    (['--lidar', '--laser-offset', '0.2'], 'perception_lidar.yaml'),
    (['--base', 'unicycle'], 'perception_lidar.yaml'),         # unicycle implies lidar
    (['--base', 'unicycle', '--sensing', 'map'], 'perception.yaml'),
])
def test_lidar_sensing_runs_the_laser_configuration(argv, expected, tmp_path):
    options = _demo_options(argv)
    params_file = demo._perception_params_file(options)
    assert params_file == ROOT / 'config' / expected and params_file.is_file()
    assert f'config {expected},' in demo._figure_title(options, tmp_path / 'bag')
    lidar = expected == 'perception_lidar.yaml'
    assert perception_input(params_file) == (('/scan', 'scans') if lidar
                                             else ('/obstacles/points', 'clouds'))
    # The recorder must hold perception's input from the first frame (replay needs it).
    assert ('/scan' in demo._gate_topics(options)) == lidar


def test_config_files_can_be_chosen_and_a_missing_one_is_refused(tmp_path, capsys):
    """``--planner-config`` / ``--perception-config`` start the nodes on those files."""
    default = _demo_options([])
    assert demo._planner_params_file(default) == ROOT / 'config' / 'planner.yaml'
    table1 = ROOT / 'config' / 'planner_table1.yaml'
    lidar = ROOT / 'config' / 'perception_lidar.yaml'
    options = _demo_options(['--planner-config', str(table1), '--perception-config', str(lidar)])
    assert demo._planner_params_file(options) == table1
    assert demo._perception_params_file(options) == lidar
    title = demo._figure_title(options, tmp_path / 'bag')
    assert 'perception_lidar.yaml' in title and 'planner_table1.yaml' in title
    with pytest.raises(SystemExit):
        _demo_options(['--planner-config', str(tmp_path / 'missing.yaml')])
    assert 'no such file' in capsys.readouterr().err


def test_an_empty_answer_answers_the_newest_waiting_input():
    """A lidar that sees nothing answers with no rows: paired by receive time, not lost."""
    ms = 1_000_000
    inputs = {4.65: 70 * ms, 4.7: 122 * ms, 4.75: 164 * ms, 4.8: 211 * ms}
    answers = {4.8: 212 * ms}                            # a stamped answer
    # Receive times as in a recorded lidar demo: the answer to 4.7 logged 0.5 ms before 4.7.
    _pair_empty_answers(inputs, answers, [80 * ms, int(121.5 * ms), 172 * ms])
    assert answers == {4.65: 80 * ms, 4.7: int(121.5 * ms), 4.75: 172 * ms, 4.8: 212 * ms}
    lonely = {}
    _pair_empty_answers({1.0: 500 * ms}, lonely, [100 * ms])   # before its input: no pair
    assert lonely == {}


def test_makefile_passes_the_overrides():
    text = (ROOT / 'Makefile').read_text(encoding='utf-8')
    assert '$(if $(LASER_OFFSET),--laser-offset $(LASER_OFFSET),)' in text
    assert '$(if $(SENSING),--sensing $(SENSING),)' in text


@pytest.fixture(scope='module')
def laser_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('laser_e2e')
    options = _demo_options(['--base', 'unicycle', '--map', 'map-3', '--out', str(out),
                             '--bag-name', 'map-3_laser', '--no-png',
                             '--timeout-s', str(E2E_TIMEOUT_S)])
    return demo.run_demo(dataclasses.replace(options, quiet=True))


def test_reaches_the_goal_with_the_laser_frame(laser_run):
    from ellipsoid_tools.demo_report import format_report
    report = format_report(laser_run)
    assert laser_run.error == '', report
    assert laser_run.status == 'reached', report
    assert laser_run.outcome.get('collided', False) is False, report
    diag = laser_run.perception_diag
    assert diag, 'no perception /diagnostics'
    assert diag.get('rejected.unknown_frame', '0') == '0', diag
    with open_bag(laser_run.bag_path) as bag:
        first = next(msg for _, _, msg in bag.deserialized(['/obstacles/points']))
        first_scan = next(msg for _, _, msg in bag.deserialized(['/scan']))
    assert first.header.frame_id == LASER_FRAME and first_scan.header.frame_id == LASER_FRAME


def test_perception_ran_the_laser_file_and_answered_every_scan(laser_run):
    from ellipsoid_tools.demo_report import format_report
    report = format_report(laser_run)
    assert laser_run.perception_config == 'perception_lidar.yaml', report
    assert 'scans skipped' in report and ', perception_lidar.yaml)' in report, report
    recorded = laser_run.bag_path / RECORDED_PERCEPTION_PARAMS
    assert 'perception_lidar.yaml' in recorded.read_text(encoding='utf-8').splitlines()[0]
    params = yaml.safe_load(recorded.read_text(encoding='utf-8'))
    section = params['perception_node']['ros__parameters']
    assert (section['use_scan'], section['use_points']) == (True, False)
    assert section['tracker']['motion_source'] == 'points'
    assert section['sensor_frames'] == [LASER_FRAME]
    timing = loop_timing(laser_run.bag_path, '/scan')
    assert timing.clouds >= 20 and timing.unanswered == [], timing.summary()
    assert timing.summary().startswith(f'{timing.clouds} scans at'), timing.summary()
    assert laser_run.loop_timing == timing.summary()          # what the demo printed
    assert laser_run.outcome.get('lockstep_timeouts') == 0, report


def _recorded_frames(bag_dir: Path) -> list[tuple[float, list]]:
    frames = []
    with open_bag(bag_dir) as bag:
        for _, _, msg in bag.deserialized(['/ellipses']):
            tracks = decode_tracks(msg)
            if tracks:
                frames.append((tracks[0].stamp, tracks))
    return frames


def test_the_bag_replays_with_the_same_frames(laser_run, tmp_path):
    bag_dir = laser_run.bag_path
    assert (bag_dir / RECORDED_PERCEPTION_PARAMS).is_file()
    assert recorded_sensor_poses(bag_dir) == {LASER_FRAME: (0.1, 0.0, 0.0)}
    replayed = replay_bag(ReplayOptions(bag=str(bag_dir), scan_topic='/scan',
                                        config=str(bag_dir / RECORDED_PERCEPTION_PARAMS),
                                        follow_recorded=True, quiet=True))
    assert 'unknown_frame' not in replayed.skipped, replayed.skipped
    frames = _recorded_frames(bag_dir)
    assert len(frames) >= 20
    by_stamp = {f.stamp: f for f in replayed.frames}
    worst = 0.0
    for stamp, recorded in frames:
        assert stamp in by_stamp, f'recorded frame at {stamp:.3f} s was not replayed'
        again = by_stamp[stamp].tracks
        assert len(again) == len(recorded), f'at {stamp:.3f} s: {len(recorded)} vs {len(again)}'
        a = np.array(sorted((t.cx, t.cy) for t in recorded))
        b = np.array(sorted((t.cx, t.cy) for t in again))
        worst = max(worst, float(np.max(np.linalg.norm(a - b, axis=1))))
    assert worst <= CENTRE_TOLERANCE_M, f'centres differ by up to {worst:.3g} m'


def test_without_the_recorded_params_the_laser_is_unknown(laser_run, tmp_path):
    bare = tmp_path / 'bare'
    shutil.copytree(laser_run.bag_path, bare)
    (bare / RECORDED_PERCEPTION_PARAMS).unlink()
    replayed = replay_bag(ReplayOptions(bag=str(bare), max_frames=5, quiet=True))
    assert not replayed.frames and replayed.skipped.get('unknown_frame', 0) > 0
