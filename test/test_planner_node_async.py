"""
planner_node with ``solve_mode: async`` over Fast DDS, in process: it drives, and stops at once.

The unit tests (test_async_solve.py) hold the policy; this checks the wiring: a worker thread
solves while the timer keeps publishing, the robot is pushed toward the goal, the solves are
counted, and odometry that stops arriving gives zero force without waiting for a solve.
"""
import os

from ellipsoid_common.track import Track
from ellipsoid_nav.ellipse_array import encode_tracks
from ellipsoid_nav.nav_conversions import goal_to_pose_stamped, state_to_odometry
from ellipsoid_planner.point_mass import simulate_point_mass
from node_harness import spinning
import numpy as np
import pytest
from rclpy.parameter import Parameter
from test_planner_node import (input_publishers, node_topics, planner_maker, record_forces,
                               spin_until)

TOPICS = node_topics(f'/planner_async_test_{os.getpid()}')


@pytest.fixture
def ros():
    """Yield the async planner node, a peer node and the spinning executor; tear down."""
    make_planner = planner_maker(TOPICS, Parameter('solve_mode', Parameter.Type.STRING, 'async'))
    with spinning(make_planner, 'planner_async_test_peer') as (planner, peer, executor):
        yield planner, peer, executor


def test_async_node_drives_to_the_goal_side_and_stops_on_stale_odometry(ros):
    planner, peer, executor = ros
    forces = record_forces(peer, TOPICS)
    odom_pub, ellipse_pub, goal_pub = input_publishers(peer, TOPICS)
    assert spin_until(executor, lambda: odom_pub.get_subscription_count() > 0
                      and ellipse_pub.get_subscription_count() > 0
                      and goal_pub.get_subscription_count() > 0 and len(forces) > 0)
    now = peer.get_clock().now().nanoseconds * 1e-9
    goal_pub.publish(goal_to_pose_stamped((5.0, 0.0), now))
    robot = {'state': np.zeros(4), 'last': None}

    def step():
        """Integrate the newest force; publish odometry and a (static) ellipse each round."""
        stamp = peer.get_clock().now().nanoseconds * 1e-9
        last = robot['last'] if robot['last'] is not None else stamp
        force = forces[-1] if forces else np.zeros(2)
        robot['state'] = simulate_point_mass(robot['state'], force, min(stamp - last, 0.05))
        robot['last'] = stamp
        odom_pub.publish(state_to_odometry(robot['state'], stamp))
        ellipse_pub.publish(encode_tracks([Track(id=3, stamp=stamp, cx=2.5, cy=1.5, r1=0.3,
                                                 r2=0.6, theta=0.0)]))

    start = len(forces)
    assert spin_until(executor, lambda: robot['state'][0] > 0.3 and planner.counters['solves']
                      >= 3, step=step), (robot['state'], dict(planner.counters))
    recent = np.array(forces[start:])
    assert np.all(np.isfinite(recent))
    assert np.all(np.abs(recent) <= planner.config.u_max + 1e-9)
    assert np.max(recent[:, 0]) > 0.1                       # pushed toward the goal
    # Odometry stops: within odom_timeout (0.5 s) + a tick every force is zero, even while the
    # worker may still be solving.
    assert spin_until(executor, lambda: len(forces) > 3 and not np.any(forces[-1])
                      and not np.any(forces[-2]), timeout=3.0)
