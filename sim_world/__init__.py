"""
A simulated 2D world: the paper's five maps, a random scenario generator, point-mass vehicle.

ROS-free core (scenarios, rigid polygon obstacles, map/lidar sensing, vehicle, episode outcome,
and in ``episode`` the episode's phases and lockstep); the ROS shell is
``ellipsoid_nav.sim_world_node``.
"""

from sim_world.config import LidarConfig, SimConfig
from sim_world.generator import generate_scenario
from sim_world.scenario import load_scenario, ObstacleSpec, save_scenario, Scenario
from sim_world.world import EpisodeOutcome, Observation, OBSTACLE_STATE_FIELDS, SimWorld

__all__ = ['LidarConfig', 'SimConfig', 'generate_scenario', 'ObstacleSpec', 'Scenario',
           'load_scenario', 'save_scenario', 'OBSTACLE_STATE_FIELDS', 'EpisodeOutcome',
           'Observation', 'SimWorld']
