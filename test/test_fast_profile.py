"""The default, fast planner profile (config/planner.yaml) against the physical limit."""
import dataclasses
import math
from pathlib import Path

from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.limits import bang_bang_time
from ellipsoid_tools.closed_loop import run_episode
from ellipsoid_tools.paper_tasks import _NoObstacles, suite_scenario, time_ratio
import numpy as np
import pytest
from sim_world.scenario import load_scenario

FREE_SPACE_RATIO = 1.3   # issue 13 targets: time to goal / bang-bang bound
MAP_RATIO = 1.5
FAST = PlannerConfig.from_yaml(Path(__file__).resolve().parents[1] / 'config'
                               / 'planner.yaml')


def test_bang_bang_time_per_axis_and_along_the_diagonal():
    assert bang_bang_time((0.0, 0.0), (5.0, 0.0)) == pytest.approx(1.0)
    assert bang_bang_time((-10.0, 0.0), (10.0, 0.0)) == pytest.approx(2.0)
    # The axes are independent: a diagonal move is bounded by its longer leg.
    assert bang_bang_time((0.0, 0.0), (3.0, -4.0)) == pytest.approx(2.0 * math.sqrt(4.0 / 20.0))
    # Beyond the speed limit: accelerate, cruise at 20 m/s, brake.
    assert bang_bang_time((0.0, 0.0), (40.0, 0.0)) == pytest.approx(40.0 / 20.0 + 1.0)


@pytest.mark.parametrize('goal', [(5.0, 0.0), (20.0, 0.0), (10.0, 10.0)])
def test_free_space_is_within_the_target_of_the_bound(goal):
    scenario = dataclasses.replace(load_scenario('map-5'), obstacles=[], start=(0.0, 0.0),
                                   goal=goal, name='free')
    episode = run_episode(scenario, planner_config=FAST, perception=_NoObstacles(),
                          measure_velocity=False, deterministic=True)
    assert episode.reached
    assert time_ratio(episode, scenario) <= FREE_SPACE_RATIO


def test_map_3_is_within_the_target_of_the_bound_and_keeps_the_margin():
    scenario = load_scenario('map-3')
    config = FAST
    episode = run_episode(scenario, planner_config=config, measure_velocity=False,
                          deterministic=True)
    assert episode.reached, episode.status
    assert time_ratio(episode, scenario) <= MAP_RATIO
    assert episode.min_clearance_m >= config.safety_margin
    assert np.all(np.isfinite(episode.trajectory))


def test_random_seed_1012_passes_a_static_pentagon_at_10_m_s_without_touching_it():
    """
    It collided with sampled constraints: the plan cut 0.05 m between 0.5 m samples.

    The estimated ellipse also leaves a pentagon corner 0.075 m outside (perception), so the
    clearance is the safety margin less that; the swept constraint keeps it positive.
    """
    scenario = suite_scenario(1012)
    episode = run_episode(scenario, planner_config=FAST, measure_velocity=False,
                          deterministic=True)
    assert episode.reached, episode.status
    assert episode.min_clearance_m > 0.0
    assert time_ratio(episode, scenario) <= 1.6
    sampled = run_episode(scenario, planner_config=dataclasses.replace(
        FAST, swept_collision=False), measure_velocity=False, deterministic=True)
    assert sampled.status == 'collided'
