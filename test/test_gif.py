"""
``ellipsoid-nav gif``: an animated GIF of a recorded run (issue 14's README picture).

Drawn from the committed Map-5 bag (a few frames, to stay quick) and from a synthetic run with
a predicted path; the committed ``docs/demo.gif`` is a GIF of the size the README promises.
"""
from __future__ import annotations

from pathlib import Path

from ellipsoid_common.track import Track
from ellipsoid_tools import cli
from ellipsoid_tools.gif import load_paths, load_run_frames, view_extent, write_gif
from ellipsoid_tools.run_plot import RunData, Snapshot
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / 'bags' / 'map-5'


def test_gif_of_a_committed_bag_via_the_cli(tmp_path, capsys):
    output = tmp_path / 'run.gif'
    assert cli.main(['gif', str(BAG), '-o', str(output), '--frames', '3', '--dpi', '40']) == 0
    assert len(load_run_frames(output)) == 3
    assert str(output) in capsys.readouterr().out


def test_bag_without_planner_path_gives_no_paths():
    stamps, paths, frame_id = load_paths(BAG)
    assert stamps == [] and paths == [] and frame_id == ''


def test_synthetic_run_with_a_predicted_path(tmp_path):
    track = Track(id=3, stamp=1.0, cx=2.0, cy=0.5, r1=0.2, r2=0.6, theta=0.3, vx=-1.0)
    snapshots = [Snapshot(t=t, points=np.array([[2.0, 0.5], [2.3, 0.6]]), tracks=[track])
                 for t in (1.0, 1.5)]
    data = RunData(snapshots=snapshots, trajectory=np.array([[1.0, 0.0, 0.0],
                                                             [1.5, 0.5, 0.1]]),
                   goal=np.array([5.0, 0.0]), title='synthetic')
    paths = ([1.0, 1.5], [np.array([[0.0, 0.0], [1.0, 0.2]]), np.array([[0.5, 0.1]])])
    output = write_gif(data, paths, tmp_path / 'synthetic.gif', 'odom', fps=4, dpi=30)
    assert len(load_run_frames(output)) == 2
    x0, x1, y0, y1 = view_extent(data)
    assert x0 <= 0.0 and x1 >= 5.0 and y0 <= 0.0 <= y1


def test_committed_demo_gif_is_small_and_animated():
    gif = ROOT / 'docs' / 'demo.gif'
    assert gif.stat().st_size < 2_000_000
    assert len(load_run_frames(gif)) >= 10
    assert 'docs/demo.gif' in (ROOT / 'README.md').read_text()
