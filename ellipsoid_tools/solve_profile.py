"""
Where an MPC solve's time goes: ``python -m ellipsoid_tools.solve_profile``.

The Map-5 closed loop's solves are recorded once (deterministic, the default planner, as
:mod:`ellipsoid_tools.solver_bench` does) and replayed, interleaved solve by solve in one
process, through one planner per arm (``--arms ipopt,scp-slots-3-6-plan-10x0.05-5x0.1``: the
arms of :data:`ellipsoid_tools.solver_bench.ARMS`). Each replayed planner's parts are timed in
CPU time (``time.process_time``; the machine is shared, so compare arms of one run):

- ``guide``: the guide (grid, search, virtual goal), ``select``: the track selection;
- ``nlp``: the solver calls, split into ``evals`` (the NLP's function evaluations: IPOPT's
  ``t_proc_nlp_*``, the SCP's QP data and merit functions) and ``qp`` (the SCP's HPIPM calls),
  the rest of ``nlp`` being the solver itself (IPOPT + MUMPS, or the SCP's Python);
- ``other``: everything else in ``solve()`` (parameters, guesses, checks, conversions);
- ``runs``: solver calls per solve (more than one: a re-solve with ellipses a smaller NLP's
  plan broke, or the retry from the guide path).

Printed per arm and part: median / p95 ms over the solves (each part's own percentiles, so
the parts' medians need not add up to the total's).
"""
from __future__ import annotations

import argparse

from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.mpc import MpcPlanner
from ellipsoid_planner.solver_scp import ScpSolver
from ellipsoid_tools.perception_profile import StageTimer
from ellipsoid_tools.solver_bench import arm_config, record_solves
import numpy as np

PARTS = ('total', 'guide', 'select', 'nlp', 'evals', 'qp', 'other', 'runs')
_IPOPT_EVALS = ('nlp_f', 'nlp_g', 'nlp_grad_f', 'nlp_jac_g', 'nlp_grad', 'nlp_hess_l')


def _add(clock: StageTimer, part: str, amount: float) -> None:
    """Add ``amount`` (ms, or a count for ``runs``) to ``part`` of the present solve."""
    clock.frame[part] = clock.frame.get(part, 0.0) + amount


class _TimedSolver:
    """A solver proxy: its calls count as ``nlp`` and IPOPT's evaluation times as ``evals``."""

    def __init__(self, solver, clock: StageTimer):
        self._solver, self._clock = solver, clock
        self._call = clock.wrap('nlp', solver)
        if isinstance(solver, ScpSolver):
            solver._qp_data = clock.wrap('evals', solver._qp_data)
            solver._values = clock.wrap('evals', solver._values)
            solver._qp = _TimedQp(solver._qp, clock)

    def __call__(self, **kwargs):
        """Run the solver; count the call."""
        _add(self._clock, 'runs', 1.0)
        try:
            return self._call(**kwargs)
        finally:
            if not isinstance(self._solver, ScpSolver):
                stats = self._solver.stats()
                _add(self._clock, 'evals', 1e3 * sum(stats.get(f't_proc_{name}', 0.0)
                                                     for name in _IPOPT_EVALS))

    def stats(self) -> dict:
        """Return the solver's statistics."""
        return self._solver.stats()


class _TimedQp:
    """A casadi conic proxy whose calls count as ``qp``."""

    def __init__(self, qp, clock: StageTimer):
        self._qp, self._call = qp, clock.wrap('qp', qp)

    def __call__(self, **kwargs):
        """Solve the QP."""
        return self._call(**kwargs)

    def stats(self) -> dict:
        """Return the QP solver's statistics."""
        return self._qp.stats()


def instrument(planner: MpcPlanner) -> StageTimer:
    """Wrap ``planner``'s guide, selection and solvers with CPU timers [ms]; return the clock."""
    clock = StageTimer('cpu')
    planner._guided_goal = clock.wrap('guide', planner._guided_goal)
    planner.select_tracks = clock.wrap('select', planner.select_tracks)
    planner._solvers = {count: tuple(None if solver is None else _TimedSolver(solver, clock)
                                     for solver in pair)
                        for count, pair in planner._solvers.items()}
    return clock


def profile(calls: list[tuple], configs: dict[str, PlannerConfig]) -> dict[str, dict]:
    """Replay ``calls`` through one instrumented planner per config; return ms per part."""
    planners = {name: MpcPlanner(cfg) for name, cfg in configs.items()}
    clocks = {name: instrument(planner) for name, planner in planners.items()}
    rows = {name: {part: [] for part in PARTS} for name in configs}
    for state, goal, tracks, t_now in calls:
        for name, planner in planners.items():
            clock = clocks[name]
            clock.frame = {}
            clock.wrap('total', planner.solve)(state, goal, tracks, t_now)
            parts = clock.frame
            parts['other'] = parts['total'] - sum(parts.get(key, 0.0)
                                                  for key in ('guide', 'select', 'nlp'))
            for part in PARTS:
                rows[name][part].append(parts.get(part, 0.0))
    return {name: {part: np.array(values) for part, values in row.items()}
            for name, row in rows.items()}


def table(rows: dict[str, dict]) -> list[str]:
    """Return the printed table: one line per arm, median / p95 per part."""
    lines = ['arm' + ' ' * 37 + ''.join(f'{part:>14s}' for part in PARTS)]
    for name, row in rows.items():
        cells = ''.join(f'{np.median(row[part]):6.2f}/{np.percentile(row[part], 95):6.2f} '
                        for part in PARTS)
        lines.append(f'{name:40s}{cells}')
    return lines


def main(argv: list[str] | None = None) -> None:
    """Record the scenario's solves, replay them through each arm, print the parts."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--scenario', default='map-5')
    parser.add_argument('--arms', default='ipopt,scp-slots-3-6-plan-10x0.05-5x0.1')
    parser.add_argument('--rounds', type=int, default=1,
                        help='replays of the recorded solves (fresh planners each round)')
    args = parser.parse_args(argv)
    calls, config, episode = record_solves(args.scenario, PlannerConfig())
    print(f'{args.scenario}: {len(calls)} solves recorded, episode {episode.status}; '
          'CPU ms median/p95 per part')
    configs = {name: arm_config(config, name) for name in args.arms.split(',')}
    for _ in range(args.rounds):
        for line in table(profile(calls, configs)):
            print(line, flush=True)


if __name__ == '__main__':
    main()
