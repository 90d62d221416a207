"""
What an MPC solve returns and keeps: the result, the last plan, one IPOPT attempt, the shift.

Split from :mod:`ellipsoid_planner.mpc` (which builds and runs the NLP) so that the supervisor
and the tools can read a plan without the solver, and the warm start's shift is one small,
tested function (:func:`shift_plan`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math

from ellipsoid_planner.point_mass import N_INPUT
import numpy as np


@dataclass
class MpcResult:
    """One solve: the first force to apply and the predicted trajectory, never NaN."""

    force: np.ndarray              # (2,) [N] in the fixed frame
    trajectory: np.ndarray         # (N+1, 4) predicted [px, py, vx, vy]
    status: str                    # 'ok' or 'brake: <why>'
    ok: bool
    solve_ms: float                # wall time of the whole solve() call [ms]
    iterations: int = 0
    n_obstacles_used: int = 0
    solver_status: str = ''        # IPOPT's return_status ('' when IPOPT did not run)
    max_slack: float = 0.0         # largest collision slack used (0 = constraints met)
    controls: np.ndarray = field(default_factory=lambda: np.zeros((0, N_INPUT)))  # (N, 2) [N]
    goal_used: np.ndarray = field(default_factory=lambda: np.zeros(2))  # goal the NLP tracked
    guide_engaged: bool = False    # the guide replaced the goal by a virtual one
    nlp_slots: int = 0             # obstacle slots of the NLP whose plan was used
    resolves: int = 0              # solves again with ellipses the smaller NLP's plan broke


@dataclass(frozen=True)
class LastPlan:
    """
    The last successful plan, kept through failed solves for the supervisor to follow.

    A failed solve forgets the warm start (the next solve starts cold) but not this: the plan
    was checked against the obstacles' predicted motion and, with ``terminal_speed`` 0, ends
    at rest, so its rest is a safe command while it lasts
    (:func:`ellipsoid_planner.supervisor.supervise`, ``failure_action``).
    """

    t_solved: float          # the ``t_now`` it was solved for [s]
    goal: np.ndarray         # (2,) the goal ``solve`` was given [m] (before window and guide)
    trajectory: np.ndarray   # (N+1, 4) predicted [px, py, vx, vy], row i at t_solved + i dt
    controls: np.ndarray     # (N, 2) forces [N], row i held over [t_solved + i dt, + dt)
    dt: float                # the plan's step [s]
    max_slack: float = 0.0   # its largest collision slack (0: every ellipse constraint met)


@dataclass
class Attempt:
    """One IPOPT run inside a solve."""

    error: str = ''
    solver_status: str = ''
    iterations: int = 0
    w: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lam_x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lam_g: np.ndarray = field(default_factory=lambda: np.zeros(0))
    finite: bool = False
    usable: bool = False
    cost: float = math.inf
    max_slack: float = 0.0
    layout: list[int] = field(default_factory=list)   # the ellipses (indices) in the slots
    n_slots: int = 0                                  # the NLP's obstacle slots
    resolves: int = 0


def shift_rows(rows: np.ndarray) -> np.ndarray:
    """Drop the first stage and repeat the last one (the shifted warm start)."""
    return np.concatenate([rows[1:], rows[-1:]], axis=0)


def shift_plan(states: np.ndarray, forces: np.ndarray, a_d: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return a plan shifted one step: its new last step has zero force from its last state.

    :param states: (N+1, 4) the plan's states; ``forces``: (N, 2) its forces [N].
    :param a_d: the discrete state matrix (zero force: ``x' = A_d x``).
    """
    shifted_forces = np.concatenate([forces[1:], np.zeros((1, forces.shape[1]))])
    shifted_states = np.concatenate([states[1:], (a_d @ states[-1])[None, :]])
    return shifted_states, shifted_forces
