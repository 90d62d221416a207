"""
Numbers -> Markdown tables for the ``bench paper`` report (no running, no figures).

Each function takes finished episodes or :class:`~ellipsoid_tools.paper_tasks.TaskResult` s and
returns Markdown lines: Table II and its supporting table, the baseline parameter searches, the
Map-2 motion errors, the compute times, the random suite, and why an episode failed.
"""
from __future__ import annotations

from typing import Any

from ellipsoid_planner.limits import bang_bang_time
from ellipsoid_tools.paper_tasks import (PROFILE_LABELS, PROFILES, scenario_for, TABLE_MAPS, Task,
                                         TaskResult, time_ratio)
from ellipsoid_tools.paper_tuning import LABELS
import numpy as np

PAPER_TABLE: dict[str, tuple[str, str, str, str]] = {   # Table II of the paper [s]
    'vbgmm': ('0.96', '1.24', '1.32', '3.9'),
    'spectral': ('0.9', '1.24', '-', '-'),
    'dbscan': ('1.08', '1.79', '-', '-'),
    'affinity': ('0.92', '1.48', '-', '-'),
    'kmeans': ('0.98', '-', '-', '-'),
    'meanshift': ('0.97', '-', '-', '-'),
    'hierarchical': ('0.97', '-', '-', '-'),
}
ERROR_FRAMES: tuple[int, ...] = (1, 3, 5, 10)


def fmt(value: float, digits: int = 2) -> str:
    """Return ``value`` with ``digits`` decimals, '-' when missing or not finite."""
    return '-' if value is None or not np.isfinite(value) else f'{value:.{digits}f}'


def finite_median(values: Any) -> float:
    """Return the median of the finite values (nan when there are none)."""
    if values is None:
        return float('nan')
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.median(values)) if values.size else float('nan')


def _finite_max(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(values.max()) if values.size else float('nan')


def cell_text(episode: Any) -> str:
    """Return a Table II cell: time to goal [s], or '-' with the reason."""
    if episode is None:
        return '- (error)'
    if episode.reached:
        return f'{episode.time_to_goal_s:.2f}'
    return f'- ({episode.status})'


def table_two(results: dict[tuple[str, str], TaskResult], maps: tuple[str, ...],
              methods: list[str]) -> list[str]:
    """Return Table II (ours vs paper) and the supporting table as Markdown lines."""
    head = '| Method | ' + ' | '.join(f'{m} ours / paper' for m in maps) + ' |'
    lines = [head, '|' + '---|' * (len(maps) + 1)]
    for method in methods:
        cells = []
        for m in maps:
            result = results.get((m, method))
            paper = PAPER_TABLE.get(method, ('',) * 4)[TABLE_MAPS.index(m)] \
                if m in TABLE_MAPS else ''
            cells.append(f'{cell_text(result.episode if result else None)} / {paper}')
        lines.append(f'| {LABELS[method]} | ' + ' | '.join(cells) + ' |')
    lines += ['', 'Per cell: minimum clearance [m] · perception median ms · ellipses median '
                  '(expected) · MPC solves not ok.', '',
              '| Method | ' + ' | '.join(maps) + ' |', '|' + '---|' * (len(maps) + 1)]
    for method in methods:
        cells = []
        for m in maps:
            result = results.get((m, method))
            ep = result.episode if result else None
            if ep is None:
                cells.append('-')
                continue
            s = ep.summary()
            cells.append(f'{fmt(ep.min_clearance_m)} · {fmt(s["perception_ms_median"], 1)} · '
                         f'{fmt(s["ellipses_median"], 0)} · {s["mpc_failures"]}')
        lines.append(f'| {LABELS[method]} | ' + ' | '.join(cells) + ' |')
    return lines


def tuning_section(results: dict[tuple[str, str], TaskResult], maps: tuple[str, ...]
                   ) -> list[str]:
    """Return the per-map baseline parameter searches and the chosen values."""
    lines = []
    for m in maps:
        rows = []
        for (name, method), result in sorted(results.items()):
            if name != m or not result.tuning:
                continue
            for row in result.tuning:
                params = ', '.join(f'{k}={v}' for k, v in row.params.items()) or '(none)'
                mark = '**chosen**' if row.chosen else ''
                rows.append(f'| {LABELS[method]} | {params} | {row.coverage:.3f} | '
                            f'{row.area_ratio:.2f} | {row.ellipses:.1f} | {row.ms:.1f} | {mark} |')
        if rows:
            lines += [f'**{m}**', '', '| method | candidate | coverage (min) | area / true | '
                                      'ellipses | ms | |', '|---|---|---|---|---|---|---|',
                      *rows, '']
    return lines


def motion_error_lines(episode: Any) -> tuple[list[str], bool]:
    """Return the Map-2 error table (frames 1, 3, 5, 10) and whether the target is met."""
    err_v, err_w = episode.frame_velocity_errors('mean')
    max_v, max_w = episode.frame_velocity_errors('max')
    lines = ['| after frame | mean ‖v̂−v‖ [m/s] | max ‖v̂−v‖ | mean ‖ω̂−ω‖ [rad/s] | max ‖ω̂−ω‖ |',
             '|---|---|---|---|---|']
    for k in ERROR_FRAMES:
        if k <= episode.n_frames:
            i = k - 1
            lines.append(f'| {k} | {fmt(err_v[i], 3)} | {fmt(max_v[i], 3)} | '
                         f'{fmt(err_w[i], 3)} | {fmt(max_w[i], 3)} |')
    window = slice(4, episode.n_frames)  # from frame 5 on
    met = bool(episode.n_frames >= 5 and np.nanmax(max_v[window]) < 0.3
               and np.nanmax(max_w[window]) < 0.15) if episode.n_frames >= 5 else False
    return lines, met


def compute_lines(episodes: dict[str, Any]) -> list[str]:
    """Return the per-map perception (median, p95, stages) and MPC table."""
    stages = ('clustering', 'mvee', 'refinement', 'tracking')
    lines = ['| map | points | frames | perception median ms | p95 ms | ' +
             ' | '.join(f'{s} median' for s in stages) + ' | background max ms | '
             'MPC median ms | MPC p95 ms |',
             '|' + '---|' * (9 + len(stages) - 1)]
    for name, ep in episodes.items():
        s = ep.summary()
        stage_cells = ' | '.join(fmt(finite_median(ep.perception_stages.get(st)), 2)
                                 for st in stages)
        background = np.asarray(ep.perception_stages.get('background', [np.nan]), dtype=float)
        lines.append(f'| {name} | {int(np.median(ep.n_points))} | {ep.n_frames} | '
                     f'{fmt(s["perception_ms_median"])} | {fmt(s["perception_ms_p95"])} | '
                     f'{stage_cells} | {fmt(_finite_max(background))} | '
                     f'{fmt(s["mpc_ms_median"])} | {fmt(s["mpc_ms_p95"])} |')
    return lines


def random_lines(results: list[TaskResult], methods: list[str]) -> list[str]:
    """Return the random-suite table: success rate, collisions, timeouts, median time."""
    lines = ['| Method | scenarios | success | collided | timeout | errors | median time to goal '
             '[s] | median min clearance [m] | perception median ms |',
             '|---|---|---|---|---|---|---|---|---|']
    for method in methods:
        mine = [r for r in results if r.task.method == method]
        episodes = [r.episode for r in mine if r.episode is not None]
        n = len(mine)
        reached = [e for e in episodes if e.reached]
        collided = sum(e.status == 'collided' for e in episodes)
        timeout = sum(e.status == 'timeout' for e in episodes)
        errors = n - len(episodes)
        ttg = finite_median([e.time_to_goal_s for e in reached])
        clearance = finite_median([e.min_clearance_m for e in episodes])
        ms = finite_median([finite_median(e.perception_ms) for e in episodes])
        rate = 100.0 * len(reached) / n if n else float('nan')
        lines.append(f'| {LABELS[method]} | {n} | {fmt(rate, 0)} % | {collided} | {timeout} | '
                     f'{errors} | {fmt(ttg)} | {fmt(clearance)} | {fmt(ms, 1)} |')
    return lines


def profile_table(by_profile: dict[str, dict[str, Any]],
                  free_space: dict[str, dict[str, float]], maps: tuple[str, ...]) -> list[str]:
    """
    Return Table II of *ours* for every planner profile side by side, against the bound.

    Per map: the start-goal distance, the bang-bang bound
    (:func:`ellipsoid_planner.limits.bang_bang_time`), then per profile the time to goal with
    its ratio to the bound and the same start and goal with no obstacles, then the paper's time.
    """
    head = '| Map | start-goal [m] | bound [s] | ' + ' | '.join(
        f'{PROFILE_LABELS[p]} [s] (ratio) | {PROFILE_LABELS[p]} free space [s] (ratio)'
        for p in PROFILES) + " | paper's Table II [s] |"
    lines = [head, '|' + '---|' * (4 + 2 * len(PROFILES))]
    for m in maps:
        scenario = scenario_for(Task(m, 'vbgmm'))
        bound = bang_bang_time(scenario.start, scenario.goal)
        distance = float(np.hypot(*(np.asarray(scenario.goal) - np.asarray(scenario.start))))
        cells = []
        for profile in PROFILES:
            episode = by_profile.get(profile, {}).get(m)
            free = free_space.get(profile, {}).get(m, float('nan'))
            cells.append(f'{cell_text(episode)} ({fmt(time_ratio(episode, scenario))})')
            cells.append(f'{fmt(free)} ({fmt(free / bound)})')
        lines.append(f'| {m} | {distance:.1f} | {bound:.2f} | ' + ' | '.join(cells)
                     + f" | {PAPER_TABLE['vbgmm'][TABLE_MAPS.index(m)]} |")
    return lines


def ratio_lines(results: list[TaskResult]) -> list[str]:
    """
    Return the random suite of *ours* per planner profile: outcomes and time / bound ratios.

    The ratio is time to goal / the bang-bang bound of the scenario's start-goal move, over the
    episodes that reached the goal (p10 / median / p90 / max).
    """
    lines = ['| Profile | scenarios | success | collided | timeout | ratio p10 | ratio median | '
             'ratio p90 | ratio max | median min clearance [m] |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for profile in PROFILES:
        mine = [r for r in results if r.task.method == 'vbgmm' and r.task.profile == profile]
        episodes = [r.episode for r in mine if r.episode is not None]
        ratios = np.array([time_ratio(r.episode, scenario_for(r.task)) for r in mine])
        ratios = ratios[np.isfinite(ratios)]
        n = len(mine)
        rate = 100.0 * len(ratios) / n if n else float('nan')
        quantiles = (np.percentile(ratios, [10, 50, 90, 100]) if ratios.size
                     else [float('nan')] * 4)
        lines.append(
            f'| {PROFILE_LABELS[profile]} | {n} | {fmt(rate, 0)} % | '
            f"{sum(e.status == 'collided' for e in episodes)} | "
            f"{sum(e.status == 'timeout' for e in episodes)} | "
            + ' | '.join(fmt(q) for q in quantiles)
            + f' | {fmt(finite_median([e.min_clearance_m for e in episodes]))} |')
    return lines


def random_failure_lines(results: list[TaskResult], methods: list[str]) -> list[str]:
    """Return, per method, the seeds that did not reach the goal and how they ended."""
    lines = []
    for method in methods:
        failed = [f'{r.task.seed} ({r.episode.status if r.episode else "error"})'
                  for r in results if r.task.method == method
                  and (r.episode is None or not r.episode.reached)]
        if failed:
            lines.append(f'- {LABELS[method]}: ' + ', '.join(failed))
    return lines


def diagnose(episode: Any, scenario: Any) -> str:
    """Return a one-paragraph account of why an episode did not reach the goal."""
    s = episode.summary()
    failed = int(np.sum(~episode.mpc_ok)) if episode.mpc_ok.size else 0
    statuses = sorted({st for st, ok in zip(episode.mpc_status, episode.mpc_ok) if not ok})
    uncovered = int(np.sum(episode.coverage < 1.0))
    end = episode.trajectory[-1]
    goal_dist = float(np.hypot(end[1] - scenario.goal[0], end[2] - scenario.goal[1]))
    return (f'{episode.scenario} / {LABELS.get(episode.method, episode.method)}: '
            f'**{episode.status}** at t = {episode.sim_time_s:.2f} s, {goal_dist:.2f} m from the '
            f'goal; min clearance {episode.min_clearance_m:.3f} m; ellipses median '
            f'{fmt(s["ellipses_median"], 0)} (expected {scenario.expected_ellipses}); '
            'frames with '
            f'coverage < 1: {uncovered}/{episode.n_frames} (min {s["coverage_min"]:.3f}); MPC '
            f'solves not ok: {failed}/{len(episode.mpc_ok)} {statuses if statuses else ""}.')


def seed_line(result: TaskResult) -> str:
    """Return one line for a random-suite episode: status, times, clearance, MPC health."""
    episode = result.episode
    if episode is None:
        return f'{result.task.seed} {result.task.method}: error {result.error.splitlines()[0]}'
    failed = int(np.sum(~episode.mpc_ok)) if episode.mpc_ok.size else 0
    slack = float(np.nanmax(episode.mpc_max_slack)) if episode.mpc_max_slack.size else 0.0
    return (f'{result.task.seed} {result.task.method:<12} {episode.status:<8} '
            f't = {episode.sim_time_s:5.2f} s  min clearance {episode.min_clearance_m:6.3f} m  '
            f'MPC not ok {failed}/{len(episode.mpc_ok)}  max slack {slack:.2f}  '
            f'wall {episode.wall_s:.1f} s')
