"""
What one ``ellipsoid-nav demo`` run saw (:class:`DemoResult`) and the lines it prints at the end.

The compute times come from the nodes' ``/diagnostics`` (``ellipsoid_nav.diagnostics``: the
perception's ``compute_ms_*`` over its recent frames, the planner's ``solve_ms_*`` over its
recent solves): the last status of each node in the recorded bag, or the last one the demo's
own subscription received when nothing was recorded.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import json
from pathlib import Path
from typing import Any

from ellipsoid_tools.timeline_plot import timeline_path


@dataclass
class DemoResult:
    """What the demo saw."""

    outcome: dict[str, Any] = field(default_factory=dict)
    status: str = 'unknown'
    bag_path: Path | None = None
    png_path: Path | None = None
    perception_ms: list[float] = field(default_factory=list)   # per-second last-frame samples
    perception_diag: dict[str, str] = field(default_factory=dict)   # last /diagnostics values
    planner_diag: dict[str, str] = field(default_factory=dict)      # last /diagnostics values
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    log_dir: Path | None = None
    loop_timing: str = ''       # run_measurements.LoopTiming.summary() of the recorded run
    cycle: str = ''             # demo_cycle.cycle_summary(): where a lockstep cycle went
    perception_config: str = ''  # the perception parameter file in config/ the run used
    planner_config: str = ''     # the planner parameter file the run used
    input_kind: str = 'clouds'   # what perception answered: 'clouds' or 'scans' (its input)
    error: str = ''
    wall_s: float = 0.0

    @property
    def reached(self) -> bool:
        """Return True when the sim reported ``reached``."""
        return self.status == 'reached'


def _float(values: dict[str, Any], *keys: str) -> float | None:
    """Return the first of ``keys`` in ``values`` that parses as a float, else None."""
    for key in keys:
        if key in values:
            try:
                return float(values[key])
            except (TypeError, ValueError):
                continue
    return None


def _p95(samples: list[float]) -> float | None:
    """Return the 95th percentile (nearest rank) of ``samples``, None when empty."""
    if not samples:
        return None
    ordered = sorted(samples)
    return ordered[min(len(ordered) - 1, int(round(0.95 * (len(ordered) - 1))))]


def loop_summary(outcome: dict[str, Any]) -> str:
    """Return how fast the loop ran (sim / wall time) and, in lockstep, how often it waited."""
    t, wall = _float(outcome, 't'), _float(outcome, 'wall_s')
    if t is None or not wall:
        return ''
    text = (f'{"lockstep" if outcome.get("lockstep") else "free run"}, {t / wall:.2f}x real '
            f'time ({t:.2f} s sim in {wall:.2f} s wall)')
    if outcome.get('lockstep'):
        text += (f', {int(outcome.get("lockstep_timeouts", 0))} lockstep timeouts, '
                 f'{float(outcome.get("lockstep_wait_s", 0.0)):.2f} s waiting for answers')
    return text


def _outcome_lines(result: DemoResult) -> list[str]:
    """Return the outcome, the episode time and clearance, the loop speed, the raw outcome."""
    o = result.outcome
    lines = [f'outcome: {result.status}' + (f' ({result.error})' if result.error else '')]
    t_goal = _float(o, 'time_to_goal_s', 'time_to_goal', 'sim_time_s', 't', 'time_s')
    clearance = _float(o, 'min_clearance_m', 'min_clearance')
    if t_goal is not None:
        lines.append(f'  time to goal: {t_goal:.2f} s (sim time)' if result.reached
                     else f'  episode time: {t_goal:.2f} s (sim time)')
    if clearance is not None:
        lines.append(f'  min clearance: {clearance:.3f} m')
    loop = loop_summary(o)
    if loop:
        lines.append(f'  loop: {loop}')
    if result.loop_timing:
        lines.append(f'  loop in the bag: {result.loop_timing}')
    if result.cycle:
        lines.append(f'  cycle in the bag: {result.cycle}')
    extra = {k: v for k, v in o.items() if k not in ('status',)}
    if extra:
        lines.append(f'  sim outcome: {json.dumps(extra, default=str)}')
    return lines


def _perception_line(result: DemoResult) -> str:
    """
    Return the perception's frames, skips and compute ms from its last ``/diagnostics``.

    ``clouds_skipped`` counts inputs replaced before they were processed, scans too: the line
    names what perception read (``input_kind``) and its config file.
    """
    pd = result.perception_diag
    if not pd:
        return '  perception: no /diagnostics received'
    med = _float(pd, 'compute_ms_median')
    p95 = _float(pd, 'compute_ms_p95')
    p95_text = f', p95 {p95:.1f}' if p95 is not None else ''
    sampled = _p95(result.perception_ms)
    if p95 is None and sampled is not None:
        p95_text = (f', p95 {sampled:.1f} (of {len(result.perception_ms)} once-a-second '
                    'samples of the last frame)')
    return (f'  perception (last /diagnostics): {pd.get("frames_processed", "?")} frames, '
            f'{pd.get("clouds_skipped", "?")} {result.input_kind} skipped, ms median '
            f'{med if med is not None else float("nan"):.1f}{p95_text} '
            f'(method {pd.get("method", "?")}{_config_text(result)})')


def _config_text(result: DemoResult) -> str:
    """Return ', perception_lidar.yaml' (the file the run used), '' when unknown."""
    return f', {result.perception_config}' if result.perception_config else ''


def _planner_line(result: DemoResult) -> str:
    """Return the planner's solves, failures and solve ms from its last ``/diagnostics``."""
    qd = result.planner_diag
    if not qd:
        return '  MPC: no planner /diagnostics received'
    med = _float(qd, 'solve_ms_median', 'mpc_ms_median', 'compute_ms_median')
    p95 = _float(qd, 'solve_ms_p95', 'mpc_ms_p95', 'compute_ms_p95')
    solves = qd.get('solves', qd.get('solves_total', '?'))
    return (f'  MPC (last /diagnostics): {solves} solves, {qd.get("failures", "?")} failures, '
            f'ms median {med if med is not None else float("nan"):.1f}'
            + (f', p95 {p95:.1f}' if p95 is not None else '') + ' (recent solves'
            + (f', {result.planner_config}' if result.planner_config else '') + ')')


def format_report(result: DemoResult) -> str:
    """Return the lines the demo prints at the end."""
    lines = _outcome_lines(result)
    lines += [_perception_line(result), _planner_line(result)]
    if result.bag_path is not None:
        lines.append(f'  bag: {result.bag_path}')
    if result.png_path is not None:
        timeline = timeline_path(result.png_path)
        lines.append(f'  figure: {result.png_path}'
                     + (f', track timeline: {timeline}' if timeline.is_file() else ''))
    lines.append(f'  node exit codes: {result.exit_codes}; wall {result.wall_s:.1f} s; '
                 f'logs {result.log_dir}')
    return '\n'.join(lines)
