"""The MPC's smaller NLPs: the slot choice, the check of a plan, the re-solve, the warm shift."""
from dataclasses import replace

import casadi as ca
from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.mpc import MpcPlanner
from ellipsoid_planner.mpc_plan import shift_plan
from ellipsoid_planner.obstacle_slots import (grow_layout, guess_clearance, plan_levels,
                                              relevance_order, slot_count, violated)
from ellipsoid_planner.point_mass import discrete_matrices
import numpy as np
from numpy.testing import assert_allclose
import pytest

CONFIG = replace(PlannerConfig(), obstacle_slot_counts=[3, 6])   # smaller NLPs on (opt-in)
START = np.array([0.0, 0.0, 0.0, 0.0])
GOAL = np.array([6.0, 0.0])
CONSTRAINT_TOL = 1e-6      # IPOPT meets a constraint to ~1e-8 here


def disc(track_id: int, cx: float, cy: float, radius: float = 0.3) -> Track:
    """Return a still disc-shaped track."""
    return Track(id=track_id, stamp=0.0, cx=cx, cy=cy, r1=radius, r2=radius, theta=0.0)


def levels_of(planner: MpcPlanner, result, tracks) -> np.ndarray:
    """Return the (k, N) collision levels of a result's plan against every given track."""
    rows = planner._obstacle_rows(planner.select_tracks(START, tracks, 0.0))
    return plan_levels(result.trajectory, rows, planner.config.dt,
                       planner.config.swept_collision)


def test_the_slot_count_is_the_smallest_that_holds_the_needed_ellipses():
    assert slot_count(0, [3, 6], 12) == 3
    assert slot_count(3, [3, 6], 12) == 3
    assert slot_count(4, [6, 3], 12) == 6
    assert slot_count(7, [3, 6], 12) == 12
    assert slot_count(2, [12, 20], 12) == 12      # counts at or above the largest: ignored
    assert slot_count(2, [], 12) == 12


def test_a_layout_grows_by_the_missed_then_the_nearest_others():
    assert grow_layout([4, 1], [7], [1, 4, 2, 7, 0], 5) == [4, 1, 7, 2, 0]
    assert grow_layout([4, 1], [1], [1, 4, 2], 2) == [4, 1]


def test_clearance_of_a_guess_is_the_distance_to_the_moving_ellipse():
    """A disc of 0.5 m moving +x at 1 m/s; the guess stands 2 m ahead of its start."""
    rows = np.array([[0.0, 0.0, 0.5, 0.5, 0.0, 1.0, 0.0, 0.0],
                     [2.0, 0.0, 0.5, 0.5, 0.0, 0.0, 0.0, 0.0]])      # the second: on it
    trajectory = np.tile([2.0, 0.0, 0.0, 0.0], (11, 1))              # 10 steps of 0.1 s
    assert_allclose(guess_clearance(trajectory, rows, 0.1), [0.5, -0.5], atol=1e-9)
    order, needed = relevance_order(trajectory, rows, 0.1, 0.4)
    assert list(order) == [1, 0] and needed == 1


def test_the_check_uses_the_nlp_s_own_constraint():
    """plan_levels equals the NLP's collision rows (swept, moving, turning) at every stage."""
    planner = MpcPlanner(replace(CONFIG, max_ellipses=1, obstacle_slot_counts=[]))
    rng = np.random.default_rng(3)
    row = np.array([1.0, 2.0, 0.4, 1.5, 0.3, 0.5, -0.2, 0.7])
    trajectory = rng.normal(size=(planner.horizon + 1, 4)) * [2.0, 2.0, 5.0, 5.0]
    state, obs, slack = ca.SX.sym('x', 4), ca.SX.sym('obs', 9, 1), ca.SX.sym('s', 1)
    expected = []
    for i in range(1, planner.horizon + 1):
        row_fn = ca.Function('c', [state, obs, slack],
                             [planner._collision(state, obs, slack, i * planner.config.dt)])
        expected.append(float(row_fn(trajectory[i], np.append(row, 1.0), 0.0)))
    got = plan_levels(trajectory, row[None, :], planner.config.dt, True)
    assert_allclose(got[0], expected, rtol=1e-12)
    assert violated(trajectory, row[None, :], planner.config.dt, True)[0] == (min(expected) < 1)


def test_a_far_ellipse_stays_out_of_the_nlp_and_the_plan_is_the_full_nlp_s():
    near, far = disc(1, 3.0, 0.2), disc(2, 3.0, 6.0)
    tracks = [near, far] + [disc(10 + k, -5.0 - k, 8.0) for k in range(4)]
    small = MpcPlanner(replace(CONFIG, guide=False))
    full = MpcPlanner(replace(CONFIG, guide=False, obstacle_slot_counts=[]))
    reduced, whole = (p.solve(START, GOAL, tracks, 0.0) for p in (small, full))
    assert reduced.ok and whole.ok
    assert reduced.nlp_slots == 3 and reduced.resolves == 0 and whole.nlp_slots == 12
    assert reduced.n_obstacles_used == whole.n_obstacles_used == 6
    assert np.min(levels_of(small, reduced, tracks)) >= 1.0 - CONSTRAINT_TOL
    assert_allclose(reduced.trajectory, whole.trajectory, atol=2e-3)


def test_a_plan_that_breaks_a_left_out_ellipse_is_solved_again_with_it():
    """
    Solve again, with both discs, when the 1-slot NLP's plan cuts through the left-out one.

    Two discs in a row on the way: the first NLP holds the disc nearest to its guess and its
    plan cuts through the other; the check finds that and the 2-slot NLP, holding both, gives
    the plan, which meets both constraints.
    """
    config = replace(CONFIG, max_ellipses=2, obstacle_slot_counts=[1], relevance_distance=0.0,
                     guide=False)
    planner = MpcPlanner(config)
    tracks = [disc(1, 1.5, 0.0), disc(2, 3.5, 0.0)]
    result = planner.solve(START, GOAL, tracks, 0.0)
    assert result.ok
    assert result.resolves == 1 and result.nlp_slots == 2
    assert np.min(levels_of(planner, result, tracks)) >= 1.0 - CONSTRAINT_TOL
    assert result.max_slack < 1e-6


@pytest.mark.parametrize('counts', [[1], []])
def test_the_next_warm_solve_keeps_each_track_s_duals_whatever_its_slot(counts):
    """A warm start by track id: the same plan with or without smaller NLPs, solve after solve."""
    config = replace(CONFIG, max_ellipses=2, obstacle_slot_counts=counts, guide=False,
                     relevance_distance=0.5)
    planner = MpcPlanner(config)
    tracks = [disc(7, 2.0, 0.1), disc(8, 2.0, 5.0)]
    state = START.copy()
    a_d, b_d = discrete_matrices(config.dt, config.mass, config.discretisation)
    for step in range(5):
        result = planner.solve(state, GOAL, tracks, step * config.dt)
        assert result.ok
        assert np.min(levels_of(planner, result, tracks)) >= 1.0 - CONSTRAINT_TOL
        state = a_d @ state + b_d @ result.force
    assert planner._previous['guess']['slots'].keys() <= {7, 8}


def test_the_shifted_plan_ends_with_a_step_of_zero_force_that_meets_the_dynamics():
    a_d, b_d = discrete_matrices(0.05, 1.0, 'exact')
    rng = np.random.default_rng(0)
    forces = rng.uniform(-20.0, 20.0, size=(20, 2))
    states = [np.array([0.0, 0.0, 3.0, -1.0])]
    for force in forces:
        states.append(a_d @ states[-1] + b_d @ force)
    states = np.array(states)
    shifted_states, shifted_forces = shift_plan(states, forces, a_d)
    assert_allclose(shifted_states[:-1], states[1:])
    assert_allclose(shifted_forces[:-1], forces[1:])
    assert_allclose(shifted_forces[-1], 0.0)
    step = shifted_states[:-1] @ a_d.T + shifted_forces @ b_d.T
    assert_allclose(shifted_states[1:], step, atol=1e-12)     # every step meets the dynamics


@pytest.mark.parametrize('shift', ['zero_force', 'repeat'])
def test_the_warm_start_shift_is_the_configured_one(shift):
    """zero_force: the guess's last step has no force and meets the dynamics; repeat: before."""
    config = replace(CONFIG, warm_start_shift=shift, guide=False)
    planner = MpcPlanner(config)
    first = planner.solve(np.array([0.0, 0.0, 6.0, 0.0]), GOAL, [], 0.0)
    assert first.ok and np.any(np.abs(first.controls[-1]) > 1.0)    # the plan brakes at its end
    guess = planner._initial_guess(first.trajectory[1], GOAL, np.zeros((0, 8)))
    n = planner.horizon
    states = guess['x0'][:4 * (n + 1)].reshape(n + 1, 4)
    forces = guess['x0'][4 * (n + 1):].reshape(n, 2)
    if shift == 'zero_force':
        assert_allclose(forces[-1], 0.0)
        assert_allclose(states[-1], planner._a_d @ states[-2], atol=1e-12)
    else:
        assert_allclose(forces[-1], first.controls[-1])
        assert_allclose(states[-1], first.trajectory[-1])
