"""
planner_node over Fast DDS, in process: a test node plays robot, perception and user.

The executor spins in a background thread; the test publishes and waits on conditions with a
timeout. Topic names carry the pid so parallel test runs that share a ROS domain cannot talk.
"""
import os
import time

from diagnostic_msgs.msg import DiagnosticArray
from ellipsoid_common.track import Track
from ellipsoid_nav import qos
from ellipsoid_nav.ellipse_array import encode_tracks
from ellipsoid_nav.nav_conversions import (goal_to_pose_stamped, state_to_odometry,
                                           wrench_stamped_to_force)
from ellipsoid_nav.planner_node import PlannerNode
from ellipsoid_planner.point_mass import simulate_point_mass
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from node_harness import spinning
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

TIMEOUT = 15.0   # [s] per condition; discovery takes 1-3 s


def node_topics(prefix: str) -> dict[str, str]:
    """Return the planner's topic parameters under ``prefix`` (one test module's graph)."""
    return {name: prefix + topic for name, topic in [
        ('odom_topic', '/odom'), ('ellipses_topic', '/ellipses'), ('goal_topic', '/goal_pose'),
        ('cmd_force_topic', '/cmd_force'), ('path_topic', '/planner/path')]}


def planner_maker(topics: dict[str, str], *extra: Parameter):
    """Return a ``make_node(context)`` for a 4-slot planner on ``topics``, plus ``extra``."""
    def make_planner(context):
        return PlannerNode(context=context, parameter_overrides=[
            Parameter('max_ellipses', Parameter.Type.INTEGER, 4), *extra] + [
            Parameter(name, Parameter.Type.STRING, topic) for name, topic in topics.items()])
    return make_planner


TOPICS = node_topics(f'/planner_test_{os.getpid()}')


@pytest.fixture
def ros():
    """Yield the planner node, a peer node and the spinning executor; tear down."""
    with spinning(planner_maker(TOPICS), 'planner_test_peer') as (planner, peer, executor):
        yield planner, peer, executor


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


def record_forces(peer, topics: dict[str, str] = TOPICS) -> list:
    """Subscribe ``peer`` to the planner's force output; return the list it fills [N]."""
    forces = []
    peer.create_subscription(WrenchStamped, topics['cmd_force_topic'],
                             lambda m: forces.append(wrench_stamped_to_force(m)),
                             qos.reliable(10))
    return forces


def input_publishers(peer, topics: dict[str, str] = TOPICS) -> tuple:
    """Return ``peer``'s odometry, ellipse and goal publishers to the planner on ``topics``."""
    return (peer.create_publisher(Odometry, topics['odom_topic'], qos.reliable(10)),
            peer.create_publisher(Float64MultiArray, topics['ellipses_topic'], qos.reliable(5)),
            peer.create_publisher(PoseStamped, topics['goal_topic'], qos.latched()))


def test_without_odometry_publishes_zero_force(ros):
    planner, peer, executor = ros
    forces = record_forces(peer)
    assert spin_until(executor, lambda: len(forces) >= 3)
    assert all(np.array_equal(f, [0.0, 0.0]) for f in forces)


def test_plans_with_odometry_ellipses_and_goal(ros):
    planner, peer, executor = ros
    forces, paths = record_forces(peer), []
    peer.create_subscription(Path, TOPICS['path_topic'], paths.append, qos.reliable(1))
    odom_pub, ellipse_pub, goal_pub = input_publishers(peer)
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


class Robot:
    """The peer's publishers: a robot holding 1 m/s towards +x, perception and a user."""

    def __init__(self, peer):
        self.peer = peer
        self.odom_pub = peer.create_publisher(Odometry, TOPICS['odom_topic'], qos.reliable(10))
        self.ellipse_pub = peer.create_publisher(Float64MultiArray, TOPICS['ellipses_topic'],
                                                 qos.reliable(5))
        self.goal_pub = peer.create_publisher(PoseStamped, TOPICS['goal_topic'], qos.latched())
        self.forces = record_forces(peer)
        self.odom_frames = ('odom', 'base_link')
        self.ellipses = None          # the message perception sends every step (None: silent)

    def now(self) -> float:
        return self.peer.get_clock().now().nanoseconds * 1e-9

    def step(self):
        """Publish odometry (and the ellipse message, if any): one 20 ms round."""
        self.odom_pub.publish(state_to_odometry([0.0, 0.0, 1.0, 0.0], self.now(),
                                                *self.odom_frames))
        if self.ellipses is not None:
            self.ellipse_pub.publish(self.ellipses)

    def connect(self, executor, goal_frame='odom'):
        """Wait for the planner's subscriptions, then send the goal (5, 0) in ``goal_frame``."""
        assert spin_until(executor, lambda: self.ellipse_pub.get_subscription_count() > 0
                          and self.goal_pub.get_subscription_count() > 0
                          and self.odom_pub.get_subscription_count() > 0, step=self.step)
        self.goal_pub.publish(goal_to_pose_stamped((5.0, 0.0), self.now(), goal_frame))

    def braking(self) -> bool:
        """Tell whether the last force brakes the 1 m/s motion."""
        return bool(self.forces) and self.forces[-1][0] < -1e-3


def wall_ahead(stamp: float, **changes) -> Float64MultiArray:
    """Return an /ellipses message: an r = 0.5 m ellipse dead ahead, with some values changed."""
    values = {'id': 1, 'stamp': stamp, 'cx': 2.5, 'cy': 0.0, 'r1': 0.5, 'r2': 0.5, 'theta': 0.0}
    values.update(changes)
    return encode_tracks([Track(**values)])


def test_stale_ellipses_brake_and_planning_resumes_by_itself(ros):
    """Perception goes silent: brake within ellipses_timeout, plan again when it returns."""
    planner, peer, executor = ros
    robot = Robot(peer)
    robot.ellipses = wall_ahead(robot.now())
    robot.connect(executor)
    assert spin_until(executor, lambda: planner.counters['solves'] > 3, step=robot.step)
    robot.ellipses = None                                     # perception crashed
    assert spin_until(executor, lambda: planner.guard.decision == 'stale_ellipses'
                      and robot.braking(), step=robot.step)
    assert planner.counters['stale_ellipses'] >= 1
    solves = planner.counters['solves']
    assert spin_until(executor, lambda: planner.counters['stale_ellipses'] >= 5,
                      step=robot.step)
    assert planner.counters['solves'] == solves               # never planned blind
    robot.ellipses = wall_ahead(robot.now())                  # perception is back
    assert spin_until(executor, lambda: planner.counters['solves'] > solves + 3
                      and planner.guard.decision == 'ok', step=robot.step)


def test_an_unusable_row_refuses_the_message_and_it_ages_out(ros):
    """A NaN radius dead ahead is not dropped: the message is refused, the robot brakes."""
    planner, peer, executor = ros
    robot = Robot(peer)
    robot.ellipses = wall_ahead(robot.now())
    robot.connect(executor)
    assert spin_until(executor, lambda: planner.counters['solves'] > 3, step=robot.step)
    robot.ellipses = wall_ahead(robot.now(), r1=float('nan'))
    assert spin_until(executor, lambda: planner.guard.decision == 'stale_ellipses'
                      and robot.braking(), step=robot.step)
    assert planner.counters['rejected_ellipse_messages'] >= 1
    assert planner.counters['rows_unusable_shape'] >= 1
    robot.ellipses = wall_ahead(robot.now(), vx=float('nan'))   # kept as static, grown
    assert spin_until(executor, lambda: planner.guard.decision == 'ok'
                      and planner.counters['rows_unusable_velocity'] >= 3, step=robot.step)


@pytest.mark.parametrize('frames', [('map', 'base_link'), ('odom', 'robot_2/base_link')])
def test_odometry_in_another_frame_is_refused_and_the_robot_stays_safe(ros, frames):
    planner, peer, executor = ros
    robot = Robot(peer)
    robot.odom_frames = frames
    robot.ellipses = wall_ahead(robot.now())
    robot.connect(executor)
    assert spin_until(executor, lambda: planner.counters['rejected_odom_frame'] >= 10
                      and len(robot.forces) >= 5, step=robot.step)
    assert all(np.array_equal(f, [0.0, 0.0]) for f in robot.forces)     # no odometry: zero
    assert planner.counters['solves'] == 0 and planner.guard.decision == 'no_odom'


def test_a_goal_in_another_frame_is_refused(ros):
    planner, peer, executor = ros
    robot = Robot(peer)
    robot.ellipses = wall_ahead(robot.now())
    robot.connect(executor, goal_frame='map')
    assert spin_until(executor, lambda: planner.counters['rejected_goal_frame'] >= 1
                      and planner.guard.decision == 'no_goal' and robot.braking(),
                      step=robot.step)
    assert planner.counters['solves'] == 0


def test_ten_thousand_ellipses_at_20_hz_keep_the_force_rate(ros):
    """Once 2.6 Hz with 0.48 s gaps (163 ms decoding alone); the nearest 100 rows are used."""
    planner, peer, executor = ros
    robot = Robot(peer)
    rng = np.random.default_rng(1)
    robot.ellipses = encode_tracks([
        Track(id=k, stamp=robot.now(), cx=float(x), cy=float(y), r1=0.2, r2=0.3, theta=0.0)
        for k, (x, y) in enumerate(rng.uniform([3.0, -50.0], [50.0, 50.0], (10_000, 2)))])
    sent = {'last': 0.0}

    def step():      # odometry every 20 ms, the big message every 50 ms (20 Hz)
        ellipses, robot.ellipses = robot.ellipses, None
        robot.step()
        robot.ellipses = ellipses
        if time.monotonic() - sent['last'] >= 0.05:
            robot.ellipse_pub.publish(ellipses)
            sent['last'] = time.monotonic()

    robot.connect(executor)
    assert spin_until(executor, lambda: planner.counters['solves'] > 3, step=step)
    arrivals = []
    robot.peer.create_subscription(WrenchStamped, TOPICS['cmd_force_topic'],
                                   lambda m: arrivals.append(time.monotonic()), qos.reliable(10))
    assert spin_until(executor, lambda: len(arrivals) > 0, step=step)
    start = time.monotonic()
    spin_until(executor, lambda: time.monotonic() - start > 3.0, timeout=5.0, step=step)
    arrivals = np.array(arrivals)
    rate = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])
    assert rate > 14.0 and np.max(np.diff(arrivals)) < 0.3, (rate, np.max(np.diff(arrivals)))
    assert planner.counters['ellipses_capped'] >= 9_900
    assert planner.guard.decision == 'ok'


def test_diagnostics_carry_the_safety_counters_and_the_decision(ros):
    planner, peer, executor = ros
    statuses = []
    peer.create_subscription(DiagnosticArray, '/diagnostics',
                             lambda m: statuses.extend(m.status), qos.reliable(10))
    assert spin_until(executor, lambda: any('planner' in s.name for s in statuses))
    values = {kv.key: kv.value for kv in statuses[-1].values}
    for key in ('stale_ellipses', 'rejected_ellipse_messages', 'rows_unusable_shape',
                'rows_unusable_velocity', 'ellipses_capped', 'rejected_odom_frame',
                'rejected_goal_frame', 'decision', 'solves', 'solve_ms_median'):
        assert key in values, values
    assert values['decision'] == 'no_odom'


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
