"""
The unicycle base over Fast DDS: the sim node drives on /cmd_vel, the planner publishes it.

The sim runs as a real process, the planner in process (as in test_sim_world_node.py and
test_planner_node.py); topic names of the planner test carry the pid.
"""
import math
import os
import threading
import time

from ellipsoid_nav import qos
from ellipsoid_nav.ellipse_array import encode_tracks
from ellipsoid_nav.nav_conversions import (goal_to_pose_stamped, quaternion_to_yaw,
                                           state_to_odometry)
from ellipsoid_nav.planner_node import PlannerNode
from ellipsoid_nav.sim_commands import check_twist, vehicle_odometry
from geometry_msgs.msg import PoseStamped, Twist, WrenchStamped
from nav_msgs.msg import Odometry
from node_harness import start_sim
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray

TIMEOUT_S = 20.0
PREFIX = f'/unicycle_test_{os.getpid()}'


def test_a_twist_is_checked_and_the_odometry_carries_heading_and_turn_rate():
    twist = Twist()
    twist.linear.x, twist.angular.z = 0.5, -1.0
    command, reason = check_twist(twist)
    assert command.tolist() == [0.5, -1.0] and reason == ''
    twist.angular.z = math.nan
    assert check_twist(twist)[0] is None
    odom = vehicle_odometry([1.0, 2.0, 0.0, 0.5], 3.0, 'odom', 'base_link', math.pi / 2, 0.7)
    assert quaternion_to_yaw(odom.pose.pose.orientation) == pytest.approx(math.pi / 2)
    assert odom.twist.twist.angular.z == 0.7 and odom.twist.twist.linear.y == 0.5


def _spin_until(executor, condition, process=None, every=None, timeout_s=TIMEOUT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process is not None and process.poll() not in (None, 0):
            raise AssertionError(f'sim_world_node died: {process.stdout.read()}')
        if every is not None:
            every()
        executor.spin_once(timeout_sec=0.05)
        if condition():
            return True
    return False


def test_the_sim_node_turns_and_drives_a_unicycle_on_cmd_vel():
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('unicycle_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    odoms: list[Odometry] = []
    node.create_subscription(Odometry, '/odom', odoms.append, qos.reliable(10))
    node.create_subscription(Float64MultiArray, '/sim/obstacle_states', lambda _: None,
                             qos.reliable(10))
    node.create_subscription(PointCloud2, '/obstacles/points', lambda _: None,
                             qos.sensor_data())
    twist_pub = node.create_publisher(Twist, '/cmd_vel', qos.reliable(10))
    node.create_publisher(WrenchStamped, '/cmd_force', qos.reliable(10))   # ignored here

    def send(v: float, omega: float) -> None:
        msg = Twist()
        msg.linear.x, msg.angular.z = float(v), float(omega)
        twist_pub.publish(msg)

    sim = start_sim('scenario:=map-4', 'base_type:=unicycle', 'wait_for_subscribers:=true',
                    "ready_topic:=''", 'start_delay_s:=0.0', 'command_timeout_s:=0.3')
    try:
        assert _spin_until(executor, lambda: len(odoms) >= 3, sim), 'no odometry'
        start = odoms[-1]
        assert quaternion_to_yaw(start.pose.pose.orientation) == pytest.approx(0.0)  # to goal
        for _ in range(3):
            send(math.nan, 0.0)
        assert _spin_until(executor, lambda: quaternion_to_yaw(
            odoms[-1].pose.pose.orientation) > 1.0, sim, every=lambda: send(0.0, 2.0))
        assert odoms[-1].twist.twist.angular.z > 0.0
        assert abs(odoms[-1].pose.pose.position.x - start.pose.pose.position.x) < 1e-9
        yaw = quaternion_to_yaw(odoms[-1].pose.pose.orientation)
        before = odoms[-1].pose.pose.position
        assert _spin_until(executor, lambda: math.hypot(
            odoms[-1].pose.pose.position.x - before.x,
            odoms[-1].pose.pose.position.y - before.y) > 0.3, sim, every=lambda: send(1.0, 0.0))
        moved = odoms[-1]
        heading = math.atan2(moved.twist.twist.linear.y, moved.twist.twist.linear.x)
        assert heading == pytest.approx(quaternion_to_yaw(moved.pose.pose.orientation), abs=1e-6)
        assert quaternion_to_yaw(moved.pose.pose.orientation) == pytest.approx(yaw, abs=0.2)
    finally:
        if sim.poll() is None:
            sim.terminate()
            sim.wait(timeout=10)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


TOPICS = {name: PREFIX + topic for name, topic in [
    ('odom_topic', '/odom'), ('ellipses_topic', '/ellipses'), ('goal_topic', '/goal_pose'),
    ('cmd_force_topic', '/cmd_force'), ('path_topic', '/planner/path'),
    ('cmd_vel_topic', '/cmd_vel')]}


def test_the_planner_node_commands_v_and_omega_of_the_point_ahead():
    context = rclpy.Context()
    rclpy.init(context=context)
    planner = PlannerNode(context=context, parameter_overrides=[
        Parameter('base_type', Parameter.Type.STRING, 'unicycle'),
        Parameter('max_ellipses', Parameter.Type.INTEGER, 2)] + [
        Parameter(name, Parameter.Type.STRING, topic) for name, topic in TOPICS.items()])
    peer = rclpy.create_node('unicycle_planner_peer', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(planner)
    executor.add_node(peer)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    twists: list[Twist] = []
    try:
        peer.create_subscription(Twist, TOPICS['cmd_vel_topic'], twists.append,
                                 qos.reliable(10))
        odom_pub = peer.create_publisher(Odometry, TOPICS['odom_topic'], qos.reliable(10))
        goal_pub = peer.create_publisher(PoseStamped, TOPICS['goal_topic'], qos.latched())
        ellipses_pub = peer.create_publisher(Float64MultiArray, TOPICS['ellipses_topic'],
                                             qos.reliable(5))
        assert _wait(lambda: twists), 'no cmd_vel without odometry'
        assert (twists[-1].linear.x, twists[-1].angular.z) == (0.0, 0.0)   # no odometry: stop
        # the robot faces +y, the goal is to its right (+x): it must turn right (omega < 0)
        goal_pub.publish(goal_to_pose_stamped((3.0, 0.0), 0.0, 'odom'))

        def robot() -> None:
            now = planner.get_clock().now().nanoseconds * 1e-9
            odom_pub.publish(state_to_odometry([0.0, 0.0, 0.0, 0.0], now, 'odom', 'base_link',
                                               math.pi / 2))
            ellipses_pub.publish(encode_tracks([]))
        assert _wait(lambda: twists and twists[-1].angular.z < -0.5, every=robot), \
            [(t.linear.x, t.angular.z) for t in twists[-3:]]
        assert abs(twists[-1].linear.x) < 0.2 * abs(twists[-1].angular.z)
        assert twists[-1].angular.z >= -6.0 - 1e-9                  # the turn-rate limit
        assert planner.config.vehicle_radius == pytest.approx(0.2)   # the parameter stays
        assert planner._planner.config.vehicle_radius == pytest.approx(0.3)  # + l for P
    finally:
        executor.shutdown()
        spinner.join(timeout=5.0)
        planner.destroy_node()
        peer.destroy_node()
        rclpy.try_shutdown(context=context)


def _wait(condition, every=None, timeout_s=TIMEOUT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if every is not None:
            every()
        if condition():
            return True
        time.sleep(0.02)
    return False
