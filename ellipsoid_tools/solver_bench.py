"""
IPOPT against fatrop or the SCP on the same MPC solves: ``python -m ellipsoid_tools.solver_bench``.

The Map-5 closed loop (deterministic, the default planner) is run once with IPOPT and every
``solve(state, goal, tracks, t_now)`` it makes is recorded; then the recorded solves are replayed,
in order, through one IPOPT planner and one planner per other solver, interleaved solve by solve
in one process, so the machine's load hits all alike. Each replayed planner keeps its own warm
start (its own previous solution), as in the loop. Reported per solver: CPU time of the solve
call (``time.process_time``) median / p95 / max, iterations, failed solves, and against IPOPT
the first force's difference and the largest slack. ``--seeds 1000-1009`` also runs the closed
loop of the map and of each random-suite seed once per solver and prints the outcomes
(status, time to goal, minimum clearance), the check for making a solver the default.

An arm is a solver name or one of :data:`ARMS` (a config change): ``ipopt-slots-3-6`` is IPOPT
with the opt-in smaller NLPs (``obstacle_slot_counts: [3, 6]``;
``--solvers ipopt,ipopt-slots-3-6``); ``scp-iter-3`` the SCP capped at 3 QPs, a real-time
iteration, ``scp-full-steps`` the SCP without its line search
(``--solvers ipopt,scp,scp-iter-3``); ``ipopt-plan-10x0.1`` and the like plan with fewer,
longer steps (:data:`SCHEDULES`, ``plan_step_schedule``), with IPOPT or ``scp-slots-3-6``
(``scp-slots-3-6-plan-10x0.1``).
"""
from __future__ import annotations

import argparse
import copy
from dataclasses import replace
import time

from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.mpc import MpcPlanner
from ellipsoid_tools.closed_loop import run_episode
import numpy as np
from sim_world.scenario import load_scenario


# arm name -> the PlannerConfig fields it changes (other names: the ``solver`` field)
ARMS: dict[str, dict] = {'ipopt-slots-3-6': {'obstacle_slot_counts': [3, 6]},
                         'scp-iter-3': {'solver': 'scp', 'scp_max_iter': 3},
                         'scp-full-steps': {'solver': 'scp', 'scp_line_search': 0},
                         'scp-slots-3-6': {'solver': 'scp', 'obstacle_slot_counts': [3, 6]}}
# plan-step schedules (ellipsoid_planner/step_schedule.py): 10 steps of 0.1 s (the same 1 s),
# 4, 8 or 10 of 0.05 s then 8, 6 or 5 of 0.1 s (1.0 s), 12 of 0.1 s (1.2 s)
SCHEDULES: dict[str, list[float]] = {'plan-10x0.1': [0.1] * 10,
                                     'plan-4x0.05-8x0.1': [0.05] * 4 + [0.1] * 8,
                                     'plan-8x0.05-6x0.1': [0.05] * 8 + [0.1] * 6,
                                     'plan-10x0.05-5x0.1': [0.05] * 10 + [0.1] * 5,
                                     'plan-12x0.1': [0.1] * 12}
ARMS.update({f'{base}-{name}': {**ARMS.get(base, {}), 'plan_step_schedule': steps,
                                'horizon': len(steps)}
             for base in ('ipopt', 'scp-slots-3-6') for name, steps in SCHEDULES.items()})


# arm modifiers ``+name=value`` (or ``+name``): the PlannerConfig field and its type
MODIFIERS: dict[str, tuple[str, type]] = {'reuse': ('guide_reuse_solves', int),
                                          'steptol': ('scp_step_tol', float),
                                          'jit': ('jit', bool)}


def arm_config(config: PlannerConfig, arm: str) -> PlannerConfig:
    """
    Return ``config`` changed as the arm says (an :data:`ARMS` entry or a solver name).

    Modifiers after ``+`` set more fields (:data:`MODIFIERS`):
    ``scp-slots-3-6+reuse=5+steptol=1e-2+jit``.
    """
    base, *modifiers = arm.split('+')
    changes = dict(ARMS.get(base, {'solver': base}))
    for modifier in modifiers:
        name, _, value = modifier.partition('=')
        field, kind = MODIFIERS[name]
        if kind is bool:    # '+jit', '+jit=1'; '+jit=0' / 'false' / 'off' switch it off
            changes[field] = value.lower() not in ('0', 'false', 'no', 'off')
        else:
            changes[field] = kind(value) if value else True
    return replace(config, **changes)


class _RecordingPlanner(MpcPlanner):
    """An MpcPlanner that keeps a copy of every solve's inputs."""

    def __init__(self, config: PlannerConfig):
        super().__init__(config)
        self.calls: list[tuple] = []

    def solve(self, state, goal, tracks, t_now):
        """Record the inputs, then solve."""
        self.calls.append((np.array(state, dtype=float), np.array(goal, dtype=float),
                           copy.deepcopy(list(tracks)), float(t_now)))
        return super().solve(state, goal, tracks, t_now)


def record_solves(scenario: str, config: PlannerConfig
                  ) -> tuple[list[tuple], PlannerConfig, object]:
    """Run the deterministic closed loop; return its solves' inputs, planner config, episode."""
    from ellipsoid_perception.config import PerceptionConfig
    planners: list[_RecordingPlanner] = []

    def factory(cfg: PlannerConfig) -> _RecordingPlanner:
        planners.append(_RecordingPlanner(cfg))
        return planners[-1]

    episode = run_episode(load_scenario(scenario),
                          PerceptionConfig.from_yaml('config/perception.yaml'), config,
                          deterministic=True, planner_factory=factory)
    return planners[0].calls, planners[0].config, episode


def replay(calls: list[tuple], configs: dict[str, PlannerConfig]) -> dict[str, dict]:
    """Replay ``calls`` through one planner per config, interleaved; return per-solve rows."""
    planners = {name: MpcPlanner(cfg) for name, cfg in configs.items()}
    rows = {name: {'cpu_ms': [], 'iterations': [], 'ok': [], 'force': [], 'max_slack': []}
            for name in configs}
    for state, goal, tracks, t_now in calls:
        for name, planner in planners.items():
            start = time.process_time()
            result = planner.solve(state, goal, tracks, t_now)
            row = rows[name]
            row['cpu_ms'].append(1e3 * (time.process_time() - start))
            row['iterations'].append(result.iterations)
            row['ok'].append(result.ok)
            row['force'].append(result.force)
            row['max_slack'].append(result.max_slack)
    return {name: {key: np.array(value) for key, value in row.items()}
            for name, row in rows.items()}


def summary(rows: dict[str, dict], reference: str = 'ipopt') -> list[str]:
    """Return one line per solver: CPU ms median/p95/max, iterations, failures, vs IPOPT."""
    lines = []
    base = rows[reference]
    for name, row in rows.items():
        both = row['ok'] & base['ok']
        force_diff = np.hypot(*(row['force'] - base['force'])[both].T) if both.any() else [0]
        cpu = row['cpu_ms']
        lines.append(
            f'{name:15s} solves {len(cpu)} cpu ms median {np.median(cpu):.2f} p95 '
            f'{np.percentile(cpu, 95):.2f} max {cpu.max():.2f} | iterations median '
            f"{np.median(row['iterations']):.0f} p95 {np.percentile(row['iterations'], 95):.0f}"
            f" | failed {int((~row['ok']).sum())} | |dF0| vs {reference} median "
            f'{np.median(force_diff):.3f} p95 {np.percentile(force_diff, 95):.3f} max '
            f"{np.max(force_diff):.3f} N | max slack {row['max_slack'].max():.2e}")
    return lines


def outcomes(scenarios: dict[str, object], solvers: list[str], sensing: str = 'map'
             ) -> list[str]:
    """
    Run each scenario's deterministic closed loop per solver; return one line per run.

    ``sensing``: 'map' (``config/perception.yaml``, the sim's defaults) or 'lidar' (the
    paper bench's lidar sim and ``config/perception_lidar.yaml``).
    """
    from ellipsoid_perception.config import PerceptionConfig
    from ellipsoid_tools.paper_tasks import bench_perception_config, bench_sim_config
    perception = (PerceptionConfig.from_yaml('config/perception.yaml') if sensing == 'map'
                  else bench_perception_config())
    lines = []
    for name, scenario in scenarios.items():
        for solver in solvers:
            episode = run_episode(scenario, perception, arm_config(PlannerConfig(), solver),
                                  sim_config=bench_sim_config(sensing), deterministic=True)
            failed = int((~episode.mpc_ok).sum())
            lines.append(f'{name:8s} {sensing:5s} {solver:15s} {episode.status:9s} time '
                         f'{episode.time_to_goal_s:.2f} s clearance '
                         f'{episode.min_clearance_m:.3f} m failed solves {failed}')
            print(lines[-1], flush=True)
    return lines


def _seed_range(text: str) -> list[int]:
    """Return the seeds of ``'1000-1009'`` or ``'1000,1003'`` ('' = none)."""
    if not text:
        return []
    if '-' in text:
        first, last = (int(part) for part in text.split('-'))
        return list(range(first, last + 1))
    return [int(part) for part in text.split(',')]


def main(argv: list[str] | None = None) -> None:
    """Record the scenario's solves, replay them through each arm, print the summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--scenario', default='map-5')
    parser.add_argument('--solvers', default='ipopt,fatrop',
                        help=f'arms: solver names or {", ".join(ARMS)} (the first: reference)')
    parser.add_argument('--seeds', default='', help="random-suite seeds, '1000-1009'")
    parser.add_argument('--maps', default='',
                        help="more maps whose closed loops to run, 'map-1,map-3,map-4'")
    parser.add_argument('--sensing', default='map', choices=('map', 'lidar'),
                        help='sensing of the closed loops (--seeds, --maps)')
    parser.add_argument('--no-replay', action='store_true',
                        help='only the closed loops (--seeds, --maps), no recorded solves')
    args = parser.parse_args(argv)
    solvers = args.solvers.split(',')
    if not args.no_replay:
        calls, config, episode = record_solves(args.scenario, PlannerConfig())
        print(f'{args.scenario}: {len(calls)} solves recorded, episode {episode.status} '
              f'{episode.time_to_goal_s:.2f} s, clearance {episode.min_clearance_m:.3f} m')
        configs = {name: arm_config(config, name) for name in solvers}
        for line in summary(replay(calls, configs), reference=solvers[0]):
            print(line)
    seeds = _seed_range(args.seeds)
    maps = [name for name in args.maps.split(',') if name]
    if seeds or maps:
        from ellipsoid_tools.paper_tasks import suite_scenario
        scenarios = {name: load_scenario(name) for name in [args.scenario] + maps}
        scenarios.update({f'seed {seed}': suite_scenario(seed) for seed in seeds})
        outcomes(scenarios, solvers, args.sensing)


if __name__ == '__main__':
    main()
