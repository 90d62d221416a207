"""
planner_node over Fast DDS, in process: a test node plays robot, perception and user.

The executor spins in a background thread; the test publishes and waits on conditions with a
timeout. Topic names carry the pid so parallel test runs that share a ROS domain cannot talk.
"""
import os
import threading
import time

from ellipsoid_common.track import Track
from ellipsoid_nav import qos
from ellipsoid_nav.ellipse_array import encode_tracks
from ellipsoid_nav.nav_conversions import (goal_to_pose_stamped, state_to_odometry,
                                           wrench_stamped_to_force)
from ellipsoid_nav.planner_node import PlannerNode
from ellipsoid_planner.mpc import simulate_point_mass
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

TIMEOUT = 15.0   # [s] per condition; discovery takes 1-3 s
PREFIX = f'/planner_test_{os.getpid()}'
TOPICS = {name: PREFIX + topic for name, topic in [
    ('odom_topic', '/odom'), ('ellipses_topic', '/ellipses'), ('goal_topic', '/goal_pose'),
    ('cmd_force_topic', '/cmd_force'), ('path_topic', '/planner/path')]}


@pytest.fixture
def ros():
    """Yield a private context, the planner node, a peer node and an executor; tear down."""
    context = rclpy.Context()
    rclpy.init(context=context)
    planner = peer = executor = None
    try:
        planner = PlannerNode(context=context, parameter_overrides=[
            Parameter('max_ellipses', Parameter.Type.INTEGER, 4)] + [
            Parameter(name, Parameter.Type.STRING, topic) for name, topic in TOPICS.items()])
        peer = rclpy.create_node('planner_test_peer', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(planner)
        executor.add_node(peer)
        spinner = threading.Thread(target=executor.spin, daemon=True)
        spinner.start()
        yield planner, peer, executor
    finally:
        if executor is not None:
            executor.shutdown()
            spinner.join(timeout=5.0)
        for node in (planner, peer):
            if node is not None:
                node.destroy_node()
        rclpy.try_shutdown(context=context)


def spin_until(executor, condition, timeout=TIMEOUT, step=None):
    """
    Wait (the executor spins elsewhere) until ``condition()`` holds; False on timeout.

    ``step()`` runs every 20 ms: the robot's odometry rate.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if step is not None:
            step()
        if condition():
            return True
        time.sleep(0.02)
    return False


def record_forces(peer) -> list:
    """Subscribe ``peer`` to the planner's force output; return the list it fills [N]."""
    forces = []
    peer.create_subscription(WrenchStamped, TOPICS['cmd_force_topic'],
                             lambda m: forces.append(wrench_stamped_to_force(m)),
                             qos.reliable(10))
    return forces


def test_without_odometry_publishes_zero_force(ros):
    planner, peer, executor = ros
    forces = record_forces(peer)
    assert spin_until(executor, lambda: len(forces) >= 3)
    assert all(np.array_equal(f, [0.0, 0.0]) for f in forces)


def test_plans_with_odometry_ellipses_and_goal(ros):
    planner, peer, executor = ros
    forces, paths = [], []
    peer.create_subscription(WrenchStamped, TOPICS['cmd_force_topic'],
                             lambda m: forces.append(wrench_stamped_to_force(m)),
                             qos.reliable(10))
    peer.create_subscription(Path, TOPICS['path_topic'], paths.append, qos.reliable(1))
    odom_pub = peer.create_publisher(Odometry, TOPICS['odom_topic'], qos.reliable(10))
    ellipse_pub = peer.create_publisher(Float64MultiArray, TOPICS['ellipses_topic'],
                                        qos.reliable(5))
    goal_pub = peer.create_publisher(PoseStamped, TOPICS['goal_topic'], qos.latched())
    assert spin_until(executor, lambda: odom_pub.get_subscription_count() > 0
                      and ellipse_pub.get_subscription_count() > 0
                      and goal_pub.get_subscription_count() > 0
                      and len(forces) > 0)
    now = peer.get_clock().now().nanoseconds * 1e-9
    goal_pub.publish(goal_to_pose_stamped((5.0, 0.0), now))
    ellipse_pub.publish(encode_tracks([Track(id=3, stamp=now, cx=2.5, cy=1.5, r1=0.3, r2=0.6,
                                             theta=0.0, vy=-0.5)]))
    # Robot: integrate the received forces; publish odometry each round.
    robot = {'state': np.zeros(4), 'last': time.monotonic()}

    def step():
        wall = time.monotonic()
        force = forces[-1] if forces else np.zeros(2)
        robot['state'] = simulate_point_mass(robot['state'], force, min(wall - robot['last'],
                                                                        0.05))
        robot['last'] = wall
        stamp = peer.get_clock().now().nanoseconds * 1e-9
        odom_pub.publish(state_to_odometry(robot['state'], stamp))

    start = len(forces)
    assert spin_until(executor, lambda: len(forces) - start >= 20 and len(paths) >= 5
                      and robot['state'][0] > 0.3, step=step)
    recent = np.array(forces[start:])
    assert np.all(np.isfinite(recent))
    assert np.any(np.abs(recent) > 1e-3)                     # it actually pushes
    assert np.all(np.abs(recent) <= planner.config.u_max + 1e-9)
    assert len(paths[-1].poses) == planner.config.horizon + 1
    assert planner.counters['solves'] > 0

    # Bad inputs are rejected and counted, the node keeps publishing.
    broken = Float64MultiArray()
    broken.layout.dim = [MultiArrayDimension(label='ellipses', size=1, stride=3)]
    ellipse_pub.publish(broken)
    odom_pub.publish(state_to_odometry([np.nan, 0.0, 0.0, 0.0], 0.0))
    before = len(forces)
    assert spin_until(executor, lambda: planner.counters['bad_ellipses'] >= 1
                      and planner.counters['rejected_odom'] >= 1 and len(forces) > before + 2,
                      step=step), (dict(planner.counters), len(forces) - before)
    assert np.all(np.isfinite(np.array(forces[before:])))


def test_brakes_until_the_first_ellipse_message(ros):
    """Odometry and a goal but no perception yet: brake (never drive blind), then plan."""
    planner, peer, executor = ros
    forces = record_forces(peer)
    odom_pub = peer.create_publisher(Odometry, TOPICS['odom_topic'], qos.reliable(10))
    ellipse_pub = peer.create_publisher(Float64MultiArray, TOPICS['ellipses_topic'],
                                        qos.reliable(5))
    goal_pub = peer.create_publisher(PoseStamped, TOPICS['goal_topic'], qos.latched())
    moving = [0.0, 0.0, 1.0, 0.0]          # at the origin, 1 m/s towards the goal

    def step():
        odom_pub.publish(state_to_odometry(moving, peer.get_clock().now().nanoseconds * 1e-9))

    assert spin_until(executor, lambda: ellipse_pub.get_subscription_count() > 0
                      and goal_pub.get_subscription_count() > 0, step=step)
    goal_pub.publish(goal_to_pose_stamped((5.0, 0.0), peer.get_clock().now().nanoseconds * 1e-9))
    start = len(forces)
    assert spin_until(executor, lambda: len(forces) - start >= 5 and forces[-1][0] < -1e-3,
                      step=step), forces[start:]
    assert planner.counters['solves'] == 0            # braked, never solved blind
    ellipse_pub.publish(encode_tracks([]))             # perception speaks: an empty world
    assert spin_until(executor, lambda: planner.counters['solves'] > 0, step=step)


def test_invalid_horizon_is_rejected_at_set_time(ros):
    planner, _, _ = ros
    result = planner.set_parameters([Parameter('horizon', Parameter.Type.INTEGER, 0)])[0]
    assert not result.successful and 'horizon' in result.reason
    assert planner.get_parameter('horizon').value == 20


def test_executor_threads_picks_the_executor():
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

    from ellipsoid_nav.executors import make_executor
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        single, multi = make_executor(1, context), make_executor(3, context)
        assert isinstance(single, SingleThreadedExecutor)
        assert isinstance(multi, MultiThreadedExecutor) and multi._executor._max_workers == 3
        single.shutdown()
        multi.shutdown()
    finally:
        rclpy.try_shutdown(context=context)
