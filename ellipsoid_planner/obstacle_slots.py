"""
Which ellipses a solve's NLP holds: those near the plan, and the check that none was missed.

The MPC's cost per IPOPT iteration grows with its obstacle slots (each adds a slack and a
constraint row per stage to the KKT system), and most of Map-5's 12 ellipses are metres from
a 1 s plan. So the planner builds its NLP for a few slot counts (``obstacle_slot_counts`` and
``max_ellipses``) and solves the smallest one that holds every ellipse within
``relevance_distance`` of the solve's start guess (:func:`guess_clearance`,
:func:`slot_count`). A smaller NLP never drops an obstacle silently: its plan is checked against
every ellipse it left out (:func:`violated`, the NLP's own constraint with zero slack), and a
plan that breaks one is solved again with those ellipses added, up to the NLP that holds them
all. A plan that meets the left-out constraints is also a local solution of the whole NLP
(their multipliers are zero), so only the time changes.
"""
from __future__ import annotations

from typing import Sequence

from ellipsoid_planner.ellipse_geometry import signed_distance_local
from ellipsoid_planner.obstacles import collision_level
import numpy as np

# (cx, cy, r1, r2, theta, vx, vy, omega): an enlarged ellipse at the present (the NLP's slot
# columns without ``active``)
ROW_FIELDS = ('cx', 'cy', 'r1', 'r2', 'theta', 'vx', 'vy', 'omega')
# Bisection steps of the guess's clearances (the exact distance's default: 48). The clearances
# only rank the ellipses and meet the 1 m relevance distance: 24 steps (6e-8 of the root's
# bracket) gave the same order and counts on all 70 Map-5 replay solves, 0.98 -> 0.60 ms each.
CLEARANCE_BISECTION_STEPS = 24


def slot_count(needed: int, counts: Sequence[int], max_slots: int) -> int:
    """
    Return the smallest NLP size of ``counts`` (or ``max_slots``) that holds ``needed`` slots.

    Counts at or above ``max_slots`` are ignored: the largest NLP always has ``max_slots``.
    """
    fitting = [c for c in counts if needed <= c < max_slots]
    return min(fitting) if fitting else max_slots


def guess_clearance(trajectory: np.ndarray, rows: np.ndarray, dt: float) -> np.ndarray:
    """
    Return each ellipse's smallest signed distance [m] to the trajectory's stages (< 0: inside).

    :param trajectory: (N+1, 4) states ``[px, py, vx, vy]``, row i at ``i dt`` [m, m/s].
    :param rows: (k, 8) enlarged ellipses (:data:`ROW_FIELDS`) at the present, each moved to
        each stage's time with its velocity and turn rate.
    :param dt: the MPC step [s].
    """
    rows = np.asarray(rows, dtype=float).reshape(-1, len(ROW_FIELDS))
    if rows.shape[0] == 0:
        return np.zeros(0)
    t = np.arange(len(trajectory)) * dt                       # (N+1,) [s]
    cx = rows[:, 0:1] + rows[:, 5:6] * t                      # (k, N+1)
    cy = rows[:, 1:2] + rows[:, 6:7] * t
    theta = rows[:, 4:5] + rows[:, 7:8] * t
    points = np.broadcast_to(trajectory[None, :, 0:2], cx.shape + (2,))
    c, s = np.cos(theta), np.sin(theta)
    dx, dy = points[..., 0] - cx, points[..., 1] - cy
    local = np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)
    with np.errstate(invalid='ignore', divide='ignore'):
        distance = signed_distance_local(local, rows[:, 2:3], rows[:, 3:4],
                                         CLEARANCE_BISECTION_STEPS)
    # a point exactly at a centre has no closest boundary point (0 / 0): it is deep inside
    return np.where(np.isnan(distance), -np.inf, distance).min(axis=1)


def plan_levels(trajectory: np.ndarray, rows: np.ndarray, dt: float, swept: bool
                ) -> np.ndarray:
    """
    Return the (k, N) collision levels of the plan's stages 1..N (the NLP's rows; >= 1: clear).

    :param trajectory: (N+1, 4) the plan, row i at ``i dt``.
    :param rows: (k, 8) enlarged ellipses (:data:`ROW_FIELDS`) at the present.
    :param dt: the MPC step [s].
    :param swept: the NLP's ``swept_collision``.
    """
    rows = np.asarray(rows, dtype=float).reshape(-1, len(ROW_FIELDS))
    stages = np.asarray(trajectory, dtype=float)[1:]
    t = np.arange(1, len(stages) + 1)[None, :] * dt
    state = tuple(stages[None, :, k] for k in range(4))
    ellipse = tuple(rows[:, k:k + 1] for k in range(len(ROW_FIELDS)))
    return np.broadcast_to(collision_level(state, ellipse, t, dt, swept),
                           (rows.shape[0], len(stages)))


def violated(trajectory: np.ndarray, rows: np.ndarray, dt: float, swept: bool) -> np.ndarray:
    """Return the (k,) mask of ellipses whose constraint the plan breaks at some stage."""
    if np.asarray(rows).size == 0:
        return np.zeros(0, dtype=bool)
    return np.any(plan_levels(trajectory, rows, dt, swept) < 1.0, axis=1)


def relevance_order(trajectory: np.ndarray, rows: np.ndarray, dt: float,
                    relevance_distance: float) -> tuple[np.ndarray, int]:
    """
    Return the ellipses nearest to the guess first, and how many are within the distance.

    :returns: indices into ``rows`` by increasing :func:`guess_clearance`, and the number of
        them closer than ``relevance_distance`` [m] (they must be in the NLP).
    """
    clearance = guess_clearance(trajectory, rows, dt)
    order = np.argsort(clearance, kind='stable')
    return order, int(np.sum(clearance < relevance_distance))


def grow_layout(layout: Sequence[int], missed: Sequence[int], order: Sequence[int],
                count: int) -> list[int]:
    """
    Return the new NLP's ellipses: ``layout``, then ``missed``, then the nearest others.

    Free slots cost little more than empty ones, so they are filled in ``order`` (nearest to
    the guess first) up to ``count``.
    """
    chosen = list(layout) + [k for k in missed if k not in layout]
    for k in order:
        if len(chosen) >= count:
            break
        if k not in chosen:
            chosen.append(int(k))
    return chosen
