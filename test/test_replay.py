"""
Replaying the committed bags (``bags/map-2``, ``bags/map-5``) reproduces their ``/ellipses``.

The bags were recorded over DDS by ``ellipsoid-nav bags regenerate`` with the sim in lockstep,
so ``perception_node`` answered every cloud (the bag's ``/ellipses`` and ``/diagnostics`` say
so; checked below). Replay runs the same deterministic perception core (fixed seed, same
config file) on the same clouds in the same order, and CDR float64 values round-trip
exactly, so each recorded frame must come back with the same number of ellipses and centres
within ``CENTRE_TOLERANCE_M``.

Why 1e-4 m. The replay is bit-exact only on the machine that recorded the bag: OpenBLAS picks
its kernels per CPU (and ``OPENBLAS_CORETYPE``), and another kernel rounds a dot product
differently in the last bits. Through the VB-GMM iterations and Khachiyan's loop that grows
to ~3e-6 m on an AMD EPYC against bags recorded on an Intel CPU (measured; issue 15). A real
divergence (a skipped or reordered cloud, another config, a changed seed or algorithm) changes
counts or moves centres by centimetres to metres, so 1e-4 m (30x the cross-CPU noise, 100x
below a real change) still catches every one, and equal counts are required per frame.

Map-2 (one plus translating at (5, 2) m/s and turning at pi/2 rad/s) also checks the velocity
estimates against ``/sim/obstacle_states`` from frame 5 on: |v - v_true| < 0.3 m/s and
|omega - omega_true| < 0.15 rad/s (the perception issue's bounds), per frame (mean over the
frame's tracks) and as the median over all tracks.
"""
from __future__ import annotations

from pathlib import Path

from ellipsoid_nav.bag import open_bag
from ellipsoid_nav.ellipse_array import decode_tracks
from ellipsoid_tools.bag_tools import loop_timing, unanswered_clouds
from ellipsoid_tools.replay import replay_bag, ReplayOptions
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
BAGS = {name: ROOT / 'bags' / name for name in ('map-2', 'map-5')}
CENTRE_TOLERANCE_M = 1e-4   # [m] cross-CPU rounding ~3e-6 m; a real change >= 1e-2 m
V_BOUND = 0.3        # [m/s]
OMEGA_BOUND = 0.15   # [rad/s]
WARMUP_FRAMES = 5


def _recorded(bag_dir: Path) -> tuple[list[tuple[float, list]], dict[str, str]]:
    """Return the recorded non-empty /ellipses frames by stamp and the last diagnostics."""
    frames, diag = [], {}
    with open_bag(bag_dir) as bag:
        for topic, _, msg in bag.deserialized(['/ellipses', '/diagnostics']):
            if topic == '/ellipses':
                tracks = decode_tracks(msg)
                if tracks:
                    frames.append((tracks[0].stamp, tracks))
            else:
                for status in msg.status:
                    if 'perception' in status.name:
                        diag = {kv.key: kv.value for kv in status.values}
    return frames, diag


@pytest.fixture(scope='module', params=sorted(BAGS))
def replayed(request, tmp_path_factory):
    bag_dir = BAGS[request.param]
    if not bag_dir.is_dir():
        pytest.fail(f'{bag_dir} missing: run `ellipsoid-nav bags regenerate`')
    out = tmp_path_factory.mktemp('replay') / request.param
    result = replay_bag(ReplayOptions(bag=str(bag_dir), out=str(out), follow_recorded=True))
    return request.param, bag_dir, result


def test_committed_bags_are_small():
    for name, bag_dir in BAGS.items():
        size = sum(p.stat().st_size for p in bag_dir.rglob('*') if p.is_file())
        assert 0 < size < 2 * 1024 * 1024, f'{name}: {size} bytes'


def test_node_processed_every_recorded_cloud(replayed):
    """
    Every recorded cloud has its recorded answer (the sim ran in lockstep).

    Checked on every cloud, not just on those up to the last once-a-second /diagnostics.
    """
    name, bag_dir, result = replayed
    _, diag = _recorded(bag_dir)
    assert diag, f'{name}: no perception /diagnostics in the bag'
    assert diag['clouds_skipped'] == '0', diag
    assert unanswered_clouds(bag_dir) == [], f'{name}: clouds without an answer'


@pytest.mark.parametrize('name', sorted(BAGS))
def test_loop_timing_pairs_each_cloud_with_its_answer_and_command(name):
    """In a lockstep recording every cloud is answered, then commanded, in that order."""
    timing = loop_timing(BAGS[name])
    assert timing.lockstep and timing.clouds >= 20
    assert timing.unanswered == []
    assert len(timing.perception_ms) >= timing.clouds - 1       # the last answer may be cut
    assert len(timing.loop_ms) >= timing.clouds - 1           # the last command may be cut
    assert min(timing.perception_ms) > 0.0 and min(timing.loop_ms) > 0.0
    assert 5.0 < timing.rate_hz < 40.0                          # recorded at 20 Hz x rtf 1
    assert f'{timing.clouds} clouds at' in timing.summary()


def test_replay_reproduces_recorded_ellipses(replayed):
    name, bag_dir, result = replayed
    frames, _ = _recorded(bag_dir)
    assert len(frames) >= 20, f'{name}: only {len(frames)} recorded frames'
    by_stamp = {f.stamp: f for f in result.frames}
    worst = 0.0
    for stamp, recorded in frames:
        assert stamp in by_stamp, f'{name}: recorded frame at {stamp:.3f} s was not replayed'
        again = by_stamp[stamp].tracks
        assert len(again) == len(recorded), (
            f'{name} at {stamp:.3f} s: {len(recorded)} recorded, {len(again)} replayed '
            '(perception changed since recording? `make bags`)')
        a = np.array(sorted((t.cx, t.cy) for t in recorded))
        b = np.array(sorted((t.cx, t.cy) for t in again))
        worst = max(worst, float(np.max(np.linalg.norm(a - b, axis=1))))
    assert worst <= CENTRE_TOLERANCE_M, (
        f'{name}: centres differ by up to {worst:.3g} m. Perception code or config changed '
        'since the bag was recorded? Re-record with `make bags` (ellipsoid-nav bags '
        'regenerate) and commit bags/.')


def test_replay_output_bag_has_one_message_per_frame(replayed):
    _, _, result = replayed
    with open_bag(result.out_bag) as out:
        assert out.topics['/ellipses'].message_count == len(result.frames)
        assert out.topics['/ellipses/markers'].message_count == len(result.frames)


def test_every_point_is_covered(replayed):
    name, _, result = replayed
    assert min(f.coverage for f in result.frames) == 1.0, name


def test_map2_velocity_errors_within_bounds(replayed):
    name, _, result = replayed
    if name != 'map-2':
        pytest.skip('velocity bounds are checked on Map-2')
    rows = np.asarray(result.velocity_rows, dtype=float)
    assert rows.size, 'no velocity comparison: /sim/obstacle_states missing?'
    rows = rows[rows[:, 0] >= WARMUP_FRAMES]
    assert len(np.unique(rows[:, 0])) >= 20
    err_v, err_w = rows[:, 5], rows[:, 6]
    for frame in np.unique(rows[:, 0]):
        in_frame = rows[:, 0] == frame
        assert err_v[in_frame].mean() < V_BOUND, f'frame {frame:.0f}: {err_v[in_frame]}'
        assert err_w[in_frame].mean() < OMEGA_BOUND, f'frame {frame:.0f}: {err_w[in_frame]}'
    assert np.median(err_v) < V_BOUND and np.median(err_w) < OMEGA_BOUND
