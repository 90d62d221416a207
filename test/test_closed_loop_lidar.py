"""
The closed loop in lidar sensing (issue 16): the sim's lidar -> perception_lidar.yaml -> planner.

Map-5 in lidar sensing (360 beams, no noise, the sim's defaults) collided at t = 1.6 s before the
supervisor's bridged-ellipse rule: the laser's clusters joined the top wall and the pluses into
one 19 m x 6 m ellipse with the vehicle inside it, whose collision slack pushed the vehicle out
through the plus at x = -2 m. The rule now shrinks such an ellipse to the vehicle instead of
leaving it out (leaving it out made the fast profile collide in MAP sensing on random seed
1001: a fast plan's slack took the vehicle 0.5 m into a box's loose ellipse, the box was
dropped and hit). The lidar episodes use Table I + guide (config/planner_table1.yaml): with
the rule it reaches Map-5 in ~8.3 s, without it collides at frame ~89; the fast default
still collided on Map-5 in lidar sensing either way.

Those bridging ellipses came from perception (issue 16): merges and VB-GMM clusters that cover
free space the beams crossed. ``refinement.free_space_depth_m`` and ``free_space_split_depth_m``
(on in perception_lidar.yaml, ellipsoid_perception/free_space.py) now undo such merges and
bisect such clusters, so the supervisor tests here run perception with both off, the tracker's
velocity of that time (``displacement_measurement`` off, no ``registration_min_pairs``) and no
segments (:data:`BRIDGING`, the perception that made them; with ``segmentation.enabled`` the
clusters never span the gaps the beams show empty, so neither the bridges nor the hits happen),
and the last tests show the fast default reaching the cases that failed with the bench's lidar
(360 beams, 1 cm range noise): Map-5 collided at t = 1.02 s, random seed 1007 at 2.17 s.
"""
import dataclasses
from pathlib import Path

from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_tools.closed_loop import CONTACT_KINDS, run_episode
from ellipsoid_tools.paper_tasks import bench_planner_config, bench_sim_config, suite_scenario
import numpy as np
from sim_world.config import SimConfig
from sim_world.episode import Episode
from sim_world.scenario import load_scenario

CONFIG = Path(__file__).resolve().parent.parent / 'config'
TABLE_ONE_GUIDE = PlannerConfig.from_yaml(CONFIG / 'planner_table1.yaml')
LIDAR = PerceptionConfig.from_yaml(CONFIG / 'perception_lidar.yaml')
# The shipped lidar file without segments (with it seed 1010 hits a corner seen late).
UNSEGMENTED = dataclasses.replace(
    LIDAR, segmentation=dataclasses.replace(LIDAR.segmentation, enabled=False))
# The perception of that time also fitted with the lock-step Khachiyan (mvee.per_set off): the
# per-set one's rounding-level differences (~1e-15) grow over this unstable episode into
# another path, on which no ellipse bridges and the rule-off run does not collide.
BRIDGING = dataclasses.replace(
    UNSEGMENTED, refinement=dataclasses.replace(LIDAR.refinement, free_space_depth_m=0.0,
                                                free_space_split_depth_m=0.0),
    tracker=dataclasses.replace(UNSEGMENTED.tracker, displacement_measurement=False,
                                registration_min_pairs=0),
    mvee=dataclasses.replace(LIDAR.mvee, per_set=False))


def _map5_lidar(rules: PlannerNodeConfig, max_frames: int = 0):
    return run_episode(load_scenario('map-5'), BRIDGING, TABLE_ONE_GUIDE,
                       SimConfig(sensing_mode='lidar'), measure_velocity=False,
                       deterministic=True, node_config=rules, max_frames=max_frames)


def test_map5_in_lidar_sensing_reaches_the_goal_leaving_bridged_ellipses_out():
    result = _map5_lidar(PlannerNodeConfig())
    assert result.status == 'reached', result.summary()
    assert result.min_clearance_m > 0.05
    assert result.bridged_ellipses.size == result.n_frames
    assert int((result.bridged_ellipses > 0).sum()) >= 1     # the rule did the work
    assert result.inside_ellipse.sum() >= (result.bridged_ellipses > 0).sum()


def test_map5_in_lidar_sensing_collides_with_the_bridged_ellipses_kept():
    """The same episode with the rule off: the mechanism the rule fixes, seen."""
    result = _map5_lidar(PlannerNodeConfig(bridged_ellipse_depth=0.0), max_frames=120)
    assert result.status == 'collided', result.summary()
    assert result.contact in CONTACT_KINDS
    assert int(result.bridged_ellipses.sum()) == 0
    assert result.inside_ellipse.any()      # the vehicle sat inside an ellipse before the hit


def test_map_sensing_seed_1001_reaches_with_the_rule_shrinking_not_dropping():
    """The fast default in map sensing: dropping the ellipse collided (-0.008 m)."""
    result = run_episode(suite_scenario(1001),
                         PerceptionConfig.from_yaml(CONFIG / 'perception.yaml'),
                         PlannerConfig(), deterministic=True, node_config=PlannerNodeConfig())
    assert result.status == 'reached', result.summary()
    assert result.min_clearance_m > 0.1
    assert int((result.bridged_ellipses > 0).sum()) >= 1     # the rule fired and kept the box


def _fast_default_in_bench_lidar(scenario, perception: PerceptionConfig, max_frames: int = 0):
    """Run ``scenario`` as ``bench paper --lidar-profiles default`` does (deterministic)."""
    return run_episode(scenario, perception, bench_planner_config(), bench_sim_config('lidar'),
                       measure_velocity=False, deterministic=True, max_frames=max_frames)


def test_fast_default_reaches_lidar_map5_with_the_free_space_check():
    """Map-5: two pluses merged into a 5.7 m ellipse, then the scene into one; now reached."""
    result = _fast_default_in_bench_lidar(load_scenario('map-5'), LIDAR)
    assert result.status == 'reached', result.summary()
    assert result.min_clearance_m > 0.1
    assert not result.inside_ellipse.any()          # no ellipse over the vehicle any more
    assert int(result.bridged_ellipses.sum()) == 0


def test_fast_default_collides_on_lidar_map5_without_the_free_space_check():
    """The same episode with the check off: the merged scene ellipse and the hit, seen."""
    result = _fast_default_in_bench_lidar(load_scenario('map-5'), BRIDGING, max_frames=40)
    assert result.status == 'collided', result.summary()
    assert result.contact == 'in_ellipse'
    assert result.inside_ellipse.any()


def test_fast_default_reaches_lidar_random_1007_with_the_free_space_check():
    """Seed 1007: one VB-GMM cluster covered the scene round the vehicle (collided at 2.2 s)."""
    result = _fast_default_in_bench_lidar(suite_scenario(1007), LIDAR)
    assert result.status == 'reached', result.summary()
    assert result.min_clearance_m > 0.1
    # Without the check the same episode collides (-0.04 m, ellipses over the vehicle in the
    # frames before the hit): the check is what made the difference.
    bridging = _fast_default_in_bench_lidar(suite_scenario(1007), BRIDGING)
    assert bridging.status == 'collided', bridging.summary()
    assert bridging.inside_ellipse.any()


def _episode_1010(perception: PerceptionConfig):
    """Run seed 1010 as the bench does, every frame snapshotted (12 frames to the hit)."""
    return run_episode(suite_scenario(1010), perception, bench_planner_config(),
                       bench_sim_config('lidar'), measure_velocity=False, deterministic=True,
                       record_every=1)


def test_fast_default_on_lidar_random_1010_hits_a_corner_the_beams_reached_late():
    """
    Seed 1010 without segments: the fast default hits a triangle's corner at ~8.7 m/s.

    Not an ellipse the planner had long: 0.15 s before the hit the nearest return was still
    more than 0.15 m short of the corner (the sim's own ray cast: it is not yet visible), and
    the corner fell inside an ellipse only in the last frame; the plan had committed to the
    0.65 m gap beside it at that speed (outrunning the sensor). ``contact == 'in_ellipse'``
    judges the last frame only.
    """
    result = _episode_1010(UNSEGMENTED)
    assert result.status == 'collided', result.summary()
    assert np.hypot(*result.trajectory[-1, 3:5]) > 6.0          # [m/s] at the hit
    hit = result.trajectory[-1, 1:3]
    world = Episode(suite_scenario(1010), bench_sim_config('lidar')).world
    vertices = np.concatenate([polygon for _, polygon in world.polygons(result.sim_time_s)])
    corner = vertices[np.argmin(np.linalg.norm(vertices - hit, axis=1))]
    assert np.linalg.norm(corner - hit) < 0.25                   # the 0.2 m disc on a corner
    early = [snap for snap in result.snapshots if snap.t <= result.sim_time_s - 0.15][-1]
    assert np.min(np.linalg.norm(early.points - corner, axis=1)) > 0.15


def test_fast_default_reaches_lidar_random_1010_with_segments():
    """The target (issue 16), met with the shipped segments: reached with clearance."""
    result = _episode_1010(LIDAR)
    assert result.status == 'reached', result.summary()
    assert result.min_clearance_m > 0.1
