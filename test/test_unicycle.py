"""The differential-drive base: feedback linearisation, the unicycle model, the closed loop."""
import math

from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.supervisor import BRAKE, Command, Decision, PLAN, ZERO
from ellipsoid_planner.unicycle import (planned_state, point_planner_config, point_state,
                                        twist_command, twist_for_velocity)
from ellipsoid_tools.closed_loop import run_episode, unicycle_rules
import numpy as np
from numpy.testing import assert_allclose
import pytest
from sim_world.config import SimConfig
from sim_world.episode import Episode
from sim_world.scenario import ObstacleSpec, Scenario
from sim_world.vehicle import arc_step, Unicycle
from sim_world.world import SimWorld

UNICYCLE = PlannerNodeConfig(base_type='unicycle', unicycle_lookahead_m=0.2,
                             unicycle_max_speed_mps=3.0, unicycle_max_yaw_rate_rps=6.0)


# ------------------------------------------------------------------ feedback linearisation
def test_the_point_ahead_sits_l_along_the_heading_and_moves_with_the_turn_rate():
    state = point_state([1.0, 2.0, 0.0, 0.0], math.pi / 2, 1.5, 0.2)
    assert_allclose(state, [1.0, 2.2, -0.3, 0.0], atol=1e-12)   # turning left: P moves -x


@pytest.mark.parametrize('heading', [0.0, 0.7, -2.5, math.pi])
def test_the_twist_moves_the_point_ahead_with_the_wanted_velocity(heading):
    wanted = np.array([0.4, -0.3])
    v, omega = twist_for_velocity(wanted, heading, 0.2, 3.0, 6.0)
    axle = [0.0, 0.0, v * math.cos(heading), v * math.sin(heading)]
    assert_allclose(point_state(axle, heading, omega, 0.2)[2:], wanted, atol=1e-12)


def test_a_command_beyond_the_limits_is_scaled_down_keeping_its_direction():
    wanted = np.array([2.0, 2.0])                      # heading 0: lateral 2 m/s -> omega 10
    v, omega = twist_for_velocity(wanted, 0.0, 0.2, 3.0, 6.0)
    assert omega == pytest.approx(6.0) and v == pytest.approx(1.2)
    moved = point_state([0.0, 0.0, v, 0.0], 0.0, omega, 0.2)[2:]
    assert_allclose(moved / np.linalg.norm(moved), wanted / np.linalg.norm(wanted))
    assert_allclose(twist_for_velocity([-9.0, 0.0], 0.0, 0.2, 3.0, 6.0), [-3.0, 0.0])
    assert_allclose(twist_for_velocity([math.nan, 0.0], 0.0, 0.2, 3.0, 6.0), [0.0, 0.0])


class _Result:
    trajectory = np.array([[0.0, 0.0, 0.0, 0.0], [0.05, 0.0, 1.0, 0.4]])


@pytest.mark.parametrize('action', [ZERO, BRAKE])
def test_only_a_planned_period_moves_the_base(action):
    planned = Command(np.zeros(2), Decision(PLAN, 'ok'), _Result())
    assert_allclose(twist_command(planned, 0.0, UNICYCLE), [1.0, 2.0])
    stopped = Command(np.ones(2), Decision(action, 'why'), _Result())
    assert_allclose(twist_command(stopped, 0.0, UNICYCLE), [0.0, 0.0])


def test_the_mpc_plans_the_point_ahead_with_a_disc_grown_by_l():
    config = PlannerConfig()
    assert point_planner_config(config, UNICYCLE).vehicle_radius == pytest.approx(
        config.vehicle_radius + 0.2)
    assert point_planner_config(config, PlannerNodeConfig()) is config
    odometry = np.array([1.0, 0.0, 0.5, 0.0])
    assert planned_state(odometry, 0.0, 0.0, PlannerNodeConfig()) is odometry
    assert_allclose(planned_state(odometry, 0.0, 0.0, UNICYCLE), [1.2, 0.0, 0.5, 0.0])


def test_an_unknown_base_type_is_refused():
    with pytest.raises(ValueError):
        PlannerNodeConfig(base_type='tank').validate()
    with pytest.raises(ValueError):
        SimConfig(base_type='tank').validate()


# ------------------------------------------------------------------ the unicycle model
def test_the_arc_is_exact_whatever_the_step():
    one = arc_step(np.zeros(3), 2.0, 1.0, 1.0)
    many = np.zeros(3)
    for _ in range(1000):
        many = arc_step(many, 2.0, 1.0, 1e-3)
    assert_allclose(one, many, atol=1e-9)
    assert_allclose(one[:2], [2.0 * math.sin(1.0), 2.0 * (1.0 - math.cos(1.0))], atol=1e-12)
    circle = arc_step(np.zeros(3), 1.0, 2.0, math.pi)             # one full turn
    assert_allclose(circle, [0.0, 0.0, 2.0 * math.pi], atol=1e-12)
    assert_allclose(arc_step(np.array([1.0, 1.0, math.pi / 2]), 2.0, 0.0, 0.5),
                    [1.0, 2.0, math.pi / 2], atol=1e-12)


def test_commands_are_clipped_to_the_limits_and_reached_at_the_acceleration_limits():
    base = Unicycle(max_speed_mps=1.0, max_yaw_rate_rps=2.0, max_accel_mps2=4.0,
                    max_yaw_accel_rps2=10.0)
    assert_allclose(base.clip_command([5.0, -9.0]), [1.0, -2.0])
    state = np.zeros(5)
    speeds = []
    for _ in range(100):                                          # 0.5 s at 200 Hz
        state = base.step(state, [5.0, -9.0], 0.005)
        speeds.append(state[3:5].copy())
    speeds = np.array(speeds)
    assert_allclose(speeds[0], [0.02, -0.05])                     # a dt, alpha dt
    assert_allclose(speeds[-1], [1.0, -2.0])                      # the limits, after the ramp
    assert np.all(np.abs(np.diff(speeds[:, 0])) <= 4.0 * 0.005 + 1e-12)
    assert_allclose(base.brake_command(state, 0.05), [0.0, 0.0])
    assert_allclose(base.coast_command(state), [1.0, -2.0])
    assert_allclose(Unicycle.odometry_state([1.0, 2.0, math.pi / 2, 3.0, 0.0]),
                    [1.0, 2.0, 0.0, 3.0], atol=1e-12)


def _open_scenario(obstacles=()):
    return Scenario(name='open', obstacles=list(obstacles), start=(0.0, 0.0), goal=(0.0, 3.0),
                    time_limit_s=5.0, goal_tolerance_m=0.3, vehicle_radius_m=0.2,
                    expected_ellipses=0, optimal_clusters=0)


def test_the_sim_base_starts_facing_the_goal_and_drives_along_its_heading():
    world = SimWorld(_open_scenario(), SimConfig(base_type='unicycle'))
    assert world.heading == pytest.approx(math.pi / 2)
    observation = world.step([10.0, 0.0], duration=0.5)           # speed clipped to 3 m/s
    assert observation.heading == pytest.approx(math.pi / 2)
    assert observation.state[0] == pytest.approx(0.0, abs=1e-12)
    assert observation.state[1] > 0.5 and observation.state[3] == pytest.approx(3.0)
    turned = world.step([0.0, 6.0], duration=0.5)
    assert turned.yaw_rate == pytest.approx(6.0) and turned.heading > math.pi / 2 + 1.0
    with pytest.raises(ValueError):
        world.step([math.nan, 0.0])


def test_the_watchdog_stops_a_unicycle_with_a_zero_twist_or_lets_it_coast():
    for action, expected in (('brake', [0.0, 0.0]), ('coast', [1.0, 0.5])):
        episode = Episode(_open_scenario(), SimConfig(base_type='unicycle',
                                                      command_timeout_s=0.1,
                                                      command_timeout_action=action))
        episode.begin()
        episode.command(np.array([1.0, 0.5]))
        for _ in range(4):
            episode.world.step(episode.current_force())
        assert_allclose(episode.current_force(), expected, atol=1e-12)


# ------------------------------------------------------------------ the closed loop
def _box_scenario():
    box = ObstacleSpec(id=1, kind='box', params={'length': 0.6, 'width': 1.6}, x=1.5, y=0.0,
                       n_points=120)
    return Scenario(name='box', obstacles=[box], start=(0.0, 0.0), goal=(3.0, 0.0),
                    time_limit_s=8.0, goal_tolerance_m=0.3, vehicle_radius_m=0.2,
                    expected_ellipses=1, optimal_clusters=1)


@pytest.mark.parametrize('scenario', [_box_scenario(), 'map-3'], ids=['box', 'map-3'])
def test_a_unicycle_episode_reaches_the_goal_without_touching(scenario):
    result = run_episode(scenario, sim_config=SimConfig(base_type='unicycle'),
                         measure_velocity=False, deterministic=True)
    assert result.status == 'reached', result.summary()
    assert result.min_clearance_m > 0.0
    headings = np.unwrap(np.arctan2(np.diff(result.trajectory[:, 2]),
                                    np.diff(result.trajectory[:, 1])))
    assert np.ptp(headings[np.hypot(*np.diff(result.trajectory[:, 1:3], axis=0).T) > 1e-3]) \
        > 0.3                                                     # it steered round


def test_the_planner_and_sim_must_agree_on_the_base():
    with pytest.raises(ValueError):
        run_episode(_box_scenario(), sim_config=SimConfig(base_type='unicycle'),
                    node_config=PlannerNodeConfig(), max_frames=1)
    rules = unicycle_rules(SimConfig(base_type='unicycle', unicycle_max_speed_mps=1.5))
    assert rules.base_type == 'unicycle' and rules.unicycle_max_speed_mps == 1.5
