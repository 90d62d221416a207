"""
The fatrop path of the MPC (``solver: fatrop``): the same plan as IPOPT, failures not ok.

fatrop solves the same NLP with the collision rows written on the stage's predicted state, so a
small problem must give IPOPT's first force within a solver tolerance, a plan that meets the
dynamics and the constraints, and every result fatrop cannot certify (iteration or CPU cap,
infeasible, a violated constraint) must come back as ``ok=False`` with the brake, so the
supervisor's fallback applies.
"""
from dataclasses import replace
from pathlib import Path

from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.mpc import MpcPlanner
from ellipsoid_planner.point_mass import brake_command
from ellipsoid_planner.solver_fatrop import CPU_CAP, INFEASIBLE, stage_order
from ellipsoid_planner.supervisor import PlannerInputs, supervise
import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
DEFAULT = replace(PlannerConfig.from_yaml(REPO / 'config' / 'planner.yaml'), max_cpu_time=1e3)
FATROP = replace(DEFAULT, solver='fatrop')
STATE = np.array([0.0, 0.0, 3.0, -1.0])      # [m, m/s]
GOAL = np.array([8.0, 0.0])                   # [m]
OBSTACLE = Track(id=1, stamp=0.0, cx=4.0, cy=0.0, r1=0.5, r2=1.0, theta=1.0)
FORCE_TOL = 0.05   # [N] of 20: both stop at tol 1e-4 of the same optimum


@pytest.fixture(scope='module')
def solved():
    """Return IPOPT's and fatrop's result of the same solve, and both planners."""
    ipopt_planner, planner = MpcPlanner(DEFAULT), MpcPlanner(FATROP)
    ipopt = ipopt_planner.solve(STATE, GOAL, [OBSTACLE], t_now=0.0)
    return ipopt, planner.solve(STATE, GOAL, [OBSTACLE], t_now=0.0), planner, ipopt_planner


def test_stage_order_is_a_permutation_grouping_each_stage():
    order = stage_order(4, 2, 3, horizon=2)
    assert sorted(order.tolist()) == list(range(4 * 3 + 2 * 2 + 3 * 2))
    # stage 1: x_1, u_1, s_1; then x_2 alone
    assert order[9:18].tolist() == [4, 5, 6, 7, 14, 15, 19, 20, 21]
    assert order[18:].tolist() == [8, 9, 10, 11]


def test_fatrop_gives_ipopts_first_force_and_a_feasible_plan(solved):
    ipopt, fatrop, planner, _ = solved
    assert ipopt.ok and fatrop.ok, fatrop.status
    assert np.max(np.abs(fatrop.force - ipopt.force)) <= FORCE_TOL
    assert np.max(np.abs(fatrop.trajectory - ipopt.trajectory)) <= 0.01     # [m, m/s]
    assert fatrop.max_slack <= 1e-4
    x, u = fatrop.trajectory, fatrop.controls
    assert np.max(np.abs(x[1:] - (x[:-1] @ planner._a_d.T + u @ planner._b_d.T))) <= 1e-6
    assert np.all(np.abs(u) <= FATROP.u_max + 1e-6)
    assert np.all(np.abs(x[:, 2:]) <= FATROP.v_max + 1e-6)
    r1, r2 = planner.enlarged_axes(OBSTACLE.r1, OBSTACLE.r2)
    levels = [ellipse_level(px, py, OBSTACLE.cx, OBSTACLE.cy, r1, r2, OBSTACLE.theta)
              for px, py in x[1:, 0:2]]
    assert min(levels) >= 1.0 - 1e-4


def test_the_warm_solve_after_it_matches_ipopts_warm_solve(solved):
    ipopt, fatrop, planner, ipopt_planner = solved
    here = fatrop.trajectory[1]
    again = planner.solve(here, GOAL, [OBSTACLE], t_now=FATROP.dt)
    reference = ipopt_planner.solve(ipopt.trajectory[1], GOAL, [OBSTACLE], t_now=FATROP.dt)
    assert again.ok and reference.ok, again.status
    assert np.max(np.abs(again.force - reference.force)) <= FORCE_TOL
    assert np.max(np.abs(again.trajectory - reference.trajectory)) <= 0.01


def _is_brake(result, config) -> bool:
    expected = brake_command(STATE, config.dt, config.mass, config.u_max)
    return (not result.ok) and bool(np.allclose(result.force, expected))


@pytest.mark.parametrize('change, status', [({'max_iter': 1}, 'fatrop_'),
                                            ({'max_cpu_time': 1e-6}, CPU_CAP)])
def test_a_capped_solve_is_a_failed_solve(change, status):
    config = replace(FATROP, **change)
    result = MpcPlanner(config).solve(STATE, GOAL, [OBSTACLE], t_now=0.0)
    assert _is_brake(result, config), result.status
    assert result.solver_status.startswith(status) and 'solver failed' in result.status


def test_a_result_that_breaks_a_constraint_is_not_certified():
    planner = MpcPlanner(FATROP)
    for solver in (planner._cold_solver, planner._warm_solver):
        solver._feasibility_tol = -1.0     # nothing meets it: the check must reject
    result = planner.solve(STATE, GOAL, [OBSTACLE], t_now=0.0)
    assert _is_brake(result, FATROP) and result.solver_status == INFEASIBLE


def test_violation_measures_the_largest_broken_bound_or_row(solved):
    _, fatrop, planner, _ = solved
    solver = planner._cold_solver
    n = solver._order.size
    w = np.zeros(n)
    p = np.zeros(solver._g.size1_in(1))
    lbg = np.full(solver._g.size1_out(0), -np.inf)
    ubg = np.full_like(lbg, np.inf)
    assert solver.violation(w, p, np.full(n, -1.0), np.full(n, 1.0), lbg, ubg) == 0.0
    w[3] = 1.5
    assert solver.violation(w, p, np.full(n, -1.0), np.full(n, 1.0), lbg, ubg) == \
        pytest.approx(0.5)


@pytest.mark.parametrize('solver', ['fatrop', 'scp'])
def test_a_real_failure_after_a_good_solve_follows_that_plan(solver):
    """Hard constraints and an ellipse on the vehicle: the solve fails, the plan is followed."""
    planner = MpcPlanner(replace(DEFAULT, solver=solver, allow_slack=False))
    state = np.array([0.0, 0.0, 3.0, 0.0])
    aside = (Track(id=1, stamp=0.0, cx=4.0, cy=3.0, r1=0.5, r2=1.0, theta=0.0),)
    good = supervise(planner, PlannerInputs(0.0, state, 0.0, GOAL, aside, 0.0),
                     PlannerNodeConfig())
    assert good.result.ok, good.result.status
    plan = planner.last_plan
    here = plan.trajectory[1]
    on_vehicle = Track(id=2, stamp=plan.dt, cx=here[0], cy=here[1], r1=0.5, r2=0.5, theta=0.0)
    failed = supervise(planner, PlannerInputs(plan.dt, here, 0.0, GOAL, aside + (on_vehicle,),
                                              0.0), PlannerNodeConfig())
    assert not failed.result.ok and 'solver failed' in failed.result.status
    assert failed.decision.reason == 'solver_failed_following_plan'
    assert planner.last_plan is plan
    np.testing.assert_allclose(failed.force, plan.controls[1])
    np.testing.assert_allclose(failed.force, plan.controls[1])
