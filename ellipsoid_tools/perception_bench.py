"""
Perception speed and quality on synthetic frames: ``python -m ellipsoid_tools.perception_bench``.

Prints median and p95 ms per frame (``EllipsoidPerception.update``, tracking included) on a
520-point and a 2418-point cloud of rigid bars, plus-shapes and walls moving slowly over
``frames`` frames at 20 Hz, for the default configuration and ``PerceptionConfig.reference()``
(run interleaved frame by frame, so machine load hits both alike), with coverage (share of
points inside an ellipse, worst frame) and the median total ellipse area. Then ms per union SDP
for both solvers. ``run_benchmark`` and ``bench_union`` return the numbers for other tools.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import platform
import time

from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_perception.geometry import covered_mask, Ellipse
import numpy as np

RATE_HZ = 20.0   # sensor rate [Hz]


@dataclass(frozen=True)
class Bar:
    """A rigid rectangle: centre [m], length and width [m], angle [rad], motion [m/s, rad/s]."""

    cx: float
    cy: float
    length: float
    width: float
    angle: float
    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0
    pivot: tuple[float, float] | None = None   # rotation centre [m]; None = own centre


def _plus(cx: float, cy: float, size: float, angle: float, vx: float = 0.0, vy: float = 0.0,
          omega: float = 0.0) -> list[Bar]:
    """Two crossing bars rotating together about their common centre."""
    return [Bar(cx, cy, size, 0.3, angle + a, vx, vy, omega, (cx, cy))
            for a in (0.0, np.pi / 2)]


def scene(n_points: int) -> list[Bar]:
    """Return the obstacles of a Map-1-like (< 1000 points) or Map-5-like scene."""
    if n_points < 1000:   # six separate obstacles, slowly drifting (Map-1 has 520 points)
        return [Bar(-6.0, 3.0, 3.0, 0.4, 0.0, 0.2, 0.0), Bar(0.0, 4.0, 2.0, 1.5, 0.3),
                Bar(6.0, 3.0, 4.0, 0.4, 1.2, 0.0, -0.2), Bar(-5.0, -3.0, 2.5, 0.8, 2.0),
                Bar(1.0, -4.0, 1.5, 1.5, 0.0, -0.1, 0.1), Bar(6.0, -3.0, 3.0, 0.5, 0.7)]
    walls = [Bar(0.0, 10.0, 20.0, 0.4, 0.0), Bar(0.0, -10.0, 20.0, 0.4, 0.0),
             Bar(10.0, 0.0, 20.0, 0.4, np.pi / 2), Bar(-10.0, 0.0, 20.0, 0.4, np.pi / 2)]
    pluses = []
    for cx, cy, angle in ((-5.0, 5.0, 0.0), (5.0, 5.0, 0.4), (-5.0, -5.0, 0.8),
                          (5.0, -5.0, 1.2)):
        pluses += _plus(cx, cy, 4.0, angle, omega=np.pi / 2)
    return walls + pluses


def _body_samples(bars: list[Bar], n_points: int, rng: np.random.Generator
                  ) -> list[np.ndarray]:
    """Points in each bar's own frame, shared out by area, uniform inside (fixed: rigid)."""
    areas = np.array([b.length * b.width for b in bars])
    counts = np.floor(n_points * areas / areas.sum()).astype(int)
    counts[: n_points - counts.sum()] += 1
    return [rng.uniform(-0.5, 0.5, (count, 2)) * [b.length, b.width]
            for b, count in zip(bars, counts)]


def _place(bar: Bar, body: np.ndarray, t: float) -> np.ndarray:
    """Return a bar's body points in the world at time ``t`` [s]."""
    turn = bar.omega * t
    angle = bar.angle + turn
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    centre = np.array([bar.cx, bar.cy])
    if bar.pivot is not None:
        pivot = np.asarray(bar.pivot)
        spin = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
        centre = pivot + spin @ (centre - pivot)
    centre = centre + t * np.array([bar.vx, bar.vy])
    return body @ rot.T + centre


def make_frames(n_points: int, n_frames: int = 20, seed: int = 0, noise: float = 0.01
                ) -> list[np.ndarray]:
    """
    Return ``n_frames`` clouds of ``n_points`` points [m] at 20 Hz, seeded.

    :param noise: per-frame Gaussian jitter std [m] (sensor noise).
    """
    rng = np.random.default_rng(seed)
    bars = scene(n_points)
    bodies = _body_samples(bars, n_points, rng)
    frames = []
    for index in range(n_frames):
        t = index / RATE_HZ
        cloud = np.vstack([_place(b, body, t) for b, body in zip(bars, bodies)])
        frames.append(cloud + rng.normal(0.0, noise, cloud.shape))
    return frames


@dataclass
class BenchRow:
    """One (cloud size, configuration) result."""

    label: str
    n_points: int
    total_ms: list[float] = field(default_factory=list)
    stage_ms: dict[str, list[float]] = field(default_factory=dict)
    coverage: list[float] = field(default_factory=list)
    area: list[float] = field(default_factory=list)
    n_ellipses: list[int] = field(default_factory=list)

    def median(self, values: list[float] | None = None) -> float:
        """Median of ``values`` (default: total ms)."""
        return float(np.median(self.total_ms if values is None else values))

    def p95(self) -> float:
        """95th percentile of the total ms."""
        return float(np.percentile(self.total_ms, 95))


def _frame_quality(tracks: list, points: np.ndarray) -> tuple[float, float]:
    """Coverage of the frame's points and total area [m^2] of its tracks."""
    ellipses = [Ellipse(t.cx, t.cy, t.r1, t.r2, t.theta) for t in tracks]
    coverage = float(covered_mask(ellipses, points).mean()) if len(points) else 1.0
    return coverage, float(sum(e.area for e in ellipses))


def run_benchmark(configs: dict[str, PerceptionConfig] | None = None,
                  sizes: tuple[int, ...] = (520, 2418), n_frames: int = 20, seed: int = 0,
                  warmup: int = 1) -> list[BenchRow]:
    """
    Run every configuration on the same frames, interleaved; return one row per pair.

    :param configs: ``{label: config}``; default and reference if None.
    :param warmup: frames run once before timing starts (imports, first-call caches).
    """
    from ellipsoid_perception.pipeline import EllipsoidPerception

    if configs is None:
        configs = {'default': PerceptionConfig(), 'reference': PerceptionConfig.reference()}
    rows = []
    for n_points in sizes:
        frames = make_frames(n_points, n_frames + warmup, seed)
        cores = {label: EllipsoidPerception(cfg) for label, cfg in configs.items()}
        size_rows = {label: BenchRow(label, n_points) for label in configs}
        for index, cloud in enumerate(frames):
            stamp = index / RATE_HZ
            for label, core in cores.items():
                tracks = core.update(cloud, stamp)
                if index < warmup:
                    continue
                row, stats = size_rows[label], core.last_stats
                row.total_ms.append(stats.total_ms)
                for stage in ('clustering', 'mvee', 'refinement', 'tracking'):
                    row.stage_ms.setdefault(stage, []).append(stats[f'{stage}_ms'])
                coverage, area = _frame_quality(tracks, cloud)
                row.coverage.append(coverage)
                row.area.append(area)
                row.n_ellipses.append(stats.n_ellipses)
        rows.extend(size_rows.values())
    return rows


def bench_union(n_pairs: int = 20, seed: int = 0) -> dict[str, float]:
    """Return the median ms per union SDP for each solver on the same random touching pairs."""
    from ellipsoid_perception.refinement import SOLVERS, union_ellipse

    rng = np.random.default_rng(seed)
    pairs = []
    for _ in range(n_pairs):
        length, width, angle = rng.uniform(1.0, 3.0), rng.uniform(0.1, 0.5), rng.uniform(0, 3)
        gap = 2.0 * length * np.array([np.cos(angle), np.sin(angle)])
        first = Ellipse.from_axes(0.0, 0.0, length, width, angle)
        second = Ellipse.from_axes(gap[0], gap[1], length * rng.uniform(0.7, 1.3), width,
                                   angle + rng.normal(0.0, 0.1))
        pairs.append((first, second))
    out = {}
    for solver in SOLVERS:
        union_ellipse(*pairs[0], solver)   # warm-up: imports
        times = []
        for first, second in pairs:
            started = time.perf_counter()
            union_ellipse(first, second, solver)
            times.append((time.perf_counter() - started) * 1e3)
        out[solver] = float(np.median(times))
    return out


def format_rows(rows: list[BenchRow]) -> str:
    """Return a Markdown table of ``run_benchmark`` rows."""
    lines = ['| points | config | median ms | p95 ms | clustering | mvee | refinement | '
             'tracking | min coverage | median area m^2 | ellipses |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    for row in rows:
        stages = ' | '.join(f'{row.median(row.stage_ms[s]):.2f}'
                            for s in ('clustering', 'mvee', 'refinement', 'tracking'))
        lines.append(f'| {row.n_points} | {row.label} | {row.median():.2f} | {row.p95():.2f} | '
                     f'{stages} | {min(row.coverage):.4f} | {row.median(row.area):.2f} | '
                     f'{int(np.median(row.n_ellipses))} |')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> None:
    """Print the benchmark tables."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--frames', type=int, default=20, help='timed frames per cloud')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--sizes', type=int, nargs='+', default=[520, 2418])
    parser.add_argument('--no-reference', action='store_true', help='default config only')
    args = parser.parse_args(argv)
    configs = {'default': PerceptionConfig()}
    if not args.no_reference:
        configs['reference'] = PerceptionConfig.reference()
    print(f'machine: {platform.processor() or platform.machine()}, '
          f'python {platform.python_version()}')
    rows = run_benchmark(configs, tuple(args.sizes), args.frames, args.seed)
    print(format_rows(rows))
    by_key = {(r.n_points, r.label): r for r in rows}
    for n_points in args.sizes:
        if (n_points, 'reference') in by_key:
            ref, default = by_key[(n_points, 'reference')], by_key[(n_points, 'default')]
            print(f'{n_points} points: speed-up {ref.median() / default.median():.1f}x, '
                  f'area default/reference '
                  f'{default.median(default.area) / ref.median(ref.area):.3f}')
    union = bench_union()
    print('union SDP ms (median): ' + ', '.join(f'{k} {v:.2f}' for k, v in union.items()))


if __name__ == '__main__':
    main()
