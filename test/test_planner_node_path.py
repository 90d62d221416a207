"""planner_node's global path input over Fast DDS, in process: refused frame, followed, cleared."""
import os
import time

from ellipsoid_nav import qos
from ellipsoid_nav.ellipse_array import encode_tracks
from ellipsoid_nav.nav_conversions import (path_to_points, state_to_odometry, trajectory_to_path,
                                           wrench_stamped_to_force)
from ellipsoid_nav.planner_node import PlannerNode
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry, Path
from node_harness import spinning
import numpy as np
from numpy.testing import assert_allclose
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

TIMEOUT = 15.0   # [s] per condition; discovery takes 1-3 s
PREFIX = f'/planner_path_test_{os.getpid()}'
TOPICS = {name: PREFIX + topic for name, topic in [
    ('odom_topic', '/odom'), ('ellipses_topic', '/ellipses'), ('goal_topic', '/goal_pose'),
    ('cmd_force_topic', '/cmd_force'), ('path_topic', '/planner/path'),
    ('path_topic_in', '/plan')]}
L_PATH = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]])


@pytest.fixture
def ros():
    """Yield the planner node and a peer node, spinning; tear down."""
    def make_planner(context):
        return PlannerNode(context=context, parameter_overrides=[
            Parameter('max_ellipses', Parameter.Type.INTEGER, 2)] + [
            Parameter(name, Parameter.Type.STRING, topic) for name, topic in TOPICS.items()])
    with spinning(make_planner, 'planner_path_test_peer') as (planner, peer, executor):
        yield planner, peer


def wait_for(condition, step, timeout=TIMEOUT) -> bool:
    """Run ``step`` every 20 ms until ``condition()`` holds; False on timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        step()
        if condition():
            return True
        time.sleep(0.02)
    return False


def as_path(points: np.ndarray, frame: str) -> Path:
    """Return a ``nav_msgs/Path`` through ``points`` (n, 2) in ``frame``."""
    states = np.zeros((len(points), 4))
    states[:, 0:2] = points
    return trajectory_to_path(states, frame, 0.0, 0.1)


def test_path_to_points_reads_the_positions():
    assert_allclose(path_to_points(as_path(L_PATH, 'odom')), L_PATH)
    assert path_to_points(Path()).shape == (0, 2)


def test_a_path_is_checked_followed_and_cleared(ros):
    planner, peer = ros
    forces = []
    peer.create_subscription(WrenchStamped, TOPICS['cmd_force_topic'],
                             lambda m: forces.append(wrench_stamped_to_force(m)),
                             qos.reliable(10))
    odom_pub = peer.create_publisher(Odometry, TOPICS['odom_topic'], qos.reliable(10))
    ellipse_pub = peer.create_publisher(Float64MultiArray, TOPICS['ellipses_topic'],
                                        qos.reliable(5))
    path_pub = peer.create_publisher(Path, TOPICS['path_topic_in'], qos.reliable(1))

    def step():     # a robot at rest at the origin, perception seeing free space
        stamp = peer.get_clock().now().nanoseconds * 1e-9
        odom_pub.publish(state_to_odometry(np.zeros(4), stamp))
        ellipse_pub.publish(encode_tracks([]))

    assert wait_for(lambda: path_pub.get_subscription_count() > 0
                    and planner.guard.decision == 'no_goal', step)
    path_pub.publish(as_path(L_PATH, 'map'))
    assert wait_for(lambda: planner.counters['rejected_path_frame'] >= 1, step)
    assert planner.guard.decision == 'no_goal'
    path_pub.publish(as_path(L_PATH, 'odom'))
    assert wait_for(lambda: planner.guard.decision == 'ok' and planner.counters['solves'] > 2,
                    step)
    assert forces[-1][0] > 1.0 and abs(forces[-1][1]) < 1.0    # toward the carrot (2, 0)
    path_pub.publish(Path(header=as_path(L_PATH, 'odom').header))   # empty: clears it
    assert wait_for(lambda: planner.guard.decision == 'no_goal', step)
