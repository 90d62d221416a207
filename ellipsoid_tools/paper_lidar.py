"""
The lidar-sensing part of ``bench paper`` (issue 16): ours in the closed loop with the sim lidar.

The paper gives perception every obstacle point each frame (map sensing); a robot has a laser
that sees only the surfaces facing it. Here *ours* (``config/perception_lidar.yaml``) drives
the Table II maps and the random suite with the sim's ray-cast lidar
(:func:`ellipsoid_tools.paper_tasks.bench_sim_config`), with every planner profile of the plan,
and the report's "Lidar sensing" section shows both sensing modes side by side and why each
lidar episode failed. ``bench paper --lidar-only`` runs this part alone (a few minutes), the
loop to work on the lidar closed loop with.
"""
from __future__ import annotations

import argparse
import datetime
from pathlib import Path
import time
from typing import Any

from ellipsoid_tools.closed_loop import CONTACT_KINDS
from ellipsoid_tools.paper_tables import diagnose, finite_median, fmt
from ellipsoid_tools.paper_tasks import (BENCH_MAX_CPU_TIME_S, DEFAULT_PROFILE, expected_cost,
                                         LIDAR_BEAMS, LIDAR_PERCEPTION_FILE, LIDAR_RANGE_NOISE_M,
                                         PaperPlan, PROFILE_LABELS, PROFILES, run_tasks,
                                         scenario_for, Task, TaskResult)
from ellipsoid_tools.provenance import git_commit, machine_description
import numpy as np

LIDAR_ONLY_OUT = 'build/paper-lidar/results.md'   # report of --lidar-only (git-ignored build/)
RECENT_S = 1.0   # "just before the end": the last this many seconds of an episode [s]


def lidar_tasks(plan: PaperPlan) -> list[Task]:
    """Return ours in lidar sensing: the plan's maps and seeds, each with each lidar profile."""
    profiles = [p for p in plan.lidar_profiles if p in PROFILES]
    fixed = plan.lidar_deterministic
    tasks = [Task(name, 'vbgmm', profile=profile, sensing='lidar', deterministic=fixed)
             for profile in profiles for name in plan.lidar_maps]
    tasks += [Task(f'random-{seed}', 'vbgmm', seed=seed, profile=profile, sensing='lidar',
                   deterministic=fixed) for profile in profiles for seed in plan.lidar_seeds]
    return sorted(tasks, key=expected_cost, reverse=True)


def run_lidar(plan: PaperPlan, jobs: int) -> list[TaskResult]:
    """Run every lidar task of the plan over ``jobs`` processes (input order kept)."""
    tasks = lidar_tasks(plan)
    return run_tasks(tasks, jobs, 'ours, lidar sensing') if tasks else []


def outcome_counts(results: list[TaskResult]) -> dict[str, float]:
    """Return n, reached, collided, timeout, errors, success [%] and medians of ``results``."""
    episodes = [r.episode for r in results if r.episode is not None]
    n = len(results)
    reached = [e for e in episodes if e.reached]
    return {'n': n, 'reached': len(reached),
            'collided': sum(e.status == 'collided' for e in episodes),
            'timeout': sum(e.status == 'timeout' for e in episodes),
            'errors': n - len(episodes),
            'success': 100.0 * len(reached) / n if n else float('nan'),
            'time': finite_median([e.time_to_goal_s for e in reached]),
            'clearance': finite_median([e.min_clearance_m for e in episodes])}


def sensing_lines(lidar: list[TaskResult], map_results: list[TaskResult]) -> list[str]:
    """
    Return the random suite of ours in both sensing modes, per planner profile, one table.

    ``map_results`` are the map-sensing suite's results (every method; ours is picked).
    """
    lines = ['| sensing | planner profile | scenarios | success | collided | timeout | errors | '
             'median time to goal [s] | median min clearance [m] |',
             '|---|---|---|---|---|---|---|---|---|']
    for sensing, results in (('map', map_results), ('lidar', lidar)):
        for profile in PROFILES:
            mine = [r for r in results if r.task.method == 'vbgmm' and r.task.seed >= 0
                    and r.task.profile == profile]
            if not mine:
                continue
            c = outcome_counts(mine)
            lines.append(f"| {sensing} | {PROFILE_LABELS.get(profile, profile)} | {c['n']} | "
                         f"{fmt(c['success'], 0)} % | {c['collided']} | {c['timeout']} | "
                         f"{c['errors']} | {fmt(c['time'])} | {fmt(c['clearance'])} |")
    return lines


def map_lines(plan: PaperPlan, lidar: list[TaskResult]) -> list[str]:
    """Return the maps in lidar sensing: time to goal [s] or how it ended, per profile."""
    profiles = [p for p in PROFILES if any(r.task.profile == p for r in lidar)]
    lines = ['| planner profile | ' + ' | '.join(plan.lidar_maps) + ' |',
             '|---|' + '---|' * len(plan.lidar_maps)]
    by_key = {(r.task.scenario, r.task.profile): r for r in lidar if r.task.seed < 0}
    for profile in profiles:
        cells = [_cell(by_key.get((name, profile))) for name in plan.lidar_maps]
        lines.append(f'| {PROFILE_LABELS.get(profile, profile)} | ' + ' | '.join(cells) + ' |')
    return lines


def _cell(result: TaskResult | None) -> str:
    """Return a map cell: time to goal [s], or '-' with how the episode ended."""
    if result is None or result.episode is None:
        return '- (error)' if result is not None else ''
    episode = result.episode
    return f'{episode.time_to_goal_s:.2f}' if episode.reached else f'- ({episode.status})'


def lidar_failure_reason(episode: Any, scenario: Any) -> str:
    """
    Return why a lidar episode failed, in the terms of its perception.

    :func:`~ellipsoid_tools.paper_tables.diagnose` plus what the planner was given: the part hit
    (:data:`~ellipsoid_tools.closed_loop.CONTACT_KINDS`), how often the vehicle centre was
    inside an ellipse (an ellipse that bridged free space) overall and in the last
    :data:`RECENT_S`, and how much the ellipse count changed per frame (flicker).
    """
    inside = np.asarray(getattr(episode, 'inside_ellipse', np.zeros(0)), dtype=bool)
    recent = max(1, int(round(RECENT_S * episode.n_frames / max(episode.sim_time_s, 1e-9))))
    counts = np.asarray(episode.n_ellipses, dtype=float)
    flicker = float(np.mean(np.abs(np.diff(counts)))) if counts.size > 1 else 0.0
    parts = [diagnose(episode, scenario)]
    contact = getattr(episode, 'contact', '')
    if contact:
        parts.append(f'Contact: {CONTACT_KINDS.get(contact, contact)}.')
    bridged = np.asarray(getattr(episode, 'bridged_ellipses', np.zeros(0)), dtype=int)
    parts.append(f'Vehicle inside an ellipse in {int(inside.sum())}/{inside.size} frames '
                 f'({int(inside[-recent:].sum())} of the last {recent}), bridged ellipses '
                 f'shrunk to the vehicle in {int(np.sum(bridged > 0))} frames; ellipse count '
                 f'change {flicker:.2f} per frame.')
    return ' '.join(parts)


def failure_lines(lidar: list[TaskResult]) -> list[str]:
    """Return one bullet per lidar episode that did not reach the goal (or raised)."""
    lines = []
    for result in sorted(lidar, key=lambda r: (r.task.profile, r.task.seed, r.task.scenario)):
        label = f'{PROFILE_LABELS.get(result.task.profile, result.task.profile)}'
        if result.episode is None:
            lines.append(f'- {result.task.scenario} ({label}): error '
                         f"`{result.error.splitlines()[0] if result.error else '?'}`")
        elif not result.episode.reached:
            reason = lidar_failure_reason(result.episode, scenario_for(result.task))
            lines.append(f'- {result.task.scenario} ({label}): {reason}')
    return lines


def lidar_section(plan: PaperPlan, lidar: list[TaskResult],
                  map_results: list[TaskResult] | None = None) -> list[str]:
    """Return the report's "Lidar sensing" section (Markdown lines)."""
    if not lidar:
        return []
    seeds = sorted({r.task.seed for r in lidar if r.task.seed >= 0})
    lines = ['## Lidar sensing (ours, issue 16)', '',
             "The same closed loop with the sim's ray-cast lidar instead of every obstacle "
             f'point: {LIDAR_BEAMS} beams all round from the vehicle centre, range noise '
             f'{LIDAR_RANGE_NOISE_M} m, 10 m range, 20 Hz; perception `config/'
             f'{LIDAR_PERCEPTION_FILE}`; planner as in map sensing, '
             + ('without the CPU cap (`--deterministic`: only `max_iter` caps a solve, so '
                'the episodes do not depend on the load)' if plan.lidar_deterministic else
                f'IPOPT CPU cap {BENCH_MAX_CPU_TIME_S} s per solve (a loaded machine can change '
                'an episode)') + '. The lidar sees only the surfaces facing it, so walls '
             'and obstacles grow as the vehicle drives and hide each other.', '',
             '### Maps in lidar sensing — time to reach the goal [s]', '',
             *map_lines(plan, lidar), '',
             f'### Random suite in both sensing modes ({len(seeds)} lidar scenarios)', '',
             *sensing_lines(lidar, map_results or []), '']
    failures = failure_lines(lidar)
    lines += ['### Why lidar episodes did not reach the goal', '']
    lines += failures or ['Every lidar episode reached the goal.']
    return lines + ['']


def lidar_only(args: argparse.Namespace, plan: PaperPlan) -> Path:
    """Run the lidar part alone, write its report (``--out`` or :data:`LIDAR_ONLY_OUT`)."""
    started = time.perf_counter()
    commit = git_commit()
    out = Path(args.out or LIDAR_ONLY_OUT)
    out.parent.mkdir(parents=True, exist_ok=True)
    lidar = run_lidar(plan, args.jobs)
    profiles = ', '.join(p for p in plan.lidar_profiles if p in PROFILES) or DEFAULT_PROFILE
    options = (' --quick' if args.quick else '') + \
        (' --deterministic' if plan.lidar_deterministic else '')
    if not args.quick:
        options += f' --lidar-random {len(plan.lidar_seeds)} --lidar-profiles ' + \
            ' '.join(plan.lidar_profiles)
    header = ['# Results: the lidar closed loop (issue 16)', '',
              f'Generated by `ellipsoid-nav bench paper --lidar-only{options} --jobs {args.jobs}` '
              f'on {datetime.datetime.now().isoformat(timespec="seconds")} in '
              f'{(time.perf_counter() - started) / 60:.1f} min; profiles {profiles}.', '',
              f'- Machine: {machine_description()}', f'- Git commit: `{commit}`', '']
    out.write_text('\n'.join(header + lidar_section(plan, lidar)))
    return out
