"""sim_world_node as a REAL process: clouds and odometry over DDS, force moves the vehicle."""
import json
import math
import subprocess
import time

from ellipsoid_nav import qos
from ellipsoid_nav.ellipse_array import decode_table
from ellipsoid_nav.sensor_conversions import cloud_to_xy
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry
from node_harness import start_sim
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan, PointCloud2
from sim_world.world import OBSTACLE_STATE_FIELDS
from std_msgs.msg import Float64MultiArray, String
from visualization_msgs.msg import MarkerArray

TIMEOUT_S = 20.0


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
        points = cloud_to_xy(cloud)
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

        # watchdog: without commands the base brakes to a stop (command_timeout_action: brake)
        v0 = moving.twist.twist.linear.y
        assert probe.spin_until(lambda: abs(probe.last_odom().twist.twist.linear.y) < 1e-9,
                                timeout_s=0.3 + v0 / 20.0 + 1.0), 'the base did not stop'
        stopped_y = probe.last_odom().pose.pose.position.y
        probe.spin_until(lambda: False, timeout_s=0.3)
        assert probe.last_odom().pose.pose.position.y == pytest.approx(stopped_y, abs=1e-9)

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


def test_lockstep_waits_for_perception_then_the_planner(probe):
    """In lockstep the world steps only once frame t is answered: clock held, then released."""
    from ellipsoid_nav.ellipse_array import encode_tracks
    from ellipsoid_common.track import Track
    ready_topic = '/lockstep_test_ready'
    answer_pub = probe.node.create_publisher(Float64MultiArray, ready_topic, qos.reliable(5))
    sim = start_sim('scenario:=map-4', 'publish_clock:=true', 'lockstep:=true',
                    f'ready_topic:={ready_topic}', 'wait_for_subscribers:=true',
                    'start_delay_s:=0.0', 'lockstep_timeout_s:=60.0', 'ground_truth_every:=100')
    probe.process = sim

    def stamps() -> list[float]:
        return [round(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, 6)
                for m in probe.msgs['/obstacles/points']]

    def clock() -> float:
        c = probe.msgs['/clock'][-1].clock if probe.msgs['/clock'] else None
        return -1.0 if c is None else round(c.sec + 1e-9 * c.nanosec, 6)

    def answer(t: float) -> None:
        """Send what perception would for frame t: one ellipse stamped t."""
        answer_pub.publish(encode_tracks([Track(id=1, stamp=t, cx=0.0, cy=0.0, r1=0.1, r2=0.2,
                                                theta=0.0)]))

    def command(t: float) -> None:
        msg = WrenchStamped()
        msg.header.frame_id = 'odom'
        msg.header.stamp.sec, msg.header.stamp.nanosec = 0, int(round(t * 1e9))
        msg.wrench.force.y = 2.0
        probe.force_pub.publish(msg)

    try:
        # hold at t = 0: the t = 0 frame is resent until "perception" answers it
        assert probe.spin_until(lambda: stamps() and answer_pub.get_subscription_count() > 0)
        answered = [0]

        def answer_each_new_t0_frame() -> None:
            if len(stamps()) > answered[0] and 0.05 not in stamps():
                answered[0] = len(stamps())
                answer(0.0)      # a late duplicate is stamped 0: stale for frame 0.05

        assert probe.spin_until(lambda: 0.05 in stamps(), every=answer_each_new_t0_frame)
        # frame 0.05 is out, unanswered: no new frame and /clock stays at 0 (rtf 1 would have
        # run 20 frames in this second)
        probe.spin_until(lambda: False, timeout_s=1.0)
        assert max(stamps()) == 0.05 and clock() == 0.0
        # perception answers: /clock is released to 0.05; the planner has not: still no step
        answer(0.0)                                   # stale (frame 0): ignored
        probe.spin_until(lambda: False, timeout_s=0.3)
        assert clock() == 0.0
        answer(0.05)
        assert probe.spin_until(lambda: clock() == 0.05)
        probe.spin_until(lambda: False, timeout_s=0.5)
        assert max(stamps()) == 0.05
        # a stale command (stamped before the frame) does not count; a fresh one steps the world
        command(0.0)
        probe.spin_until(lambda: False, timeout_s=0.5)
        assert max(stamps()) == 0.05
        command(0.05)
        assert probe.spin_until(lambda: 0.1 in stamps())
        # answer ten frames as the loop would: every frame, none skipped, force applied
        for k in range(2, 12):
            t = round(0.05 * k, 6)
            if k % 2:
                answer(t - 0.05)
            else:
                answer_pub.publish(encode_tracks([]))     # an empty world: no stamp
            assert probe.spin_until(lambda: clock() == round(t - 0.05, 6))
            command(t - 0.05)
            assert probe.spin_until(lambda: t in stamps()), (t, stamps()[-3:])
        assert sorted(set(stamps())) == [round(0.05 * k, 6) for k in range(12)]
        assert probe.last_odom().twist.twist.linear.y > 0.0
    finally:
        log = stop(sim)
    assert 'lockstep' in log and 'stepping anyway' not in log


def test_lidar_start_gate_accepts_a_scan_only_subscriber():
    """
    Start the episode for a perception that reads only ``/scan`` (config/perception_lidar.yaml).

    Nobody subscribes to the cloud (a demo without the recorder): the sim must not hold t = 0
    forever waiting for a cloud subscriber.
    """
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('scan_only_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    clocks: list[float] = []
    node.create_subscription(LaserScan, '/scan', lambda msg: None, qos.sensor_data())
    node.create_subscription(Clock, '/clock', lambda msg: clocks.append(
        msg.clock.sec + 1e-9 * msg.clock.nanosec), qos.reliable(1))
    node.create_publisher(WrenchStamped, '/cmd_force', qos.reliable(10))
    sim = start_sim('scenario:=map-5', 'sensing_mode:=lidar', 'publish_clock:=true',
                    'wait_for_subscribers:=true', 'start_delay_s:=0.0')
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while time.monotonic() < deadline and not (clocks and clocks[-1] > 0.0):
            assert sim.poll() is None, sim.stdout.read()
            executor.spin_once(timeout_sec=0.05)
        assert clocks and clocks[-1] > 0.0, 'the sim held t = 0 with a /scan subscriber'
        assert node.count_subscribers('/obstacles/points') == 0
    finally:
        stop(sim)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
