"""
The pictures of a run (issue 16 item 4): snapshots where something happens, and a timeline.

The choice of snapshots is checked on data (synthetic runs whose events are known: the
closest approach, a new id, the fastest track, a velocity jump), not on pixels; the drawing is
checked on what the axes say (labels with units and the frame, the legend's arrow seconds);
``ellipsoid-nav replay --png`` and the demo's ``plot_bag`` are run on the committed bags and
must write both the snapshot PNG and the timeline PNG.
"""
from __future__ import annotations

import math
from pathlib import Path

from ellipsoid_common.track import Track
from ellipsoid_nav.sensor_conversions import xy_to_cloud
from ellipsoid_tools.demo_report import DemoResult, format_report
from ellipsoid_tools.replay import replay_bag, ReplayOptions
from ellipsoid_tools.run_plot import cloud_in_fixed_frame, plot_bag, Recording, robot_xy
from ellipsoid_tools.snapshot_choice import (choose_snapshots, frame_clearance, FrameFacts,
                                             SETTLE_FRAMES)
from ellipsoid_tools.timeline_plot import speed_axis_top, timeline_path, timeline_rows
from ellipsoid_tools.world_plot import (draw_world, legend_handles, RunData, Snapshot,
                                        VELOCITY_ARROW_S)
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'
RADIUS = 0.2   # [m]


def _track(track_id: int, cx: float, cy: float = 0.0, vx: float = 0.0) -> Track:
    return Track(id=track_id, stamp=0.0, cx=cx, cy=cy, r1=0.3, r2=0.5, theta=0.0, vx=vx)


def _drive_past(n: int = 20, closest: int = 13) -> list[FrameFacts]:
    """Return a robot driving along y = 0 past a static ellipse at x = 5, y = 1."""
    frames = []
    for k in range(n):
        robot = np.array([5.0 + 0.5 * (k - closest), 0.0])
        frames.append(FrameFacts(0.1 * k, [_track(1, 5.0, 1.0)], robot))
    return frames


def test_the_closest_approach_is_picked_and_captioned():
    picks = choose_snapshots(_drive_past(closest=11), RADIUS)
    by_index = {p.index: p.caption for p in picks}
    assert 11 in by_index and 'min clearance' in by_index[11]
    gap, what = frame_clearance(_drive_past(closest=11)[11], RADIUS)
    assert gap == pytest.approx(1.0 - 0.3 - RADIUS, abs=1e-3)   # below the r1 = 0.3 side
    assert what == 'ellipse 1'
    assert f'{gap:.2f} m' in by_index[11]
    assert [p.index for p in picks] == sorted(p.index for p in picks)


def test_true_outlines_win_over_the_ellipses_for_the_clearance():
    square = np.array([[4.0, 0.5], [6.0, 0.5], [6.0, 2.0], [4.0, 2.0]])
    frame = FrameFacts(0.0, [_track(1, 5.0, 1.0)], np.array([5.0, 0.0]), [square])
    gap, what = frame_clearance(frame, RADIUS)
    assert gap == pytest.approx(0.5 - RADIUS, abs=1e-9) and what == 'the true outlines'


def test_new_ids_fastest_track_and_velocity_jump_each_get_their_frame():
    frames = _drive_past(n=30, closest=29)
    for k in range(30):
        frames[k].robot_xy = None                       # no clearance event this time
    for k in range(8, 30):               # id 7 appears at frame 8, jumps to 4 m/s at 20
        frames[k].tracks.append(_track(7, 0.0, -3.0, vx=4.0 if k == 20 else 0.5))
    for k in range(15, 30):                              # ids 8 and 9 appear at frame 15
        frames[k].tracks += [_track(8, 2.0, -3.0), _track(9, 4.0, -3.0)]
    picks = {p.index: p.caption for p in choose_snapshots(frames, RADIUS, n_panels=4)}
    assert 'new ids 8, 9' in picks[15]                  # the most ids at once
    assert 'fastest track: id 7 at 4.00 m/s' in picks[20]
    assert 'largest velocity jump: id 7, 3.50 m/s' in picks[20]
    assert 'start' in picks[0]                           # a free panel: the start
    assert len(picks) == 4


def test_a_track_starting_from_rest_is_not_a_velocity_event():
    # [m/s] from rest, then a 0.5 m/s step at the 7th frame, and a 0.1 m/s wobble (noise)
    speeds = [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.5, 1.5, 1.4, 1.5]
    frames = [FrameFacts(0.1 * k, [_track(1, 0.0, vx=v)]) for k, v in enumerate(speeds)]
    picks = {p.index: p.caption for p in choose_snapshots(frames, RADIUS, n_panels=2)}
    assert SETTLE_FRAMES >= 2          # the 0 -> 1 m/s step at the id's 2nd frame is ignored
    assert 'largest velocity jump: id 1, 0.50 m/s' in picks[6]
    assert 1 not in picks
    wobble = [FrameFacts(0.1 * k, [_track(1, 0.0, vx=1.0 + 0.1 * (k % 2))]) for k in range(9)]
    assert all('jump' not in p.caption for p in choose_snapshots(wobble, RADIUS))
    creeping = [FrameFacts(0.1 * k, [_track(1, 0.0, vx=0.2)]) for k in range(9)]
    assert all('fastest' not in p.caption for p in choose_snapshots(creeping, RADIUS))


def test_fewer_panels_than_events_keeps_the_first_kinds():
    frames = _drive_past(n=20, closest=3)
    frames[10].tracks.append(_track(5, 0.0, -3.0, vx=2.0))
    picks = choose_snapshots(frames, RADIUS, n_panels=1)
    assert len(picks) == 1 and picks[0].index == 3 and 'min clearance' in picks[0].caption


def test_timeline_rows_and_speed_axis():
    rows = timeline_rows([(0.0, [_track(1, 0.0, vx=3.0), _track(2, 1.0)]),
                          (0.1, [_track(1, 0.3, vx=4.0)])])
    assert rows.shape == (3, 3)
    assert rows[:, 1].tolist() == [1.0, 2.0, 1.0]
    assert rows[:, 2] == pytest.approx([3.0, 0.0, 4.0])
    walls = np.r_[np.full(200, 0.05), 40.0]        # one outlier must not flatten the band
    assert speed_axis_top(walls) == pytest.approx(3.0)
    fast = np.full(50, 5.5)                         # map-2's plus at 5.5 m/s stays visible
    assert speed_axis_top(fast) == pytest.approx(5.5)
    assert timeline_path('/x/run.png') == Path('/x/run_timeline.png')


def test_a_panel_names_units_frame_and_arrow_seconds():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    snap = Snapshot(t=1.0, points=np.array([[1.0, 1.0]]), tracks=[_track(3, 1.0, vx=1.0)],
                    caption='min clearance 0.10 m (to ellipse 3)')
    data = RunData(snapshots=[snap], trajectory=np.array([[0.0, 0.0, 0.0, 0.0],
                                                          [1.0, 0.5, 0.0, math.pi / 2]]),
                   goal=np.array([3.0, 0.0]), frame_id='map', t0=0.0)
    fig, ax = plt.subplots()
    draw_world(ax, data, snap, 'b')
    assert ax.get_xlabel() == 'x [m] (map)' and ax.get_ylabel() == 'y [m] (map)'
    assert ax.get_title().startswith('(b) t = 1.00 s, 1 ellipses')
    assert 'min clearance' in ax.get_title()
    labels = [h.get_label() for h in legend_handles(data)]
    plt.close(fig)
    assert f'velocity: arrow = {VELOCITY_ARROW_S:g} s of motion' in labels
    assert any(label.startswith('robot') and 'heading' in label for label in labels)
    assert 'goal' in labels and 'sensed points' in labels
    assert 'MPC predicted path' not in labels          # no plan in any panel


def test_robot_position_is_the_last_pose_at_or_before_t():
    trajectory = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 2.0, 0.0]])
    assert robot_xy(trajectory, 1.5).tolist() == [1.0, 0.0]
    assert robot_xy(trajectory, -1.0).tolist() == [0.0, 0.0]
    assert robot_xy(np.zeros((0, 3)), 1.0) is None


def test_a_laser_frame_cloud_is_drawn_in_the_fixed_frame():
    rec = Recording(name='run', odom=[(1.0, 1.0, 2.0, math.pi / 2)], frame_id='odom',
                    robot_frame='base_link', sensor_poses={'laser': (0.1, 0.0, 0.0)})
    laser = xy_to_cloud(np.array([[1.0, 0.0]]), 'laser', 1.0)
    assert cloud_in_fixed_frame(rec, laser, 1.0) == pytest.approx(np.array([[1.0, 3.1]]))
    base = xy_to_cloud(np.array([[1.0, 0.0]]), 'base_link', 1.0)
    assert cloud_in_fixed_frame(rec, base, 1.0) == pytest.approx(np.array([[1.0, 3.0]]))
    fixed = xy_to_cloud(np.array([[1.0, 0.0]]), 'odom', 1.0)
    assert cloud_in_fixed_frame(rec, fixed, 1.0) == pytest.approx(np.array([[1.0, 0.0]]))
    unknown = xy_to_cloud(np.array([[1.0, 0.0]]), 'camera', 1.0)
    assert cloud_in_fixed_frame(rec, unknown, 1.0).shape == (0, 2)


def test_replay_writes_the_snapshot_and_timeline_pngs(tmp_path):
    png = tmp_path / 'map2.png'
    result = replay_bag(ReplayOptions(bag=str(ROOT / 'bags' / 'map-2'), png=str(png),
                                      max_frames=12, quiet=True))
    assert result.png == str(png) and result.timeline_png == str(tmp_path / 'map2_timeline.png')
    for path in (png, tmp_path / 'map2_timeline.png'):
        assert path.read_bytes()[:8] == PNG_MAGIC
    assert result.summary()['timeline_png'] == result.timeline_png


def test_the_demo_figure_of_a_committed_bag_has_its_timeline(tmp_path):
    png = plot_bag(ROOT / 'bags' / 'map-5', tmp_path / 'map5.png', title='map-5')
    assert png.read_bytes()[:8] == PNG_MAGIC
    assert timeline_path(png).read_bytes()[:8] == PNG_MAGIC


def test_the_demo_report_names_the_timeline_beside_the_figure(tmp_path):
    png = tmp_path / 'demo.png'
    result = DemoResult(status='reached', png_path=png)
    assert 'track timeline' not in format_report(result)      # no timeline file: not named
    timeline_path(png).write_bytes(PNG_MAGIC)
    assert f'track timeline: {timeline_path(png)}' in format_report(result)


def test_replay_with_the_planner_keeps_each_frames_mpc_path_for_the_figure():
    result = replay_bag(ReplayOptions(bag=str(ROOT / 'bags' / 'map-2'), planner=True,
                                      max_frames=4, quiet=True))
    solved = [f for f in result.frames if f.plan.size]
    assert len(solved) == len(result.mpc_ms) >= 3
    for frame in solved:
        assert frame.plan.shape[1] == 2 and len(frame.plan) > 2
        assert np.all(np.isfinite(frame.plan))
        assert frame.plan[0] == pytest.approx([0.0, -5.0], abs=0.3)   # starts at the robot
