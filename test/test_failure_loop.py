"""
The closed loop with solver failures injected in bursts: the brake collides, the last plan not.

Random-suite seed 1001 (fast default profile, deterministic: no CPU cap), 5 failed solves in
a row every 20 solves from solve 14 (:class:`ellipsoid_tools.failure_bench.FailingPlanner`, as
IPOPT's CPU cap does on a loaded machine). Braking straight along the velocity at ~8 m/s runs
into an ellipse the last plan was steering round (clearance -0.015 m here); following the rest
of that plan keeps 0.18 m. ~15 s. (From solve 16 until the warm start's shift ended with a
zero-force step, ``ellipsoid_planner.mpc_plan.shift_plan``: the loop now takes another way.)
"""
import dataclasses
from pathlib import Path

from ellipsoid_planner.config import PlannerConfig
from ellipsoid_tools.failure_bench import bursts, run_arm
from ellipsoid_tools.paper_tasks import suite_scenario

REPO = Path(__file__).resolve().parent.parent
SEED, BURST, PERIOD, FIRST = 1001, 5, 20, 14


def _run(action: str):
    config = dataclasses.replace(PlannerConfig.from_yaml(REPO / 'config' / 'planner.yaml'),
                                 failure_action=action)
    return run_arm(suite_scenario(SEED), config, bursts(BURST, PERIOD, FIRST))


def test_failure_bursts_collide_with_the_brake_and_not_with_the_last_plan():
    brake, follow = _run('brake'), _run('follow_last_plan')
    # the brake touches (-0.015 m here; another BLAS may leave a few mm instead)
    assert brake.status == 'collided' or brake.min_clearance_m < 0.02, brake.status
    assert any(s.startswith('brake: solver failed') for s in brake.mpc_status)
    assert follow.status == 'reached', follow.status
    assert follow.min_clearance_m > 0.1        # 0.18 m here; the vehicle radius is not in it
    followed = sum(s.startswith('following the last plan') for s in follow.mpc_status)
    assert followed >= 2 * BURST               # every burst so far was followed, none braked
    assert not any(s.startswith('brake: solver failed') for s in follow.mpc_status)
