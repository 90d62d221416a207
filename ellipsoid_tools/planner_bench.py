"""
MPC solve-time benchmark: N = 20 with 0, 4 and 12 moving, rotating ellipses in a closed loop.

``python -m ellipsoid_tools.planner_bench`` prints median and p95 solve times [ms]. The vehicle
shuttles between two goals 20 m apart through a field of ellipses that translate (bouncing
inside a box) and rotate; the planner sees their true state every step (perception is not part
of this measurement). Every number comes from ``time.perf_counter`` around ``MpcPlanner.solve``.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
import platform
from typing import Sequence

from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.ellipse_geometry import signed_distance
from ellipsoid_planner.mpc import MpcPlanner
from ellipsoid_planner.point_mass import simulate_point_mass
import numpy as np

GOALS = (np.array([0.0, 0.0]), np.array([20.0, 0.0]))   # [m]
BOX = (np.array([3.0, -5.0]), np.array([17.0, 5.0]))     # obstacle centres stay inside [m]


@dataclass
class BenchResult:
    """Solve statistics of one closed-loop run."""

    n_ellipses: int
    steps: int
    median_ms: float
    p95_ms: float
    max_ms: float
    failures: int
    mean_iterations: float
    min_clearance: float   # smallest true distance vehicle disc ↔ ellipse [m] (< 0 = overlap)


def random_field(n: int, seed: int) -> list[dict]:
    """Return ``n`` ellipses with random size, pose, velocity [m/s] and spin [rad/s]."""
    rng = np.random.default_rng(seed)
    field = []
    for k in range(n):
        r1 = rng.uniform(0.2, 0.6)
        field.append({'id': k, 'c': rng.uniform(BOX[0], BOX[1]), 'r1': r1,
                      'r2': r1 + rng.uniform(0.0, 1.0), 'theta': rng.uniform(0.0, np.pi),
                      'v': rng.uniform(-2.0, 2.0, size=2),
                      'omega': rng.choice([-1.0, 1.0]) * rng.uniform(0.0, np.pi / 2)})
    return field


def _advance(field: list[dict], dt: float) -> None:
    """Move the ellipses one step, bouncing their centres off the box walls."""
    for ell in field:
        ell['c'] = ell['c'] + ell['v'] * dt
        ell['theta'] = ell['theta'] + ell['omega'] * dt
        for axis in range(2):
            if not BOX[0][axis] <= ell['c'][axis] <= BOX[1][axis]:
                ell['v'][axis] = -ell['v'][axis]


def _tracks(field: Sequence[dict], stamp: float) -> list[Track]:
    return [Track(id=e['id'], stamp=stamp, cx=float(e['c'][0]), cy=float(e['c'][1]),
                  r1=e['r1'], r2=e['r2'], theta=float(e['theta'] % np.pi), vx=float(e['v'][0]),
                  vy=float(e['v'][1]), omega=e['omega']) for e in field]


def closed_loop(n_ellipses: int, steps: int = 400, seed: int = 1,
                config: PlannerConfig | None = None) -> BenchResult:
    """Run the planner in closed loop with the point-mass model and time every solve."""
    config = config if config is not None else PlannerConfig()
    planner = MpcPlanner(replace(config, max_ellipses=max(config.max_ellipses, n_ellipses)))
    field = random_field(n_ellipses, seed)
    state = np.zeros(4)
    goal_index = 1
    times, iterations = [], []
    failures = 0
    min_clearance = np.inf
    for step in range(steps):
        t_now = step * config.dt
        if np.linalg.norm(state[:2] - GOALS[goal_index]) < 0.5:
            goal_index = 1 - goal_index
        result = planner.solve(state, GOALS[goal_index], _tracks(field, t_now), t_now)
        times.append(result.solve_ms)
        iterations.append(result.iterations)
        failures += 0 if result.ok else 1
        state = simulate_point_mass(state, result.force, config.dt, config.mass)
        _advance(field, config.dt)
        for ell in field:
            distance = float(signed_distance(state[None, :2], ell['c'][0], ell['c'][1],
                                             ell['r1'], ell['r2'], ell['theta'])[0])
            min_clearance = min(min_clearance, distance - config.vehicle_radius)
    warm = np.asarray(times[1:])   # the first solve is cold
    return BenchResult(n_ellipses=n_ellipses, steps=steps, median_ms=float(np.median(warm)),
                       p95_ms=float(np.percentile(warm, 95)), max_ms=float(warm.max()),
                       failures=failures, mean_iterations=float(np.mean(iterations)),
                       min_clearance=float(min_clearance))


def run_benchmark(counts: Sequence[int] = (0, 4, 12), steps: int = 400, seed: int = 1,
                  config: PlannerConfig | None = None) -> list[BenchResult]:
    """Return one :class:`BenchResult` per ellipse count (N = 20 unless ``config`` says else)."""
    return [closed_loop(n, steps=steps, seed=seed, config=config) for n in counts]


def format_table(results: Sequence[BenchResult]) -> str:
    """Return the results as a Markdown table, with the machine named."""
    lines = [f'MPC solve time, closed loop, machine: {platform.node()} {platform.machine()} '
             f'{platform.processor() or ""}'.rstrip(),
             '| ellipses | steps | median ms | p95 ms | max ms | mean iter | failures | '
             'min clearance m |',
             '|---|---|---|---|---|---|---|---|']
    for r in results:
        lines.append(f'| {r.n_ellipses} | {r.steps} | {r.median_ms:.2f} | {r.p95_ms:.2f} | '
                     f'{r.max_ms:.2f} | {r.mean_iterations:.1f} | {r.failures} | '
                     f'{r.min_clearance:.3f} |')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, run the benchmark, print the table."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--steps', type=int, default=400, help='closed-loop steps per count')
    parser.add_argument('--seed', type=int, default=1, help='seed of the ellipse field')
    parser.add_argument('--counts', type=int, nargs='+', default=[0, 4, 12],
                        help='ellipse counts to run')
    args = parser.parse_args(argv)
    print(format_table(run_benchmark(args.counts, steps=args.steps, seed=args.seed)))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
