"""
Fault injection on a real ``sim_world_node`` process (issue 12).

The planner is killed in the free-running loop.

The test plays the planner: it pushes the vehicle to 4 m/s with ``/cmd_force``, then falls
silent as a killed planner does. A real base brakes to a stop on a command timeout (the sim's
default ``command_timeout_action: brake``, at most ``max_force_n``); coasting stays available
as ``coast`` for experiments. The world is an empty plane (one far obstacle), so nothing but
the watchdog ends the motion.
"""
from __future__ import annotations

from pathlib import Path

from ellipsoid_nav import qos
from fault_graph import Peer, start_graph, STARTUP_TIMEOUT_S, wait_for
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np

COMMAND_TIMEOUT_S = 0.3     # the sim's watchdog [s]
MAX_FORCE_N = 20.0          # the sim's force bound: the brake's deceleration on 1 kg [m/s^2]
LAUNCH_SPEED = 4.0          # [m/s] when the "planner" dies
PUSH_N = 5.0                # the "planner's" force [N] (it holds for the timeout after it died)
SETTLE_S = 0.5              # slack beyond timeout + braking time [s]

EMPTY_PLANE = """
name: empty-plane
description: one far obstacle; the vehicle drives along +x
start: [0.0, 0.0]
goal: [1000.0, 0.0]
time_limit_s: 120.0
goal_tolerance_m: 0.3
vehicle_radius_m: 0.2
expected_ellipses: 1
optimal_clusters: 1
bounds: [-5.0, -5.0, 100.0, 60.0]
obstacles:
  - {id: 1, kind: box, params: {length: 1.0, width: 1.0}, pose: [0.0, 50.0, 0.0], n_points: 20}
"""


def odometry_rows(peer: Peer) -> np.ndarray:
    """Return ``(wall [s], x [m], vx [m/s])`` of every odometry message so far."""
    rows = [(wall, m.pose.pose.position.x, m.twist.twist.linear.x)
            for wall, m in peer.messages('/odom')]
    return np.array(rows, dtype=float).reshape(-1, 3)


def launch_and_go_silent(tmp_path: Path, action: str | None
                         ) -> tuple[np.ndarray, float, object]:
    """
    Start the sim, push the vehicle to ``LAUNCH_SPEED``, stop commanding; return the odometry.

    :returns: odometry rows, the wall time of the last command [s], and the node's
        ``command_timeout_action`` (None when it has no such parameter).
    """
    scenario = tmp_path / 'empty_plane.yaml'
    scenario.write_text(EMPTY_PLANE, encoding='utf-8')
    parameters = {'scenario': str(scenario), 'wait_for_subscribers': False,
                  'start_delay_s': 0.0, 'command_timeout_s': COMMAND_TIMEOUT_S,
                  'ready_topic': ''}
    if action is not None:
        parameters['command_timeout_action'] = action
    graph = start_graph(tmp_path / 'logs', use_sim_time=False)
    peer = Peer('sim_fault_peer')
    try:
        sim = graph.start('sim_world_node', parameters=parameters, use_sim_time=False)
        peer.record('/odom', Odometry, qos.reliable(100))
        force_pub = peer.node.create_publisher(WrenchStamped, '/cmd_force', qos.reliable(10))
        assert wait_for(lambda: force_pub.get_subscription_count() > 0
                        and len(peer.messages('/odom')) > 2, STARTUP_TIMEOUT_S, [sim]), \
            sim.log_tail()

        def push() -> None:
            msg = WrenchStamped()
            msg.header.frame_id = 'odom'
            msg.wrench.force.x = PUSH_N
            force_pub.publish(msg)

        assert wait_for(lambda: odometry_rows(peer)[-1, 2] >= LAUNCH_SPEED, 10.0, [sim],
                        every=push, period_s=0.02), 'the vehicle never reached launch speed'
        last_command = odometry_rows(peer)[-1, 0]    # no command after this
        peak = LAUNCH_SPEED + PUSH_N * COMMAND_TIMEOUT_S
        stop_in = COMMAND_TIMEOUT_S + peak / MAX_FORCE_N + SETTLE_S
        wait_for(lambda: False, stop_in + 1.0, [sim])
        value = peer.get_parameter('sim_world_node', 'command_timeout_action', [sim])
        return odometry_rows(peer), last_command, value
    finally:
        graph.stop()
        peer.close()


def after(rows: np.ndarray, wall: float) -> np.ndarray:
    """Return the rows received after ``wall`` [s]."""
    return rows[rows[:, 0] > wall]


def test_planner_killed_the_base_brakes_to_a_stop(tmp_path):
    """Default watchdog: the vehicle stops within timeout + v / a_max, no coasting."""
    rows, last_command, action = launch_and_go_silent(tmp_path, None)
    peak = float(np.max(after(rows, last_command)[:, 2]))
    late = after(rows, last_command + COMMAND_TIMEOUT_S + peak / MAX_FORCE_N + SETTLE_S)
    assert len(late) > 5, 'no odometry after the watchdog deadline'
    stopped = bool(np.all(np.abs(late[:, 2]) < 0.05))
    assert stopped, \
        f'still {late[-1, 2]:.2f} m/s, {late[-1, 0] - last_command:.1f} s after the last command'
    travelled = float(rows[-1, 1] - after(rows, last_command)[0, 1])
    bound = peak * (COMMAND_TIMEOUT_S + 0.2) + peak ** 2 / (2 * MAX_FORCE_N) + 0.3
    assert travelled < bound, f'drove {travelled:.2f} m after the last command (> {bound:.2f})'
    assert action == 'brake', f'default command_timeout_action is {action!r}'


def test_coasting_on_a_command_timeout_stays_available(tmp_path):
    """``command_timeout_action: coast`` is today's zero force: the speed is kept."""
    rows, last_command, action = launch_and_go_silent(tmp_path, 'coast')
    assert action == 'coast', f'command_timeout_action is {action!r}'
    late = after(rows, last_command + COMMAND_TIMEOUT_S + 0.5)
    coasting = len(late) > 5 and bool(np.all(late[:, 2] > LAUNCH_SPEED - 0.5))
    assert coasting, late[-3:]
