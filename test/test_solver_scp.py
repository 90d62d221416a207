"""
The SCP path of the MPC (``solver: scp``): IPOPT's plan from convex QPs, failures not ok.

Each SCP iteration solves a convex QP (the cost's Hessian, the linearised rows), so on a small
problem it must reach IPOPT's optimum: the first force within a solver tolerance and a plan
that meets the dynamics and the nonlinear constraints. Every result it cannot certify (a QP
failure, the CPU cap, a violated row, an unconverged plan leaning on its slacks) must come
back as ``ok=False`` with the brake, so the supervisor's fallback applies.
"""
from dataclasses import replace
from pathlib import Path

import casadi as ca
from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.mpc import MpcPlanner
from ellipsoid_planner.point_mass import brake_command
from ellipsoid_planner.solver_fatrop import CPU_CAP, INFEASIBLE, SOLVED
from ellipsoid_planner.solver_scp import ACCEPTABLE, ScpSolver, SLACK_UNCONVERGED
import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
DEFAULT = replace(PlannerConfig.from_yaml(REPO / 'config' / 'planner.yaml'), max_cpu_time=1e3,
                  solver='ipopt')
SCP = replace(DEFAULT, solver='scp')
STATE = np.array([0.0, 0.0, 3.0, -1.0])      # [m, m/s]
GOAL = np.array([8.0, 0.0])                   # [m]
OBSTACLE = Track(id=1, stamp=0.0, cx=4.0, cy=0.0, r1=0.5, r2=1.0, theta=1.0)
FORCE_TOL = 0.05   # [N] of 20: both stop near the same optimum (tol 1e-4, step 1e-3)


@pytest.fixture(scope='module')
def solved():
    """Return IPOPT's and the SCP's result of the same solve, and both planners."""
    ipopt_planner, planner = MpcPlanner(DEFAULT), MpcPlanner(SCP)
    ipopt = ipopt_planner.solve(STATE, GOAL, [OBSTACLE], t_now=0.0)
    return ipopt, planner.solve(STATE, GOAL, [OBSTACLE], t_now=0.0), planner, ipopt_planner


def _levels(planner, trajectory) -> list[float]:
    r1, r2 = planner.enlarged_axes(OBSTACLE.r1, OBSTACLE.r2)
    return [ellipse_level(px, py, OBSTACLE.cx, OBSTACLE.cy, r1, r2, OBSTACLE.theta)
            for px, py in trajectory[1:, 0:2]]


def test_scp_gives_ipopts_first_force_and_a_feasible_plan(solved):
    ipopt, scp, planner, _ = solved
    assert ipopt.ok and scp.ok, scp.status
    assert scp.solver_status == SOLVED and scp.iterations <= SCP.scp_max_iter
    assert np.max(np.abs(scp.force - ipopt.force)) <= FORCE_TOL
    assert np.max(np.abs(scp.trajectory - ipopt.trajectory)) <= 0.01     # [m, m/s]
    assert scp.max_slack <= 1e-4
    x, u = scp.trajectory, scp.controls
    assert np.max(np.abs(x[1:] - (x[:-1] @ planner._a_d.T + u @ planner._b_d.T))) <= 1e-6
    assert np.all(np.abs(u) <= SCP.u_max + 1e-6)
    assert np.all(np.abs(x[:, 2:]) <= SCP.v_max + 1e-6)
    assert min(_levels(planner, x)) >= 1.0 - 1e-4


def test_the_warm_solve_after_it_matches_ipopts_warm_solve(solved):
    ipopt, scp, planner, ipopt_planner = solved
    again = planner.solve(scp.trajectory[1], GOAL, [OBSTACLE], t_now=SCP.dt)
    reference = ipopt_planner.solve(ipopt.trajectory[1], GOAL, [OBSTACLE], t_now=SCP.dt)
    assert again.ok and reference.ok, again.status
    assert np.max(np.abs(again.force - reference.force)) <= FORCE_TOL
    assert np.max(np.abs(again.trajectory - reference.trajectory)) <= 0.01


def _is_brake(result, config) -> bool:
    expected = brake_command(STATE, config.dt, config.mass, config.u_max)
    return (not result.ok) and bool(np.allclose(result.force, expected))


def test_a_solve_over_its_cpu_time_is_a_failed_solve():
    config = replace(SCP, max_cpu_time=1e-6)
    result = MpcPlanner(config).solve(STATE, GOAL, [OBSTACLE], t_now=0.0)
    assert _is_brake(result, config), result.status
    assert result.solver_status == CPU_CAP and 'solver failed' in result.status


def test_a_capped_plan_that_is_feasible_without_slack_is_used():
    """One QP from the cold guess: the rows hold, not converged: a real-time-iteration plan."""
    config = replace(SCP, scp_max_iter=1)
    planner = MpcPlanner(config)
    result = planner.solve(STATE, GOAL, [OBSTACLE], t_now=0.0)
    assert result.ok and result.solver_status == ACCEPTABLE, result.solver_status
    assert result.iterations == 1 and result.max_slack <= config.scp_unconverged_max_slack
    assert min(_levels(planner, result.trajectory)) >= 1.0 - 1e-4


def test_an_unconverged_plan_with_slack_fails_where_the_converged_one_is_used():
    """An ellipse next to the start: every plan needs slack; only a converged one may."""
    next_to_start = Track(id=1, stamp=0.0, cx=1.0, cy=-0.3, r1=0.6, r2=0.6, theta=0.0)
    capped = replace(SCP, scp_max_iter=1, scp_unconverged_max_slack=0.0)
    result = MpcPlanner(capped).solve(STATE, GOAL, [next_to_start], t_now=0.0)
    assert _is_brake(result, capped) and result.solver_status == SLACK_UNCONVERGED
    converged = MpcPlanner(SCP).solve(STATE, GOAL, [next_to_start], t_now=0.0)
    assert converged.ok and converged.solver_status == SOLVED and converged.max_slack > 0.1


def test_a_result_that_breaks_a_constraint_is_not_certified():
    planner = MpcPlanner(SCP)
    for solver in (planner._cold_solver, planner._warm_solver):
        solver._feasibility_tol = -1.0     # nothing meets it: the check must reject
    result = planner.solve(STATE, GOAL, [OBSTACLE], t_now=0.0)
    assert _is_brake(result, SCP) and result.solver_status == INFEASIBLE


def _one_variable_solver(line_search: int) -> ScpSolver:
    """Return an SCP of ``min x^2 s.t. x >= 1`` (its row written as g = x)."""
    x = ca.SX.sym('x')
    nlp = {'x': x, 'p': ca.SX.sym('p', 0), 'f': x ** 2, 'g': x}
    options = {'qpsol': 'qpoases', 'max_iter': 20, 'step_tol': 1e-6,
               'proximal_weight': 1e-4, 'line_search': line_search,
               'unconverged_max_slack': 0.0}
    return ScpSolver('one', nlp, np.array([0]), [], options, 1e3, 1e-6)


@pytest.mark.parametrize('step, length', [(-1.0, 1.0), (-3.0, 0.5)])
def test_a_step_that_raises_the_l1_merit_is_halved(step, length):
    """From x = 2: to 1 lowers the merit 4 -> 1; to -1 breaks the row (merit 9): halved."""
    solver = _one_variable_solver(line_search=6)
    here = (4.0, np.array([4.0]), np.array([2.0]))    # f, grad f, g at x = 2
    lam_g = np.array([-2.0])                           # the row's multiplier at the optimum
    got = solver._step_length(np.array([2.0]), np.array([step]), [], np.array([1.0]),
                              np.array([np.inf]), lam_g, here)
    assert got == pytest.approx(length)


def test_the_one_variable_problem_converges_to_its_optimum():
    solver = _one_variable_solver(line_search=6)
    solution = solver(p=[], lbx=[-10.0], ubx=[10.0], lbg=[1.0], ubg=[np.inf], x0=[3.0])
    assert solver.stats()['return_status'] == SOLVED
    assert float(solution['x'][0]) == pytest.approx(1.0, abs=1e-4)


def test_with_smaller_nlps_a_broken_left_out_ellipse_is_solved_again_with_it():
    """Two discs in a row: the 1-slot SCP's plan cuts the other, the 2-slot one meets both."""
    config = replace(SCP, max_ellipses=2, obstacle_slot_counts=[1], relevance_distance=0.0,
                     guide=False)
    planner = MpcPlanner(config)
    assert planner.slot_counts == [1, 2]
    discs = [Track(id=k, stamp=0.0, cx=cx, cy=0.0, r1=0.3, r2=0.3, theta=0.0)
             for k, cx in ((1, 1.5), (2, 3.5))]
    result = planner.solve(np.zeros(4), np.array([6.0, 0.0]), discs, 0.0)
    assert result.ok and result.solver_status == SOLVED, result.solver_status
    assert result.resolves == 1 and result.nlp_slots == 2 and result.max_slack < 1e-6
    for disc in discs:
        r1, r2 = planner.enlarged_axes(disc.r1, disc.r2)
        levels = [ellipse_level(px, py, disc.cx, disc.cy, r1, r2, disc.theta)
                  for px, py in result.trajectory[1:, 0:2]]
        assert min(levels) >= 1.0 - 1e-4
