"""
Solver failures injected in bursts into the closed loop: ``failure_action`` brake vs follow.

A loaded machine makes IPOPT hit its CPU cap (``max_cpu_time``) several solves in a row; at
speed the brake, straight along the velocity, is checked against nothing. This runs the random
suite (:func:`ellipsoid_tools.paper_tasks.suite_scenario`) with the planner whose solves fail in
bursts (:class:`FailingPlanner`: ``burst`` consecutive solves every ``period`` solves, the
first burst from solve ``first``) under each ``failure_action``, deterministic (no CPU cap), and
prints the status and minimum clearance per seed::

    python -m ellipsoid_tools.failure_bench --seeds 1000-1019

The same profile file for both arms (``--profile``, default ``config/planner.yaml``), only
``failure_action`` differs.
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
import time

from ellipsoid_planner.config import FAILURE_ACTIONS, PlannerConfig
from ellipsoid_planner.mpc import MpcPlanner, MpcResult
from ellipsoid_tools.closed_loop import run_episode
from ellipsoid_tools.paper_tasks import CONFIG_DIR, limit_threads, suite_scenario
import numpy as np


class FailingPlanner(MpcPlanner):
    """
    ``MpcPlanner`` whose solves fail on chosen calls, as a capped IPOPT run does.

    A failing call solves nothing: it forgets the warm start (``solve`` does so on a real
    failure, the next solve starts cold) and returns the MPC's brake result with the status
    ``brake: solver failed (injected)``. :attr:`last_plan` is kept, as on a real failure.

    :param fails: tells whether the solve of call index ``i`` (0 = first) fails.
    """

    def __init__(self, config: PlannerConfig, fails):
        super().__init__(config)
        self.fails = fails
        self.calls = 0

    def solve(self, state, goal, tracks, t_now) -> MpcResult:
        """Fail on the chosen calls, else plan as MpcPlanner does (class docstring)."""
        call, self.calls = self.calls, self.calls + 1
        if not self.fails(call):
            return super().solve(state, goal, tracks, t_now)
        self._previous = None
        return self._brake(np.asarray(state, dtype=float).reshape(-1), time.perf_counter(),
                           'brake: solver failed (injected)')


def bursts(burst: int, period: int, first: int):
    """Return ``fails(i)``: ``burst`` calls in a row every ``period`` calls, from ``first``."""
    return lambda call: call >= first and (call - first) % period < burst


def run_arm(scenario, config: PlannerConfig, fails, **kwargs):
    """Run one deterministic episode with failures injected by ``fails``."""
    return run_episode(scenario, planner_config=config, deterministic=True,
                       measure_velocity=False,
                       planner_factory=lambda cfg: FailingPlanner(cfg, fails), **kwargs)


def _seeds(text: str) -> list[int]:
    first, _, last = text.partition('-')
    return list(range(int(first), int(last or first) + 1))


def main(argv=None) -> None:
    """Print one row per seed and action, then the totals."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', default='1000-1019', help='first-last random-suite seeds')
    parser.add_argument('--profile', default=str(CONFIG_DIR / 'planner.yaml'))
    parser.add_argument('--burst', type=int, default=5, help='failed solves in a row')
    parser.add_argument('--period', type=int, default=20, help='solves from burst to burst')
    parser.add_argument('--first', type=int, default=10, help='solve of the first burst')
    args = parser.parse_args(argv)
    limit_threads()
    base = PlannerConfig.from_yaml(Path(args.profile))
    fails = bursts(args.burst, args.period, args.first)
    totals = {action: [] for action in FAILURE_ACTIONS}
    print('seed  action            status    t_goal[s]  min_clear[m]  followed  braked')
    for seed in _seeds(args.seeds):
        scenario = suite_scenario(seed)
        for action in ('brake', 'follow_last_plan'):
            result = run_arm(scenario, dataclasses.replace(base, failure_action=action), fails)
            followed = sum(s.startswith('following') for s in result.mpc_status)
            braked = sum(s.startswith('brake: solver failed') for s in result.mpc_status)
            totals[action].append(result)
            print(f'{seed}  {action:16s}  {result.status:8s}  {result.time_to_goal_s:9.2f}  '
                  f'{result.min_clearance_m:12.3f}  {followed:8d}  {braked:6d}', flush=True)
    for action, results in totals.items():
        clearances = np.array([r.min_clearance_m for r in results])
        statuses = [r.status for r in results]
        print(f'{action}: {statuses.count("reached")} reached, {statuses.count("collided")} '
              f'collided, {statuses.count("timeout")} timeout of {len(results)}; min clearance '
              f'min {clearances.min():.3f} m, median {np.median(clearances):.3f} m')


if __name__ == '__main__':
    main()
