"""
The MPC's plan steps: their lengths, the stage times, and plans moved between time grids.

The cost of a solve grows with the number of stages (IPOPT's KKT system, HPIPM's Riccati
recursion), not with the time the plan covers. ``plan_step_schedule`` decouples the plan's
steps from the control period ``dt``: e.g. ``[0.1] * 10`` plans the same 1 s in 10 stages,
``[0.05] * 4 + [0.1] * 8`` keeps the first steps at the control period and coarsens the late
ones. Every step is a whole number of control periods and each is discretised exactly (zero-
order hold of its own length, :func:`~ellipsoid_planner.point_mass.discrete_matrices`), so a
plan is exactly a piecewise-constant force on the control grid too: the MPC returns and keeps
its plans on that grid (:meth:`StepSchedule.to_grid`; the supervisor, the node and the tools
see ``dt`` steps as before), shifts its warm start by one control period inside a plan step
(:meth:`StepSchedule.shifted`) and starts from the rest of a followed plan
(:func:`sample_plan`). An empty schedule is ``horizon`` steps of ``dt``: the MPC as before.
"""
from __future__ import annotations

from typing import Sequence

from ellipsoid_planner.point_mass import discrete_matrices, N_INPUT
import numpy as np

_TIME_TOL = 1e-9   # [s] stage times from sums of steps are equal within this


def schedule_errors(schedule: Sequence[float], horizon: int, dt: float,
                    discretisation: str) -> list[str]:
    """
    Return why ``schedule`` is not a plan-step schedule of ``horizon`` steps ([] = it is).

    Each step must be a whole number of control periods ``dt`` (a plan is then exact on the
    control grid) and the discretisation exact (an Euler step is not two half steps).
    """
    if not schedule:
        return []
    errors = []
    if len(schedule) != horizon:
        errors.append(f'plan_step_schedule has {len(schedule)} steps, horizon is {horizon}')
    periods = np.asarray(schedule, dtype=float) / dt
    if np.any(np.abs(periods - np.round(periods)) > 1e-6) or np.any(np.round(periods) < 1):
        errors.append(f'plan_step_schedule {list(schedule)}: every step must be a whole '
                      f'number (>= 1) of dt = {dt} s')
    if discretisation != 'exact':
        errors.append("plan_step_schedule needs discretisation 'exact'")
    return errors


def sample_plan(times: np.ndarray, states: np.ndarray, forces: np.ndarray,
                query: np.ndarray, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return a plan's states at the ``query`` times and the force it holds from each.

    The plan holds ``forces[k]`` over ``[times[k], times[k + 1])`` (zero-order hold, exact:
    ``p + v τ + F τ² / 2m``, ``v + F τ / m``); past its end it rolls on with zero force (with
    the terminal set it is at rest there), before its start it is at its first state.

    :param times: (N+1,) the plan's stage times [s]; ``states`` (N+1, 4), ``forces`` (N, 2).
    :param query: (k,) times [s] on the same clock.
    :returns: (k, 4) states and (k, 2) forces [N] (zero past the end).
    """
    times, query = np.asarray(times, dtype=float), np.asarray(query, dtype=float)
    n = len(forces)
    step = np.clip(np.searchsorted(times, query + _TIME_TOL, side='right') - 1, 0, n)
    tau = np.maximum(query - times[step], 0.0)[:, None]                     # [s]
    held = np.concatenate([np.asarray(forces, dtype=float), np.zeros((1, N_INPUT))])[step]
    start = np.asarray(states, dtype=float)[step]
    position = start[:, 0:2] + start[:, 2:4] * tau + 0.5 * held * tau ** 2 / mass
    velocity = start[:, 2:4] + held * tau / mass
    return np.hstack([position, velocity]), held


class StepSchedule:
    """
    The plan's step lengths [s], stage times and per-step dynamics; the control grid.

    :param steps: (N,) step lengths [s], each a whole number of ``dt`` (:func:`schedule_errors`).
    :param dt: the control period [s].
    :param mass: the point mass [kg].
    """

    def __init__(self, steps: Sequence[float], dt: float, mass: float):
        self.steps = [float(h) for h in steps]
        self.dt, self.mass = dt, mass
        self.times = np.concatenate([[0.0], np.cumsum(self.steps)])          # (N+1,) [s]
        n_grid = int(round(self.times[-1] / dt))
        self.grid_times = np.arange(n_grid + 1) * dt                         # (M+1,) [s]

    @classmethod
    def uniform(cls, horizon: int, dt: float, mass: float) -> 'StepSchedule':
        """Return ``horizon`` steps of ``dt``: stage times ``i dt`` exactly, as before."""
        schedule = cls([dt] * horizon, dt, mass)
        schedule.times = np.arange(horizon + 1) * dt
        return schedule

    def matrices(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(A_d, B_d)`` of plan step ``step`` (exact zero-order hold of its length)."""
        return discrete_matrices(self.steps[step], self.mass, 'exact')

    def swept_step(self, step: int) -> float:
        """
        Return the step length [s] the swept term of the stage ending step ``step`` covers.

        The stage is the end of step ``step`` and the start of the next one: the longer of
        the two (the NLP's swept term uses the stage's velocity for both adjacent steps).
        """
        return max(self.steps[step:step + 2])

    def to_grid(self, states: np.ndarray, forces: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Return the plan on the control grid: (M+1, 4) states and (M, 2) forces (exact)."""
        grid_states, held = sample_plan(self.times, states, forces, self.grid_times,
                                        self.mass)
        return grid_states, held[:-1]

    def shifted(self, states: np.ndarray, forces: np.ndarray, shift: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """
        Return a plan moved ``shift`` [s] on (the warm start): its states and forces resampled.

        :returns: (N+1, 4) states, (N, 2) forces at the stage times ``times + shift`` of the
            old plan (zero force past its end), and the old row each new state row and each
            new stage row takes its multipliers from (the row at or before its time; for a
            uniform schedule shifted by one step that is
            :func:`~ellipsoid_planner.mpc_plan.shift_rows`).
        """
        query = self.times + shift
        new_states, held = sample_plan(self.times, states, forces, query, self.mass)
        n = len(self.steps)
        state_rows = np.clip(np.searchsorted(self.times, query + _TIME_TOL, side='right') - 1,
                             0, n)
        return new_states, held[:-1], state_rows, np.minimum(state_rows[:-1], n - 1)
