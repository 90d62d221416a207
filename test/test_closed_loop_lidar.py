"""
The closed loop in lidar sensing (issue 16): the sim's lidar -> perception_lidar.yaml -> planner.

Map-5 in lidar sensing (360 beams, no noise, the sim's defaults) collided at t = 1.6 s before the
supervisor's bridged-ellipse rule: the laser's clusters joined the top wall and the pluses into
one 19 m x 6 m ellipse with the vehicle inside it, whose collision slack pushed the vehicle out
through the plus at x = -2 m. The planner is the default (fast) profile, read from
config/planner.yaml; with it the rule-off episode collides at frame 22 and the rule-on one
reaches in ~3.2 s with the rule firing in ~7 frames (Table I + guide: collided at frame 89 /
reached in 8.3 s with 2 frames).
"""
from pathlib import Path

from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_tools.closed_loop import CONTACT_KINDS, run_episode
from sim_world.config import SimConfig
from sim_world.scenario import load_scenario

CONFIG = Path(__file__).resolve().parent.parent / 'config'
DEFAULT_PLANNER = PlannerConfig.from_yaml(CONFIG / 'planner.yaml')


def _map5_lidar(rules: PlannerNodeConfig, max_frames: int = 0):
    return run_episode(load_scenario('map-5'),
                       PerceptionConfig.from_yaml(CONFIG / 'perception_lidar.yaml'),
                       DEFAULT_PLANNER, SimConfig(sensing_mode='lidar'), measure_velocity=False,
                       deterministic=True, node_config=rules, max_frames=max_frames)


def test_map5_in_lidar_sensing_reaches_the_goal_leaving_bridged_ellipses_out():
    result = _map5_lidar(PlannerNodeConfig())
    assert result.status == 'reached', result.summary()
    assert result.min_clearance_m > 0.05
    assert result.bridged_ellipses.size == result.n_frames
    assert int((result.bridged_ellipses > 0).sum()) >= 3     # the rule did the work
    assert result.inside_ellipse.sum() >= (result.bridged_ellipses > 0).sum()


def test_map5_in_lidar_sensing_collides_with_the_bridged_ellipses_kept():
    """The same episode with the rule off: the mechanism the rule fixes, seen."""
    result = _map5_lidar(PlannerNodeConfig(bridged_ellipse_depth=0.0), max_frames=40)
    assert result.status == 'collided', result.summary()
    assert result.contact in CONTACT_KINDS
    assert int(result.bridged_ellipses.sum()) == 0
    assert result.inside_ellipse.any()      # the vehicle sat inside an ellipse before the hit
