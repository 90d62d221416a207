"""
``ellipsoid-nav bench speed`` (issue 7): reference vs default perception, side by side.

Both configurations see exactly the same frames, in one process, interleaved frame by frame (the
order alternates so neither always runs on a warm cache). The frames are those of a closed-loop
run of the default pipeline on each map, so they are the clouds the demo really meets.

Printed (and returned as Markdown): per map the median [ms] of each stage (clustering, MVEE,
refinement, tracking) and the total, the speed-up, coverage, total ellipse area of default over
reference, ellipse counts; the growth of the default's cost with the cloud size (Map-5's shapes
resampled at 250 … 20k points); MPC solve times (N = 20, 12 ellipses) in the Map-5 closed loop.
"""
from __future__ import annotations

import argparse
import copy
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
import time
from typing import Any

from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_perception.pipeline import EllipsoidPerception
from ellipsoid_tools.closed_loop import _initial_observation, coverage_and_area, run_episode
from ellipsoid_tools.paper_tasks import (BENCH_MAX_CPU_TIME_S, bench_planner_config,
                                         PROFILE_LABELS, PROFILES)
from ellipsoid_tools.provenance import machine_description
import numpy as np
from sim_world.config import SimConfig
from sim_world.geometry import polygon_area
from sim_world.scenario import load_scenario
from sim_world.world import SimWorld

STAGES: tuple[str, ...] = ('clustering', 'mvee', 'refinement', 'tracking', 'total')
DEFAULT_MAPS: tuple[str, ...] = ('map-1', 'map-5')
DEFAULT_SIZES: tuple[int, ...] = (250, 1000, 5000, 20000)
# planner profiles whose MPC solves the speed report times: the default and the one before it
MPC_PROFILES: tuple[str, ...] = ('default', 'table1')
# The planner profile that drives the closed loops whose clouds the perception comparison
# replays: Table I + guide (the default before issue 13), kept so each map gives the same
# n_frames clouds as in the earlier runs. The fast default reaches Map-1 in 1.34-1.49 s
# (measured: deterministic / CPU-capped), 27-30 frames, so 30 frames could come out short.
FRAMES_PROFILE = 'table1'


@dataclass
class FrameSequence:
    """Clouds and their stamps, replayed identically into every configuration."""

    name: str
    stamps: list[float]
    clouds: list[np.ndarray]
    true_area: list[float] = field(default_factory=list)   # [m^2] per frame


@dataclass
class ConfigRun:
    """What one perception configuration produced on a frame sequence."""

    label: str
    stage_ms: dict[str, list[float]] = field(default_factory=dict)
    counts: list[int] = field(default_factory=list)
    coverage: list[float] = field(default_factory=list)
    area: list[float] = field(default_factory=list)         # total ellipse area [m^2]

    def median(self, stage: str) -> float:
        """Median [ms] of a stage over the frames (nan if the stage was not reported)."""
        values = np.asarray(self.stage_ms.get(stage, []), dtype=float)
        values = values[np.isfinite(values)]
        return float(np.median(values)) if values.size else float('nan')


def stage_times(stats: dict[str, Any], wall_ms: float) -> dict[str, float]:
    """Return the per-stage [ms] of one ``last_stats`` dict (``x`` or ``x_ms`` keys)."""
    out = {}
    for stage in STAGES:
        for key in (stage, f'{stage}_ms'):
            if isinstance(stats.get(key), (int, float)):
                out[stage] = float(stats[key])
                break
    out.setdefault('total', wall_ms)
    return out


def record_closed_loop_frames(map_name: str, n_frames: int) -> tuple[FrameSequence, Any]:
    """
    Run the closed loop of :data:`FRAMES_PROFILE` on a map; keep its first ``n_frames`` clouds.

    :returns: the frames and the episode result (whose MPC times the MPC table uses).
    """
    result = run_episode(map_name, planner_config=bench_planner_config(FRAMES_PROFILE),
                         record_every=1, max_frames=n_frames)
    frames = FrameSequence(map_name, [s.t for s in result.snapshots],
                           [s.points for s in result.snapshots])
    frames.true_area = [_true_area(map_name)] * len(frames.clouds)
    return frames, result


def _true_area(scenario: Any) -> float:
    if isinstance(scenario, str):
        scenario = load_scenario(scenario)
    world = SimWorld(scenario, SimConfig())
    return float(sum(polygon_area(np.asarray(p)) for p in _plain_polygons(world.polygons(0.0))))


def _plain_polygons(raw: Any) -> list[np.ndarray]:
    if isinstance(raw, dict):
        raw = list(raw.values())
    return [np.asarray(item[1] if isinstance(item, tuple) else item, dtype=float)
            for item in raw]


def run_interleaved(frames: FrameSequence, configs: dict[str, Any]) -> dict[str, ConfigRun]:
    """Feed every frame to every configuration in turn; alternate the order per frame."""
    pipelines = {label: EllipsoidPerception(cfg) for label, cfg in configs.items()}
    runs = {label: ConfigRun(label) for label in configs}
    labels = list(configs)
    for index, (stamp, cloud) in enumerate(zip(frames.stamps, frames.clouds)):
        order = labels if index % 2 == 0 else labels[::-1]
        for label in order:
            start = time.perf_counter()
            tracks = pipelines[label].update(cloud, stamp)
            wall_ms = (time.perf_counter() - start) * 1e3
            times = stage_times(dict(pipelines[label].last_stats or {}), wall_ms)
            run = runs[label]
            for stage, value in times.items():
                run.stage_ms.setdefault(stage, []).append(value)
            cov, _ = coverage_and_area(tracks, cloud, 0.0)
            run.counts.append(len(tracks))
            run.coverage.append(cov)
            run.area.append(float(sum(np.pi * t.r1 * t.r2 for t in tracks)))
    return runs


def comparison_table(frames: FrameSequence, runs: dict[str, ConfigRun]) -> str:
    """Return the Markdown table of one map: stages, total, speed-up, quality."""
    ref, fast = runs['reference'], runs['default']
    n_points = int(np.median([len(c) for c in frames.clouds])) if frames.clouds else 0
    lines = [f'**{frames.name}** — {len(frames.clouds)} frames, {n_points} points per frame '
             '(median ms per frame)', '',
             '| stage | reference ms | default ms | speed-up |', '|---|---|---|---|']
    for stage in STAGES:
        r, d = ref.median(stage), fast.median(stage)
        ratio = r / d if d > 0 else float('nan')
        name = f'**{stage}**' if stage == 'total' else stage
        lines.append(f'| {name} | {r:.2f} | {d:.2f} | {ratio:.1f}× |')
    area_ratio = np.asarray(fast.area) / np.maximum(np.asarray(ref.area), 1e-12)
    true_area = np.asarray(frames.true_area[:len(fast.area)], dtype=float)
    lines += ['', '| quality | reference | default |', '|---|---|---|',
              f'| coverage (min over frames) | {min(ref.coverage):.4f} | '
              f'{min(fast.coverage):.4f} |',
              f'| ellipses (median [min–max]) | {_count_text(ref.counts)} | '
              f'{_count_text(fast.counts)} |',
              f'| total ellipse area / true area (median) | '
              f'{_ratio_text(ref.area, true_area)} | {_ratio_text(fast.area, true_area)} |',
              f'| default area / reference area (median [max]) | 1 | '
              f'{np.median(area_ratio):.3f} [{np.max(area_ratio):.3f}] |']
    return '\n'.join(lines)


def _count_text(counts: list[int]) -> str:
    return f'{int(np.median(counts))} [{min(counts)}–{max(counts)}]' if counts else '-'


def _ratio_text(area: list[float], true_area: np.ndarray) -> str:
    if true_area.size == 0 or not np.all(true_area > 0):
        return '-'
    return f'{np.median(np.asarray(area) / true_area):.2f}'


def resampled_frames(map_name: str, n_points: int, n_frames: int) -> FrameSequence:
    """
    Return ``n_frames`` clouds of ``map_name``'s moving shapes sampled with ``n_points``.

    The scenario's obstacles keep their shapes and motions; only the number of points sampled on
    each changes (in proportion to its share in the original map).
    """
    scenario = copy.deepcopy(load_scenario(map_name))
    specs = list(scenario.obstacles)
    total = sum(spec.n_points for spec in specs)
    counts = _split_counts([spec.n_points for spec in specs], n_points, total)
    scenario = dataclasses.replace(scenario, obstacles=type(scenario.obstacles)(
        dataclasses.replace(spec, n_points=count) for spec, count in zip(specs, counts)))
    world = SimWorld(scenario, SimConfig())
    frames = FrameSequence(f'{map_name} @ {n_points}', [], [])
    observation = _first_observation(world)
    for _ in range(n_frames):
        frames.stamps.append(float(observation.t))
        frames.clouds.append(np.asarray(observation.points, dtype=float).reshape(-1, 2))
        observation = world.step(np.zeros(2))
    return frames


def _first_observation(world: Any) -> Any:
    return _initial_observation(world)


def _split_counts(shares: list[int], n_points: int, total: int) -> list[int]:
    """Split ``n_points`` in proportion to ``shares`` (largest remainder, each at least 3)."""
    exact = np.asarray(shares, dtype=float) * n_points / max(total, 1)
    counts = np.floor(exact).astype(int)
    for index in np.argsort(counts - exact)[:n_points - counts.sum()]:
        counts[index] += 1
    return [max(3, int(c)) for c in counts]


def growth_table(map_name: str, sizes: tuple[int, ...], n_frames: int,
                 with_reference_up_to: int) -> str:
    """Return the Markdown table of perception cost vs cloud size."""
    lines = [f"Cost growth: {map_name}'s shapes and motions resampled; median over {n_frames} "
             'frames.', '',
             '| points | default total ms | ms per 1k points | clustering | mvee | refinement '
             '| tracking | ellipses | reference total ms |', '|' + '---|' * 9]
    for size in sizes:
        frames = resampled_frames(map_name, size, n_frames)
        configs = {'default': PerceptionConfig()}
        if size <= with_reference_up_to:
            configs['reference'] = PerceptionConfig.reference()
        runs = run_interleaved(frames, configs)
        d = runs['default']
        ref_text = f'{runs["reference"].median("total"):.1f}' if 'reference' in runs else '-'
        n = int(np.median([len(c) for c in frames.clouds]))
        lines.append(f'| {n} | {d.median("total"):.2f} | {d.median("total") / n * 1e3:.2f} | '
                     f'{d.median("clustering"):.2f} | {d.median("mvee"):.2f} | '
                     f'{d.median("refinement"):.2f} | {d.median("tracking"):.2f} | '
                     f'{_count_text(d.counts)} | {ref_text} |')
    return '\n'.join(lines)


def mpc_table(result: Any, profile: str = 'default') -> str:
    """Return MPC solve times [ms] of a closed-loop episode, all solves and 12-ellipse solves."""
    ms = np.asarray(result.mpc_ms, dtype=float)[1:]          # the first solve is cold
    used = np.asarray(result.mpc_n_obstacles)[1:]
    lines = [f'MPC (N = 20), planner profile {PROFILE_LABELS[profile]} '
             f'(`config/{PROFILES[profile]}`, IPOPT CPU cap {BENCH_MAX_CPU_TIME_S} s), in the '
             f'{result.scenario} closed loop with the default perception ({result.status}); the '
             'first (cold) solve excluded.', '',
             '| solves | ellipses in the NLP | median ms | p95 ms | max ms | not ok |',
             '|---|---|---|---|---|---|']
    ok = np.asarray(result.mpc_ok)[1:]
    for label, sel in (('all', np.ones_like(used, dtype=bool)), ('12 ellipses', used >= 12)):
        if not np.any(sel):
            lines.append(f'| 0 | {label} | - | - | - | - |')
            continue
        v = ms[sel]
        lines.append(f'| {v.size} | {label} | {np.median(v):.2f} | {np.percentile(v, 95):.2f} '
                     f'| {v.max():.2f} | {int(np.sum(~ok[sel]))} |')
    count = min(len(result.perception_ms), len(result.mpc_ms))
    loop_ms = (np.asarray(result.perception_ms, dtype=float)[1:count]
               + np.asarray(result.mpc_ms, dtype=float)[1:count])
    if loop_ms.size:
        lines += ['', f'Perception + MPC per control period: median {np.median(loop_ms):.1f} ms, '
                      f'p95 {np.percentile(loop_ms, 95):.1f} ms → sustains '
                      f'{1e3 / np.percentile(loop_ms, 95):.0f} Hz at p95 '
                      '(the sensor and control rate is 20 Hz).']
    return '\n'.join(lines)


def mpc_section(map_name: str, n_ellipses: int = 12,
                profiles: tuple[str, ...] = MPC_PROFILES) -> list[str]:
    """
    Return the MPC tables of the map's closed loop with the default perception, per profile.

    The profiles run one after the other in this process (the default, then Table I + guide,
    the default before issue 13), so their times compare on the same machine load. When the
    default perception never gives the planner ``n_ellipses`` ellipses, also with
    Hierarchical* clustering given ``n_ellipses`` clusters (the same MPC, the same map; only the
    ellipse count differs).
    """
    parts = []
    for profile in profiles:
        planner = bench_planner_config(profile)
        episode = run_episode(map_name, planner_config=planner, measure_velocity=False)
        parts += [mpc_table(episode, profile), '']
        if not np.any(np.asarray(episode.mpc_n_obstacles) >= n_ellipses):
            config = PerceptionConfig()
            config.clustering.method = 'hierarchical'
            config.clustering.n_clusters = n_ellipses
            config.refinement.enabled = False
            forced = run_episode(map_name, config, planner, measure_velocity=False)
            parts += [f'The default perception gave the planner fewer than {n_ellipses} '
                      f'ellipses, so the same closed loop again with Hierarchical* clustering '
                      f'into {n_ellipses} clusters (no refinement):', '',
                      mpc_table(forced, profile), '']
    return parts


def speed_report(maps: tuple[str, ...] = DEFAULT_MAPS, n_frames: int = 30,
                 sizes: tuple[int, ...] = DEFAULT_SIZES, growth_frames: int = 10,
                 reference_up_to: int = 5000, mpc_map: str = 'map-5') -> str:
    """Run the whole speed benchmark and return it as Markdown."""
    parts = ['## Speed: reference vs default perception (issue 7)', '',
             f'Machine: {machine_description()}. Reference = `PerceptionConfig.reference()` '
             '(scikit-learn VB-GMM cold every frame, cvxpy union SDP, Khachiyan on all points); '
             'default = `PerceptionConfig()`. Same frames, one process, interleaved.', '']
    episodes = {}
    for map_name in maps:
        frames, episode = record_closed_loop_frames(map_name, n_frames)
        episodes[map_name] = episode
        runs = run_interleaved(frames, {'reference': PerceptionConfig.reference(),
                                        'default': PerceptionConfig()})
        parts += [comparison_table(frames, runs), '']
    if sizes:
        # The growth table resamples a map's shapes: the MPC map's, Map-5 when the MPC is skipped.
        parts += [growth_table(mpc_map or 'map-5', sizes, growth_frames, reference_up_to), '']
    if mpc_map:
        parts += mpc_section(mpc_map)
    return '\n'.join(parts)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``ellipsoid-nav bench speed``."""
    parser.description = (
        'Time the paper-faithful reference perception (PerceptionConfig.reference()) against '
        'the default on the same closed-loop frames, interleaved in one process: per-stage '
        'median ms, speed-up, coverage and ellipse area per map; the cost growth with the '
        'cloud size; MPC solve times in a closed loop. Prints Markdown (--out also writes it).')
    parser.add_argument('--maps', nargs='*', default=list(DEFAULT_MAPS),
                        help='maps whose closed-loop frames both configurations replay '
                             f'(none: skip the comparison; default {" ".join(DEFAULT_MAPS)})')
    parser.add_argument('--frames', type=int, default=30,
                        help='frames per map (default %(default)s)')
    parser.add_argument('--sizes', type=int, nargs='*', default=list(DEFAULT_SIZES),
                        help='cloud sizes [points] of the cost-growth table (none: skip it; '
                             f'default {" ".join(map(str, DEFAULT_SIZES))})')
    parser.add_argument('--growth-frames', type=int, default=10,
                        help='frames per size (default %(default)s)')
    parser.add_argument('--reference-up-to', type=int, default=5000,
                        help='also time the reference at sizes up to this many points '
                             '(default %(default)s)')
    parser.add_argument('--mpc-map', default='map-5',
                        help="closed loop whose MPC solves are timed ('' to skip; default "
                             '%(default)s)')
    parser.add_argument('--out', default='',
                        help='also write the Markdown to this file (default: print only)')


def run(args: argparse.Namespace) -> int:
    """Run the speed benchmark, print it, optionally write it."""
    text = speed_report(tuple(args.maps), args.frames, tuple(args.sizes), args.growth_frames,
                        args.reference_up_to, args.mpc_map)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + '\n')
        print(f'wrote {args.out}')
    return 0
