"""
Profile the lidar perception per stage on recorded frames (issue 16: <= 10 ms per frame).

``python -m ellipsoid_tools.perception_profile --maps map-2 map-5 --random 3 --rate 20 5``
records the sim lidar frames once (``tracking_sources.lidar_sequence`` on the reference path
``bench tracking`` drives, cached in ``--cache``, since the MPC drive costs minutes), optionally
the real bag (``--bag scan cloud``), and replays them through
:class:`ellipsoid_perception.frontend.PerceptionFrontEnd` with ``config/perception_lidar.yaml``:

- the median / p95 of the time per frame of the front end's ``process`` (the core's
  ``update`` and the front end's few checks; ``--clock cpu``, the default, counts this
  process's CPU time, ``wall`` what ``bench tracking`` times), per sequence and pooled per
  ``bench tracking`` row ('sim maps, 20 Hz', ...), and a per-stage table (each
  stage's function wrapped with a timer: segmentation, clustering, fitting, free-space
  splits, refinement, beams' evidence, tracking and its parts);
- with ``--profile``, a second replay under cProfile: the top functions by tottime and cumtime;
- with ``--save-tracks PATH`` the tracks of every frame (pickled rows), and with
  ``--compare PATH`` the largest difference to such a file (another checkout's tracks: the
  check that a speed-up leaves the outputs as they were).

Timings on a shared machine are noisy: compare two versions only within one run, alternating.
"""
from __future__ import annotations

import argparse
import contextlib
import cProfile
import functools
import io
from pathlib import Path
import pickle
import pstats
import sys
import time
from typing import Any, Callable, Iterator

from ellipsoid_common.track import TRACK_FIELDS
from ellipsoid_perception import pipeline
from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_perception.frontend import PerceptionFrontEnd
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
LIDAR_CONFIG = ROOT / 'config' / 'perception_lidar.yaml'
DEFAULT_CACHE = Path('/tmp/perception_profile')

# stage name -> (module or class path, attribute): the functions timed per frame. Nested ones
# (the tracker's parts) are reported beside their parent, not subtracted from it.
STAGES: tuple[tuple[str, str, str], ...] = (
    ('segmentation: segment_labels', 'ellipsoid_perception.pipeline', 'segment_labels'),
    ('segmentation: track groups', 'ellipsoid_perception.pipeline', 'track_groups_and_tips'),
    ('segmentation: stray tips', 'ellipsoid_perception.pipeline', 'stray_tips'),
    ('segmentation: single segments', 'ellipsoid_perception.pipeline', 'single_segments'),
    ('clustering (VB-GMM)', 'ellipsoid_perception.pipeline:EllipsoidPerception', '_cluster'),
    ('fitting (Khachiyan)', 'ellipsoid_perception.pipeline', 'mvee_many'),
    ('free space: beams', 'ellipsoid_perception.free_space:Beams', 'from_returns'),
    ('free space: splits', 'ellipsoid_perception.pipeline', 'split_bridging'),
    ('refinement (merges)', 'ellipsoid_perception.pipeline:EllipsoidPerception', '_refine'),
    ('evidence: observe', 'ellipsoid_perception.occupancy:StaticEvidence', 'observe'),
    ('evidence: apply', 'ellipsoid_perception.occupancy:StaticEvidence', 'apply'),
    ('tracking (all)', 'ellipsoid_perception.tracking:Tracker', 'update'),
    ('  tracking: predicted ellipses', 'ellipsoid_perception.tracking:Tracker',
     'predicted_ellipses'),
    ('  tracking: match', 'ellipsoid_perception.tracking:Tracker', '_match'),
    ('  tracking: correct (registration + Kalman)', 'ellipsoid_perception.tracking:Tracker',
     '_correct_all'),
    ('  tracking: output', 'ellipsoid_perception.tracking:Tracker', '_output'),
)


# ------------------------------------------------------------------------------ frames

def record(name: str, rate_hz: float, cache: Path) -> Any:
    """Return the ``Sequence`` of sim scenario ``name`` ('map-2', 'random-1') at ``rate_hz``."""
    path = cache / f'{name}@{rate_hz:g}Hz.pkl'
    if path.exists():
        with open(path, 'rb') as stream:
            return pickle.load(stream)
    from ellipsoid_tools import tracking_bench
    from ellipsoid_tools.tracking_sources import drive_reference, lidar_sequence
    from sim_world.scenario import load_scenario
    kind, _, seed_text = name.partition('random-')
    seed = int(seed_text) if not kind else 0
    scenario = load_scenario(name) if kind else tracking_bench.suite_scenario(seed)
    reference = cache / f'{name}.path.npy'
    if reference.exists():
        route = np.load(reference)
    else:
        route, _ = drive_reference(scenario,
                                   PerceptionConfig.from_yaml(tracking_bench.CONFIGS['ours']))
        np.save(reference, route)
    sequence = lidar_sequence(scenario, route, rate_hz, seed=seed)
    with open(path, 'wb') as stream:
        pickle.dump(sequence, stream)
    return sequence


def record_bag(source: str, cache: Path) -> Any:
    """Return the real bag's sequence of ``source`` ('scan' or 'cloud'), cached."""
    path = cache / f'bag-{source}.pkl'
    if path.exists():
        with open(path, 'rb') as stream:
            return pickle.load(stream)
    from ellipsoid_tools import tracking_bench, tracking_labels
    sequence = tracking_bench.real_sequence(
        source, tracking_labels.read_labels(tracking_bench.LABELS))
    with open(path, 'wb') as stream:
        pickle.dump(sequence, stream)
    return sequence


def frames_of(sequence: Any) -> list[tuple[float, np.ndarray, np.ndarray | None]]:
    """Return ``(stamp, points, sensor origin)`` per frame of a recorded sequence."""
    return [(float(f.stamp), np.asarray(f.points, dtype=float), f.origin)
            for f in sequence.frames]


# ------------------------------------------------------------------------------ timing

CLOCKS = {'wall': time.perf_counter, 'cpu': time.process_time}


class StageTimer:
    """
    Time [ms] per stage per frame, by wrapping each stage's function.

    :param clock: 'wall' or 'cpu' (this process's CPU time: on a machine shared with other
        jobs, waiting for a core is not counted, so two versions compare more fairly).
    """

    def __init__(self, clock: str = 'wall') -> None:
        self.clock = CLOCKS[clock]
        self.frame: dict[str, float] = {}
        self.rows: list[dict[str, float]] = []

    def wrap(self, label: str, function: Callable) -> Callable:
        """Return ``function`` timed into the current frame's ``label``."""
        @functools.wraps(function)
        def timed(*args: Any, **kwargs: Any) -> Any:
            start = self.clock()
            try:
                return function(*args, **kwargs)
            finally:
                elapsed = (self.clock() - start) * 1e3
                self.frame[label] = self.frame.get(label, 0.0) + elapsed
        return timed

    def next_frame(self, total_ms: float) -> None:
        """Close the current frame with its total."""
        self.frame['total (process)'] = total_ms
        self.rows.append(self.frame)
        self.frame = {}


@contextlib.contextmanager
def stages_timed(timer: StageTimer) -> Iterator[None]:
    """Wrap every function of :data:`STAGES` with ``timer`` while the context is open."""
    import importlib
    undo = []
    for label, where, attribute in STAGES:
        module_name, _, class_name = where.partition(':')
        owner = importlib.import_module(module_name)
        owner = getattr(owner, class_name) if class_name else owner
        original = owner.__dict__[attribute] if class_name else getattr(owner, attribute)
        if isinstance(original, classmethod):
            wrapped: Any = classmethod(timer.wrap(label, original.__func__))
        else:
            wrapped = timer.wrap(label, original)
        setattr(owner, attribute, wrapped)
        undo.append((owner, attribute, original))
    try:
        yield
    finally:
        for owner, attribute, original in reversed(undo):
            setattr(owner, attribute, original)


def replay(frames: list, config: PerceptionConfig, timer: StageTimer | None = None
           ) -> tuple[list[list[tuple]], list[float]]:
    """
    Run ``frames`` through a fresh front end and core; return track rows and ms per frame.

    Points are in the fixed frame ('odom') and the sensor origin is given, as ``bench
    tracking`` feeds the core; the background restart step runs after each frame (not timed).
    ``timer`` (stages wrapped by :func:`stages_timed`) closes a frame after each with the
    time of ``process`` on its clock; the returned times are the core's ``compute_ms``
    (wall, as ``bench tracking``) without a timer, else the timer's.
    """
    front = PerceptionFrontEnd(pipeline.EllipsoidPerception(config), fixed_frame='odom')
    rows, ms = [], []
    for stamp, points, origin in frames:
        start = timer.clock() if timer is not None else 0.0
        result = front.process(stamp, 'odom', points, sensor_origin=origin)
        elapsed = (timer.clock() - start) * 1e3 if timer is not None else 0.0
        if not hasattr(result, 'tracks'):
            raise RuntimeError(f'frame {stamp} rejected: {result}')
        rows.append([tuple(float(getattr(t, n)) for n in TRACK_FIELDS) for t in result.tracks])
        ms.append(result.compute_ms if timer is None else elapsed)
        if timer is not None:
            timer.next_frame(elapsed)
    return rows, ms


def stage_table(rows: list[dict[str, float]]) -> str:
    """Return the markdown table of each stage's median / mean / p95 [ms per frame]."""
    labels = [label for label, _, _ in STAGES] + ['total (process)']
    lines = ['| stage | median ms | mean ms | p95 ms |', '| --- | ---: | ---: | ---: |']
    for label in labels:
        values = np.array([row.get(label, 0.0) for row in rows])
        lines.append(f'| {label} | {np.median(values):.3f} | {values.mean():.3f} | '
                     f'{np.percentile(values, 95):.3f} |')
    return '\n'.join(lines)


def profile_text(frames_by_name: dict[str, list], config: PerceptionConfig, top: int) -> str:
    """Return cProfile's top functions by tottime and by cumtime over one replay of all."""
    profiler = cProfile.Profile()
    profiler.enable()
    for frames in frames_by_name.values():
        replay(frames, config)
    profiler.disable()
    text = io.StringIO()
    for key in ('tottime', 'cumtime'):
        pstats.Stats(profiler, stream=text).sort_stats(key).print_stats(top)
    return text.getvalue()


# ------------------------------------------------------------------------------ outputs

def bench_row(name: str) -> str:
    """Return the ``bench tracking`` row a sequence name falls in ('sim maps, 20 Hz', ...)."""
    if name.startswith('bag-'):
        return f'real bag, {name[4:]}'
    scenario, _, rate = name.partition('@')
    group = 'random' if scenario.startswith('random-') else 'maps'
    return f'sim {group}, {rate[:-2]} Hz'


def row_table(ms_by_name: dict[str, list[float]]) -> str:
    """Return the markdown table of median / p95 [ms per frame] pooled per bench row."""
    pooled: dict[str, list[float]] = {}
    for name, ms in ms_by_name.items():
        pooled.setdefault(bench_row(name), []).extend(ms)
    lines = ['| row | frames | median ms | p95 ms |', '| --- | ---: | ---: | ---: |']
    for row, ms in pooled.items():
        lines.append(f'| {row} | {len(ms)} | {np.median(ms):.2f} | '
                     f'{np.percentile(ms, 95):.2f} |')
    return '\n'.join(lines)


def largest_difference(ours: dict[str, list], theirs: dict[str, list]) -> tuple[float, str]:
    """Return the largest |difference| between two runs' track rows and where (inf: shapes)."""
    worst, where = 0.0, ''
    for name, frames in ours.items():
        other = theirs.get(name)
        if other is None or len(other) != len(frames):
            return float('inf'), f'{name}: frame count'
        for k, (mine, its) in enumerate(zip(frames, other)):
            if len(mine) != len(its):
                return float('inf'), f'{name} frame {k}: {len(mine)} vs {len(its)} tracks'
            if mine:
                gap = float(np.max(np.abs(np.array(mine) - np.array(its))))
                if gap > worst:
                    worst, where = gap, f'{name} frame {k}'
    return worst, where


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Parse the command line."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--maps', nargs='*', default=['map-2', 'map-5'])
    parser.add_argument('--random', type=int, default=3, help='random seeds 0..N-1')
    parser.add_argument('--rate', nargs='*', type=float, default=[20.0, 5.0])
    parser.add_argument('--bag', nargs='*', default=[], choices=['scan', 'cloud'])
    parser.add_argument('--config', default=str(LIDAR_CONFIG))
    parser.add_argument('--cache', default=str(DEFAULT_CACHE))
    parser.add_argument('--profile', action='store_true', help='also the cProfile tables')
    parser.add_argument('--top', type=int, default=30)
    parser.add_argument('--clock', default='cpu', choices=sorted(CLOCKS),
                        help='what the tables time (cpu: this process, fairer when shared)')
    parser.add_argument('--save-tracks', default='')
    parser.add_argument('--compare', default='')
    return parser.parse_args(argv)


def load_frames(args: argparse.Namespace) -> dict[str, list]:
    """Return every requested sequence's frames by name (recording what is not cached)."""
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    names = list(args.maps) + [f'random-{seed}' for seed in range(args.random)]
    frames = {f'{name}@{rate:g}Hz': frames_of(record(name, rate, cache))
              for name in names for rate in args.rate}
    frames.update({f'bag-{source}': frames_of(record_bag(source, cache))
                   for source in args.bag})
    return frames


def main(argv: list[str] | None = None) -> int:
    """Record (once), replay, print the tables; save or compare the tracks."""
    args = parse_args(argv)
    config = PerceptionConfig.from_yaml(args.config)
    frames_by_name = load_frames(args)
    timer = StageTimer(args.clock)
    tracks, totals, ms_by_name = {}, [], {}
    with stages_timed(timer):
        for name, frames in frames_by_name.items():
            rows, ms = replay(frames, config, timer)
            tracks[name], ms_by_name[name] = rows, ms
            totals.extend(ms)
            print(f'{name}: {len(frames)} frames, median {np.median(ms):.2f} ms, '
                  f'p95 {np.percentile(ms, 95):.2f} ms')
    print(f'\nall {len(totals)} frames: median {np.median(totals):.2f} ms, '
          f'p95 {np.percentile(totals, 95):.2f} ms ({args.clock} time, stage timers on)\n')
    print(row_table(ms_by_name) + '\n')
    print(stage_table(timer.rows))
    if args.profile:
        print('\n' + profile_text(frames_by_name, config, args.top))
    if args.save_tracks:
        with open(args.save_tracks, 'wb') as stream:
            pickle.dump(tracks, stream)
    if args.compare:
        with open(args.compare, 'rb') as stream:
            worst, where = largest_difference(tracks, pickle.load(stream))
        print(f'\nlargest track difference vs {args.compare}: {worst:.3g} ({where or "-"})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
