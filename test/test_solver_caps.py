"""
The two IPOPT caps, each tested on its own: iterations (deterministic) and CPU time (safety net).

The nodes cap each solve by CPU time (``max_cpu_time``, 0.04 s): on the robot a solve that is
too slow must end in a safe command, not a late one. That cap makes an outcome depend on how
fast and how loaded the machine is, so the closed-loop *tests* cap by iterations only
(``deterministic_planner_config``) and this file checks the CPU cap by itself, with limits no
machine can meet or miss: 1 us is exceeded by the first iteration anywhere. The first solve has
no previous plan to follow (``failure_action: follow_last_plan``), so the brake stays the
answer there, also through the supervisor the node uses.
"""
from dataclasses import replace

from pathlib import Path

from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.mpc import MpcPlanner
from ellipsoid_planner.point_mass import brake_command
from ellipsoid_planner.supervisor import BRAKE, PlannerInputs, supervise
import numpy as np
import pytest

STATE = np.array([0.0, 0.0, 3.0, -1.0])      # moving: a brake is visible in the force [m, m/s]
GOAL = np.array([8.0, 0.0])                   # [m]
REPO = Path(__file__).resolve().parent.parent
DEFAULT = PlannerConfig.from_yaml(REPO / 'config' / 'planner.yaml')   # the fast default
OBSTACLE = Track(id=1, stamp=0.0, cx=4.0, cy=0.0, r1=0.5, r2=1.0, theta=1.0)


def _solve(config: PlannerConfig):
    return MpcPlanner(config).solve(STATE, GOAL, [OBSTACLE], t_now=0.0)


def _is_brake(result, config: PlannerConfig) -> bool:
    expected = brake_command(STATE, config.dt, config.mass, config.u_max)
    return (not result.ok) and bool(np.allclose(result.force, expected))


def test_a_solve_over_its_cpu_time_brakes_and_says_why():
    config = replace(PlannerConfig(), max_cpu_time=1e-6)
    result = _solve(config)
    assert _is_brake(result, config), result
    assert result.solver_status == 'Maximum_CpuTime_Exceeded'
    assert 'solver failed' in result.status and 'CpuTime' in result.status


def test_the_first_solve_over_its_cpu_time_has_no_plan_to_follow_and_brakes():
    config = replace(DEFAULT, max_cpu_time=1e-6)
    assert config.failure_action == 'follow_last_plan'
    planner = MpcPlanner(config)
    command = supervise(planner, PlannerInputs(0.0, STATE, 0.0, GOAL, (OBSTACLE,), 0.0),
                        PlannerNodeConfig())
    assert (command.decision.action, command.decision.reason) == (BRAKE, 'solver_failed_brake')
    assert _is_brake(command.result, config) and planner.last_plan is None
    assert np.allclose(command.force, brake_command(STATE, config.dt, config.mass, config.u_max))
    assert 'no previous plan' in command.decision.message


def test_a_solve_over_its_iteration_cap_brakes_and_says_why():
    config = replace(PlannerConfig(), max_iter=1, max_cpu_time=1e3)
    result = _solve(config)
    assert _is_brake(result, config), result
    assert result.solver_status == 'Maximum_Iterations_Exceeded'
    assert result.iterations <= 2


@pytest.mark.parametrize('max_iter', [100])
def test_without_the_cpu_cap_a_solve_converges_within_the_iteration_cap(max_iter):
    config = replace(PlannerConfig(), max_iter=max_iter, max_cpu_time=1e3)
    result = _solve(config)
    assert result.ok, result.status
    assert 0 < result.iterations <= max_iter
    assert np.all(np.abs(result.force) <= config.u_max + 1e-9)
