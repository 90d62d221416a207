"""
``ellipsoid-nav bench tracking``: tracking against ground truth, ours vs the classic tracker.

Per method (ours with ``config/perception.yaml``, ours with ``config/perception_lidar.yaml``,
the classic DBSCAN + nearest-neighbour + alpha-beta tracker) and per source:

- sim lidar (360 beams, 1 cm range noise, 20 Hz and 5 Hz) on the five paper maps and seeded
  random scenarios; the lidar rides on one reference path per scenario (our MPC on map sensing,
  see ``tracking_sources``), so every method sees the same scans;
- the real bag ``neato_person_follower`` (cloud ``/projected_stable_scan`` and ``/scan``), with
  the person labelled by ``data/labels/neato_person_follower_person.csv`` (see its README):
  points within ``PERSON_RADIUS_M`` of the label are the person, points farther than
  ``STATIC_BEYOND_M`` are static structure, the ring between and frames without a label are
  unlabelled; the person's true velocity is the label's central difference.

Metrics: ``ellipsoid_tools.tracking_metrics``. The table goes to stdout and, between the markers
``<!-- bench tracking: begin -->`` / ``end``, into ``docs/results.md`` (``--out`` elsewhere;
``--quick`` writes to a scratch file unless ``--out`` is given), with a timeline PNG of the real
bag next to it.
"""
from __future__ import annotations

import argparse
import datetime
import multiprocessing
from pathlib import Path
import sys
import tempfile
import time
from typing import Any

from ellipsoid_perception.classic_tracker import ClassicTracker
from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_perception.pipeline import EllipsoidPerception
from ellipsoid_tools import report_sections, tracking_labels
from ellipsoid_tools.provenance import git_commit, machine_description
from ellipsoid_tools.tracking_metrics import evaluate, match_tracks, pool
from ellipsoid_tools.tracking_sources import (bag_frames_with_origin, drive_reference,
                                              lidar_sequence, NEATO_SCAN_TIME_OFFSET_S,
                                              Sequence, TruthFrame, TruthObject)
import numpy as np
from sim_world.generator import generate_scenario, LAYOUTS
from sim_world.scenario import load_scenario, PAPER_MAPS

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {'ours': ROOT / 'config' / 'perception.yaml',
           'ours-lidar': ROOT / 'config' / 'perception_lidar.yaml'}
METHODS = ('ours', 'ours-lidar', 'classic')
METHOD_LABELS = {'ours': 'ours, perception.yaml', 'ours-lidar': 'ours, perception_lidar.yaml',
                 'classic': 'classic (DBSCAN + NN + α-β)'}
RATES_HZ = (20.0, 5.0)
BAG = ROOT.parent / 'shared' / 'realdata' / 'neato_person_follower'
LABELS = ROOT / 'data' / 'labels' / 'neato_person_follower_person.csv'
REAL_SOURCES = {'cloud': '/projected_stable_scan', 'scan': '/scan'}
PERSON_RADIUS_M = 0.4
STATIC_BEYOND_M = 0.7
PERSON_ID, STATIC_ID = 1, 0
MARK_BEGIN, MARK_END = report_sections.TRACKING
SUITE_RECIPE = ('generate_scenario(seed, n_static=3 + seed % 3, n_moving=1 + (seed // 3) % 3, '
                'difficulty=0.5, layout=corridor if seed % 4 == 3 else arena)')


def suite_scenario(seed: int) -> Any:
    """Return the random scenario of ``seed`` (the recipe of the paper's random suite)."""
    layout = LAYOUTS[1] if seed % 4 == 3 else LAYOUTS[0]
    return generate_scenario(seed, n_static=3 + seed % 3, n_moving=1 + (seed // 3) % 3,
                             difficulty=0.5, layout=layout)


def method_label(method: str) -> str:
    """Return the report label of a method key or of a candidate config file path."""
    return METHOD_LABELS.get(method, f'ours, {Path(method).name} (candidate)')


def method_rank(method: str) -> int:
    """Return the row order of a method: the built-in methods first, candidates after."""
    return METHODS.index(method) if method in METHODS else len(METHODS)


def make_tracker(method: str) -> Any:
    """
    Return a fresh tracker with ``update(points, stamp) -> list[Track]``.

    ``method`` is a key of :data:`METHODS` or the path of a perception YAML (a candidate
    configuration, ``--config``), so a change is measured against the shipped ones in one run.
    """
    if method == 'classic':
        return ClassicTracker()
    return EllipsoidPerception(PerceptionConfig.from_yaml(CONFIGS.get(method, method)))


def run_method(method: str, sequence: Sequence) -> tuple[list, list[float]]:
    """Feed the sequence to a fresh tracker; return its tracks and wall time [ms] per frame."""
    tracker = make_tracker(method)
    # Where the beams came from (segmentation, the beams' evidence), as the node's front end
    # takes it from the pose it places the frame with.
    with_origin = getattr(tracker, 'wants_sensor_origin', False)
    outputs, ms = [], []
    for frame in sequence.frames:
        start = time.perf_counter()
        if with_origin and frame.origin is not None:   # as PerceptionFrontEnd.process does
            tracks = tracker.update(frame.points, frame.stamp, sensor_origin=frame.origin)
        else:
            tracks = tracker.update(frame.points, frame.stamp)
        outputs.append(list(tracks))
        ms.append((time.perf_counter() - start) * 1e3)
        background = getattr(tracker, 'run_background', None)
        if callable(background):        # as the node does, after the answer (not timed)
            background()
    return outputs, ms


def _slim(metrics: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in metrics.items() if k not in ('main_id_share', 'longest_run')}


def sim_task(task: tuple[str, int, tuple[str, ...]]) -> list[dict[str, Any]]:
    """Run the methods on one scenario at every rate; return one row per (rate, method)."""
    kind, seed, methods = task
    scenario = load_scenario(kind) if kind != 'random' else suite_scenario(seed)
    path, status = drive_reference(scenario, PerceptionConfig.from_yaml(CONFIGS['ours']))
    rows = []
    for rate in RATES_HZ:
        sequence = lidar_sequence(scenario, path, rate, seed=seed)
        for method in methods:
            outputs, ms = run_method(method, sequence)
            group = 'maps' if kind != 'random' else 'random'
            rows.append({'source': f'sim {group}, {rate:g} Hz', 'scenario': scenario.name,
                         'method': method, 'drive': status,
                         'metrics': _slim(evaluate(sequence, outputs, ms))})
    return rows


def real_sequence(source: str, labels: list) -> Sequence:
    """Build the labelled real-bag sequence of ``source`` ('cloud' or 'scan')."""
    frames = []
    offset = NEATO_SCAN_TIME_OFFSET_S if source == 'scan' else 0.0
    for stamp, points, robot, origin in bag_frames_with_origin(BAG, REAL_SOURCES[source],
                                                               scan_time_offset_s=offset):
        label = tracking_labels.label_at(labels, stamp)
        owner = np.full(len(points), -1, dtype=int)
        states = {}
        if label is not None:
            distance = np.linalg.norm(points - label, axis=1)
            owner[distance <= PERSON_RADIUS_M] = PERSON_ID
            owner[distance > STATIC_BEYOND_M] = STATIC_ID
            vx, vy = label_velocity(labels, stamp)
            states[PERSON_ID] = np.array([PERSON_ID, *label, 0.0, vx, vy, np.nan])
        frames.append(TruthFrame(stamp, points, owner, states, robot, origin))
    objects = {PERSON_ID: TruthObject(PERSON_ID, static=False),
               STATIC_ID: TruthObject(STATIC_ID, static=True, identity=False)}
    return Sequence(f'real {source}', frames, objects)


def label_velocity(labels: list, stamp: float, half_window_s: float = 0.4
                   ) -> tuple[float, float]:
    """Return the person's velocity [m/s] from the labels within ``half_window_s`` (LSQ fit)."""
    near = [(s, xy) for s, xy in labels if xy is not None and abs(s - stamp) <= half_window_s]
    if len(near) < 3 or near[-1][0] - near[0][0] < 0.3:
        return float('nan'), float('nan')
    t = np.array([s for s, _ in near]) - stamp
    xy = np.array([p for _, p in near])
    slope = np.polyfit(t, xy, 1)[0]
    return float(slope[0]), float(slope[1])


def real_task(source: str, methods: tuple[str, ...] = METHODS) -> list[dict[str, Any]]:
    """Run the methods on one real-bag source; keep the tracks for the timeline figure."""
    labels = tracking_labels.read_labels(LABELS)
    sequence = real_sequence(source, labels)
    rows = []
    for method in methods:
        outputs, ms = run_method(method, sequence)
        metrics = evaluate(sequence, outputs, ms)
        rows.append({'source': f'real bag, {source}', 'scenario': 'neato_person_follower',
                     'method': method, 'drive': 'bag', 'metrics': metrics,
                     'timeline': timeline_rows(sequence, outputs),
                     'person_speed': person_speed_rows(sequence)})
    return rows


def timeline_rows(sequence: Sequence, outputs: list) -> list[tuple[float, int, float, int]]:
    """Return ``(t [s], track id, speed [m/s], matched object or -1/-2)`` per track-frame."""
    t0 = sequence.frames[0].stamp
    rows = []
    for frame, tracks in zip(sequence.frames, outputs):
        matched, _ = match_tracks(tracks, frame.points, frame.owner)
        for track, obj in zip(tracks, matched):
            rows.append((frame.stamp - t0, track.id, float(np.hypot(track.vx, track.vy)),
                         -2 if obj is None else obj))
    return rows


def person_speed_rows(sequence: Sequence) -> list[tuple[float, float]]:
    """Return ``(t [s], labelled person speed [m/s])`` per frame (nan without a label)."""
    t0 = sequence.frames[0].stamp
    return [(f.stamp - t0, float(np.hypot(*f.states[PERSON_ID][4:6]))
             if PERSON_ID in f.states else float('nan')) for f in sequence.frames]


# ------------------------------------------------------------------------------- report

def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Pool the per-scenario rows into one row per (source, method), in a stable order."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        groups.setdefault((row['source'], row['method']), []).append(row)
    table = []
    for (source, method), members in sorted(groups.items(), key=_order):
        pooled = pool([m['metrics'] for m in members])
        drives = [m['drive'] for m in members]
        table.append({'source': source, 'method': method, **pooled,
                      'reached': drives.count('reached'), 'scenarios': len(members)})
    return table


def _order(item: tuple[tuple[str, str], list]) -> tuple[int, float, int]:
    source, method = item[0]
    kind = 0 if 'maps' in source else 1 if 'random' in source else 2
    rate = -float(source.split(', ')[1].split()[0]) if kind < 2 else 0.0
    return kind, rate if kind < 2 else float(source.endswith('scan')), method_rank(method)


def _f(value: float, digits: int = 2) -> str:
    return '–' if value is None or not np.isfinite(value) else f'{value:.{digits}f}'


TABLE_HEADER = ('| source | method | ids / part | switches / part / 100 fr | IDF1 | v RMSE '
                '[m/s] | ω RMSE [rad/s] | static speed median / p90 [m/s] | static "moving" '
                'share | false tracks / fr | extra tracks / fr | coverage | ms / fr median / '
                'p95 |')


def format_table(table: list[dict[str, Any]]) -> str:
    """Return the main Markdown table."""
    lines = [TABLE_HEADER, '|' + '---|' * 13]
    for r in table:
        lines.append(
            f"| {r['source']} | {method_label(r['method'])} | {_f(r['ids_per_part'])} | "
            f"{_f(r['switches_per_part_100f'])} | {_f(r['idf1'])} | {_f(r['v_rmse'])} | "
            f"{_f(r['omega_rmse'])} | {_f(r['static_median'])} / {_f(r['static_p90'])} | "
            f"{_f(100 * r['static_moving_share'], 0)} % | {_f(r['false_per_frame'])} | "
            f"{_f(r['extra_per_frame'])} | "
            f"{_f(100 * r['coverage'], 1)} % | {_f(r['ms_median'], 1)} / {_f(r['ms_p95'], 1)} |")
    return '\n'.join(lines)


def format_person_table(rows: list[dict[str, Any]]) -> str:
    """Return the real-bag person table (ids, main-id share, longest run, moving statics)."""
    lines = ['| source | method | person: ids | frames seen | under its main id | longest run '
             'with one id [frames] | static tracks "moving" per frame |', '|' + '---|' * 7]
    for row in rows:
        m = row['metrics']
        seen = m['seen_frames'].get(PERSON_ID, 0)
        lines.append(
            f"| {row['source']} | {method_label(row['method'])} | {m['counts']['distinct']} | "
            f"{seen} | {_f(100 * m['main_id_share'].get(PERSON_ID, 0.0), 0)} % | "
            f"{m['longest_run'].get(PERSON_ID, 0)} | {_f(m['static_moving_per_frame'])} |")
    return '\n'.join(lines)


def section(command: str, table: list[dict], real_rows: list[dict], png: Path | None,
            options: argparse.Namespace, wall_s: float, commit: str) -> str:
    """Return the Markdown section of the report (without the markers); ``commit`` as run."""
    maps = ', '.join(options.maps) if options.maps else 'none'
    drives = {r['source'].split(',')[0]: f"{r['reached']} of {r['scenarios']}" for r in table
              if r['source'].startswith('sim')}
    parts = [
        '## Tracking benchmark (ground truth): ours vs the classic tracker', '',
        f'`{command}` — commit {commit}, {machine_description()}, '
        f'{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, '
        f'{wall_s / 60:.1f} min.', '',
        f'Sim: lidar 360 beams, range noise 0.01 m, at 20 and 5 Hz, on {maps} and '
        f'{options.random} random scenarios (`{SUITE_RECIPE}`, seeds 0..{options.random - 1}). '
        'The lidar rides on one path per scenario, driven once by our MPC on map sensing '
        '(every obstacle point, config/perception.yaml, IPOPT CPU cap 1 s so that the path '
        'does not depend on the machine load), so all methods see the same scans; '
        'reference drives that reached the goal: '
        + ', '.join(f'{k} {v}' for k, v in drives.items()) + ' (a drive that ends early '
        'ends its sequence). '
        'Real bag: `neato_person_follower`, person labels `data/labels/'
        'neato_person_follower_person.csv` (see its README), person = points within '
        f'{PERSON_RADIUS_M} m of the label, static structure = points farther than '
        f'{STATIC_BEYOND_M} m, true person velocity = LSQ slope of the labels over ±0.4 s.', '',
        'Definitions (ellipsoid_tools/tracking_metrics.py): a track belongs, per frame, to the '
        'object owning most labelled points inside its ellipse, and is false with no point '
        'inside; *extra tracks* are tracks on an object beyond its part count (a wall cut '
        'into pieces). An object with k ellipse parts (plus, L: 2) counts as k truth units; '
        '*ids / part* = distinct ids it ever got / parts (1 ideal); *switches* = new ids after '
        'its first seen frame beyond the k it is owed (a part first seen later starts its own '
        'track: no switch); IDF1 with ids assigned one-to-one to parts. Velocity and static '
        'speeds use tracks aged ≥ 5 frames; v against the rigid velocity at the ellipse centre; '
        '"moving" = faster than 0.3 m/s. Coverage = share of the frame\'s points inside some '
        'ellipse. ms = wall time of `update` on this machine (shared, other jobs running; the '
        'VB-GMM background step runs after it, untimed, as in the node). The timeline figure '
        '(real bag): each dot is one track in one frame, at its id (top) and its speed '
        '(bottom), coloured by what it covers; the green line is the labelled person speed.',
        '',
        format_table(table), '']
    if real_rows:
        parts += ['Real bag, the person:', '', format_person_table(real_rows), '']
    if png is not None:
        parts += [f'![track ids and speeds over time, real bag]({png.name})', '']
    return '\n'.join(parts)


def plot_timeline(real_rows: list[dict[str, Any]], path: Path) -> None:
    """
    Save track ids and speeds over time per method (rows) and source (columns), the real bag.

    Each dot is one track in one frame, coloured by what it covers (the person label CSV):
    one person under one id is one red horizontal line in an id panel; static structure
    should lie flat near 0 in a speed panel, under the dashed "moving" threshold. One legend
    for all panels, at the top.
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib.lines import Line2D
    import matplotlib.pyplot as plt

    from ellipsoid_tools.tracking_metrics import MOVING_MPS
    sources = sorted({r['source'] for r in real_rows})
    methods = sorted({r['method'] for r in real_rows}, key=method_rank)
    speed_cut = 2.5     # [m/s] top of the speed panels (faster dots drawn at the top)
    fig, axes = plt.subplots(2 * len(methods), len(sources),
                             figsize=(7 * len(sources), 2.6 * 2 * len(methods) + 1.6),
                             sharex=True, squeeze=False)
    styles = {PERSON_ID: ('tab:red', 'covers the person'),
              STATIC_ID: ('tab:blue', 'covers static structure'),
              -1: ('k', 'false track (no point inside)'),
              -2: ('0.7', 'covers unlabelled points only')}
    for row in real_rows:
        col = sources.index(row['source'])
        base = 2 * methods.index(row['method'])
        data = np.array(row['timeline']).reshape(-1, 4)
        ax_id, ax_v = axes[base, col], axes[base + 1, col]
        for obj, (color, _) in styles.items():
            sel = data[:, 3] == obj
            ax_id.scatter(data[sel, 0], data[sel, 1], s=6, color=color)
            ax_v.scatter(data[sel, 0], np.minimum(data[sel, 2], speed_cut), s=6, color=color)
        truth = np.array(row['person_speed']).reshape(-1, 2)
        ax_v.plot(truth[:, 0], truth[:, 1], color='tab:green', lw=1.2)
        ax_v.axhline(MOVING_MPS, color='k', ls='--', lw=0.8)
        ax_id.set_title(f"{row['source']}: {method_label(row['method'])}", fontsize=10)
        ax_id.set_ylabel('track id')
        ax_v.set(ylabel='speed |v| [m/s]', ylim=(0, speed_cut * 1.02))
        ax_id.grid(True, linewidth=0.3)
        ax_v.grid(True, linewidth=0.3)
    for col in range(len(sources)):
        axes[-1, col].set_xlabel('time since the first frame [s]')
    handles = [Line2D([], [], marker='o', linestyle='none', color=color, label=name)
               for color, name in styles.values()]
    handles += [Line2D([], [], color='tab:green', label='person speed from the labels'),
                Line2D([], [], color='k', ls='--', label=f'{MOVING_MPS:g} m/s: "moving"')]
    fig.suptitle('Real bag neato_person_follower, odom frame: each dot = one track in one frame, '
                 f'at its id and its speed (cut at {speed_cut:g} m/s); colour = what it covers',
                 fontsize=11)
    top = 1.0 - 1.0 / fig.get_figheight()          # [figure fraction] under the title
    fig.legend(handles=handles, loc='upper center', ncol=3, fontsize=9, frameon=False,
               bbox_to_anchor=(0.5, top + 0.35 / fig.get_figheight()))
    fig.tight_layout(rect=(0.0, 0.0, 1.0, top - 0.3 / fig.get_figheight()))
    fig.savefig(path, dpi=80)
    plt.close(fig)


# ---------------------------------------------------------------------------------- CLI

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options (``--quick``: map-1, 1 random scenario, the real bag)."""
    parser.add_argument('--quick', action='store_true',
                        help='map-1 and 1 random scenario; report to a scratch file')
    parser.add_argument('--random', type=int, default=None,
                        help='random scenarios (default 30, --quick 1)')
    parser.add_argument('--maps', nargs='*', default=None,
                        help='paper maps (default all five, --quick map-1; --maps with no '
                        'name: no maps)')
    parser.add_argument('--no-real', action='store_true', help='skip the real bag')
    parser.add_argument('--methods', nargs='*', choices=METHODS, default=None,
                        help=f'built-in methods to run (default all: {", ".join(METHODS)})')
    parser.add_argument('--config', nargs='*', default=[], metavar='YAML',
                        help='also run ours with these perception YAML files (candidates, '
                             'one row each, measured in the same run as the shipped ones)')
    parser.add_argument('--jobs', type=int, default=1, help='worker processes')
    parser.add_argument('--out', default='', help='Markdown file to write the section into '
                                                  '(default docs/results.md)')


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Parse the command line and fill the defaults that depend on ``--quick``."""
    parser = argparse.ArgumentParser(prog='ellipsoid-nav bench tracking',
                                     description='tracking vs ground truth: ours vs classic')
    add_arguments(parser)
    return _defaults(parser.parse_args(argv))


def _defaults(args: argparse.Namespace) -> argparse.Namespace:
    if args.random is None:
        args.random = 1 if args.quick else 30
    if args.maps is None:
        args.maps = ['map-1'] if args.quick else list(PAPER_MAPS)
    return args


def _run_task(task: tuple[str, Any]) -> list[dict[str, Any]]:
    kind, value, methods = task
    return real_task(value, methods) if kind == 'real' else sim_task((*value, methods))


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark from a command line (``python -m ellipsoid_tools.tracking_bench``)."""
    args = parse_args(argv)
    return run(args, argv if argv is not None else sys.argv[1:])


def run(args: argparse.Namespace, argv: list[str] | None = None) -> int:
    """Run the benchmark, print the tables, write the report section and the timeline PNG."""
    args = _defaults(args)
    if argv is None:
        argv = sys.argv[sys.argv.index('tracking') + 1:] if 'tracking' in sys.argv else []
    started = time.perf_counter()
    commit = git_commit()   # before the run writes its own PNG into the tree
    methods = tuple(args.methods if args.methods is not None else METHODS)
    methods += tuple(str(Path(c).resolve()) for c in args.config)
    tasks: list[tuple[str, Any, tuple[str, ...]]] = [
        ('real', s, methods) for s in REAL_SOURCES if not args.no_real and BAG.is_dir()]
    tasks += [('sim', (name, 0), methods) for name in args.maps]
    tasks += [('sim', ('random', seed), methods) for seed in range(args.random)]
    rows: list[dict[str, Any]] = []
    if args.jobs > 1:
        with multiprocessing.get_context('fork').Pool(args.jobs) as workers:
            for done, result in enumerate(workers.imap_unordered(_run_task, tasks), 1):
                rows += result
                print(f'[{done}/{len(tasks)}] {result[0]["scenario"]}', file=sys.stderr)
    else:
        for done, task in enumerate(tasks, 1):
            rows += _run_task(task)
            print(f'[{done}/{len(tasks)}] {rows[-1]["scenario"]}', file=sys.stderr)
    table = aggregate(rows)
    real_rows = sorted([r for r in rows if 'timeline' in r],
                       key=lambda r: (r['source'], method_rank(r['method'])))
    out = Path(args.out) if args.out else (
        Path(tempfile.gettempdir()) / 'bench_tracking_quick.md' if args.quick
        else ROOT / 'docs' / 'results.md')
    png = out.with_name(f'{out.stem}_tracking_timeline.png') if real_rows else None
    if png is not None:
        plot_timeline(real_rows, png)
    command = 'ellipsoid-nav bench tracking ' + ' '.join(argv)
    text = section(command.strip(), table, real_rows, png, args,
                   time.perf_counter() - started, commit)
    report_sections.write_section(out, report_sections.TRACKING, text)
    print(format_table(table))
    if real_rows:
        print(format_person_table(real_rows))
    print(f'report: {out}' + (f', timeline: {png}' if png else ''))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
