"""sim_world_node as a REAL process: clouds and odometry over DDS, force moves the vehicle."""
import json
import math
from pathlib import Path
import subprocess
import sys
import time

from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan, PointCloud2
from std_msgs.msg import Float64MultiArray, String
from visualization_msgs.msg import MarkerArray

from ellipsoid_nav import qos
from ellipsoid_nav.ellipse_array import decode_table
from ellipsoid_nav.sensor_conversions import cloud_to_xy
from sim_world.world import OBSTACLE_STATE_FIELDS

TIMEOUT_S = 20.0


def start_sim(*params: str) -> subprocess.Popen:
    script = Path(sys.executable).parent / 'sim_world_node'
    command = [str(script)] if script.exists() else [sys.executable, '-m', 'sim_world.node']
    args = ['--ros-args']
    for param in params:
        args += ['-p', param]
    return subprocess.Popen(command + args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def stop(process: subprocess.Popen) -> str:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.stdout.read() if process.stdout else ''


class Probe:
    """A test-side node that records the sim's topics and sends forces."""

    def __init__(self, context: Context):
        self.node = rclpy.create_node('sim_probe', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.msgs: dict[str, list] = {}
        self.process: subprocess.Popen | None = None   # the sim under test, to fail fast
        for topic, kind, profile in (
                ('/obstacles/points', PointCloud2, qos.sensor_data()),
                ('/scan', LaserScan, qos.sensor_data()),
                ('/odom', Odometry, qos.reliable(10)),
                ('/sim/obstacle_states', Float64MultiArray, qos.reliable(10)),
                ('/sim/ground_truth', MarkerArray, qos.reliable(5)),
                ('/goal_pose', PoseStamped, qos.latched()),
                ('/sim/outcome', String, qos.latched()),
                ('/clock', Clock, qos.reliable(1))):
            self.msgs[topic] = []
            self.node.create_subscription(kind, topic,
                                          lambda msg, t=topic: self.msgs[t].append(msg), profile)
        self.force_pub = self.node.create_publisher(WrenchStamped, '/cmd_force',
                                                    qos.reliable(10))

    def spin_until(self, condition, timeout_s: float = TIMEOUT_S, every=None) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process is not None and self.process.poll() not in (None, 0):
                raise AssertionError(f'sim_world_node died: {self.process.stdout.read()}')
            if every is not None:
                every()
            self.executor.spin_once(timeout_sec=0.05)
            if condition():
                return True
        return False

    def send(self, fx: float, fy: float) -> None:
        msg = WrenchStamped()
        msg.header.frame_id = 'odom'
        msg.wrench.force.x, msg.wrench.force.y = float(fx), float(fy)
        self.force_pub.publish(msg)

    def last_odom(self) -> Odometry:
        return self.msgs['/odom'][-1]


@pytest.fixture
def probe():
    context = Context()
    rclpy.init(context=context)
    probe = Probe(context)
    try:
        yield probe
    finally:
        probe.executor.shutdown()
        probe.node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_node_publishes_cloud_and_odometry_and_a_force_moves_the_vehicle(probe):
    sim = start_sim('scenario:=map-4', 'wait_for_subscribers:=true', 'start_delay_s:=0.0',
                    'exit_on_outcome:=true', 'exit_linger_s:=1.0', 'command_timeout_s:=0.3')
    probe.process = sim
    try:
        # the sim holds t = 0 until our cloud subscription and force publisher are matched
        assert probe.spin_until(lambda: len(probe.msgs['/obstacles/points']) >= 3), \
            'no cloud received'
        cloud = probe.msgs['/obstacles/points'][-1]
        points, _ = cloud_to_xy(cloud, 100000)
        assert cloud.header.frame_id == 'odom' and points.shape == (908, 2)
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
                  for m in probe.msgs['/obstacles/points'][-3:]]
        assert np.allclose(np.diff(stamps), 0.05, atol=1e-6)      # exact sim-time stamps

        assert probe.spin_until(lambda: probe.msgs['/goal_pose'] and probe.msgs['/odom']
                                and probe.msgs['/sim/obstacle_states']
                                and probe.msgs['/sim/ground_truth'])
        goal = probe.msgs['/goal_pose'][-1].pose.position
        assert (goal.x, goal.y) == (4.5, 0.0)
        odom = probe.last_odom()
        assert (odom.header.frame_id, odom.child_frame_id) == ('odom', 'base_link')
        assert odom.pose.pose.position.x == pytest.approx(-4.5)
        fields, rows = decode_table(probe.msgs['/sim/obstacle_states'][-1],
                                    OBSTACLE_STATE_FIELDS)
        assert rows.shape == (3, 7) and rows[:, fields.index('omega')].tolist() == [
            0.0, 0.0, pytest.approx(math.pi / 2)]

        # bad commands are rejected, never integrated
        for _ in range(3):
            probe.send(math.nan, 0.0)
            probe.send(0.0, 1e6)
        probe.spin_until(lambda: False, timeout_s=0.3)
        assert abs(probe.last_odom().twist.twist.linear.y) < 1e-12

        # a small force moves the vehicle up, as the point mass says (y = F t^2 / 2)
        assert probe.spin_until(lambda: probe.last_odom().pose.pose.position.y > 0.2,
                                every=lambda: probe.send(0.0, 2.0))
        moving = probe.last_odom()
        assert moving.twist.twist.linear.y > 0.0
        assert abs(moving.pose.pose.position.x + 4.5) < 1e-9

        # watchdog: without commands the force drops to zero and the vehicle coasts
        probe.spin_until(lambda: False, timeout_s=0.8)
        v1 = probe.last_odom().twist.twist.linear.y
        probe.spin_until(lambda: False, timeout_s=0.3)
        assert probe.last_odom().twist.twist.linear.y == pytest.approx(v1, abs=1e-12)

        # drive into the upper wall: the episode ends as 'collided' and the process exits
        assert probe.spin_until(lambda: probe.msgs['/sim/outcome'],
                                every=lambda: probe.send(0.0, 20.0)), 'no outcome'
        outcome = json.loads(probe.msgs['/sim/outcome'][-1].data)
        assert outcome['status'] == 'collided' and outcome['collided_with'] == 1
        assert outcome['rejected_commands'] >= 6
        assert sim.wait(timeout=10) == 0
    finally:
        log = stop(sim)
    assert 'episode collided' in log


def test_node_lidar_mode_publishes_scan_and_clock(probe):
    sim = start_sim('scenario:=map-5', 'sensing_mode:=lidar', 'publish_clock:=true',
                    'wait_for_subscribers:=false', 'start_delay_s:=0.0')
    probe.process = sim
    try:
        assert probe.spin_until(lambda: len(probe.msgs['/scan']) >= 2
                                and len(probe.msgs['/clock']) >= 2
                                and probe.msgs['/obstacles/points']), 'no scan or clock'
        scan = probe.msgs['/scan'][-1]
        assert len(scan.ranges) == 360 and scan.header.frame_id == 'base_link'
        finite = np.isfinite(np.asarray(scan.ranges))
        assert 0 < finite.sum() <= 360
        cloud = probe.msgs['/obstacles/points'][-1]
        assert cloud.width == finite.sum()
        # stamps are sim time with publish_clock: small, and the clock runs
        assert scan.header.stamp.sec < 100
        clocks = [c.clock.sec + 1e-9 * c.clock.nanosec for c in probe.msgs['/clock']]
        assert clocks[-1] > clocks[0]
    finally:
        stop(sim)
