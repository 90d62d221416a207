"""``planner_node``: the ROS shell around :class:`ellipsoid_planner.mpc.MpcPlanner`.

Subscriptions only store the latest odometry, ellipses and goal; a timer at ``control_rate_hz``
(its own mutually exclusive callback group, so a slow solve never starves the subscriptions)
plans and publishes ``/cmd_force`` (WrenchStamped, force in ``odom`` [N]) and ``/planner/path``.

Safety rules (issue 4): no odometry yet, or odometry older than ``odom_timeout`` → zero force
(the loop cannot be closed: a brake computed from a stale velocity would push forever); no goal
or goal reached → brake (hold position); no ellipse message yet → brake too
(``wait_for_ellipses``, default) or plan in free space; ellipses older than
``ellipses_timeout`` → still used, extrapolated from their stamps, and logged; an empty
ellipse message means free space.
Non-finite odometry or goals are rejected and counted. ``t_now`` is ``self.get_clock().now()``
(honours ``use_sim_time``); track stamps come from the messages.
"""
from __future__ import annotations

import collections
import threading
from collections import Counter
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist, WrenchStamped
from nav_msgs.msg import Odometry, Path
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from ellipsoid_nav import qos
from ellipsoid_nav.executors import spin_node
from ellipsoid_nav.diagnostics import diagnostic_array, timing_values
from ellipsoid_nav.ellipse_array import TableFormatError, decode_tracks
from ellipsoid_nav.nav_conversions import (force_to_wrench_stamped, odometry_to_state,
                                           pose_stamped_to_goal, seconds_to_stamp,
                                           trajectory_to_path)
from ellipsoid_nav.ros_params import declare_config
from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.mpc import MpcPlanner, MpcResult


@dataclass
class _Inputs:
    """The latest inputs, written by subscriptions and read by the timer (under a lock)."""

    state: np.ndarray | None = None      # [px, py, vx, vy]
    odom_received: float = 0.0           # node clock [s]
    goal: np.ndarray | None = None       # [x, y]
    tracks: tuple[Track, ...] = ()
    ellipses_received: float | None = None   # node clock [s]; None = never


class PlannerNode(Node):
    """MPC planner: odometry + ellipses + goal in, force commands and the predicted path out."""

    def __init__(self, **kwargs):
        super().__init__('planner_node', **kwargs)
        self.config = declare_config(self, PlannerConfig, on_change=self._on_config)
        self.node_config = declare_config(self, PlannerNodeConfig,
                                          on_change=self._on_node_config)
        self.counters: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._inputs = _Inputs()
        self._planner: MpcPlanner | None = None      # built by a one-shot timer, not here
        self._pending_config: PlannerConfig | None = None
        self._solve_ms: list[float] = []
        self._recent_solve_ms: collections.deque[float] = collections.deque(maxlen=200)
        ncfg = self.node_config

        self._force_pub = self.create_publisher(WrenchStamped, ncfg.cmd_force_topic,
                                                qos.reliable(10))
        self._path_pub = self.create_publisher(Path, ncfg.path_topic, qos.reliable(1))
        self._vel_pub = (self.create_publisher(Twist, ncfg.cmd_vel_topic, qos.reliable(10))
                         if ncfg.publish_cmd_vel else None)
        self.create_subscription(Odometry, ncfg.odom_topic, self._on_odom, qos.reliable(10))
        self.create_subscription(Float64MultiArray, ncfg.ellipses_topic, self._on_ellipses,
                                 qos.reliable(5))
        self.create_subscription(PoseStamped, ncfg.goal_topic, self._on_goal, qos.latched())
        solve_group = MutuallyExclusiveCallbackGroup()
        self._timer = self.create_timer(1.0 / ncfg.control_rate_hz, self._on_timer,
                                        callback_group=solve_group)
        # Build and warm up the NLP at once on the steady clock: under use_sim_time the control
        # timer first fires only when /clock moves, and a first solve that also builds the
        # solver would then cost the episode its first ~0.1 s.
        self._build_timer = self.create_timer(0.0, self._build_once, callback_group=solve_group,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                      qos.reliable(10))
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._last_summary = self._now()
        self.get_logger().info(
            f'planner_node: N={self.config.horizon}, dt={self.config.dt} s, '
            f'{self.config.max_ellipses} ellipse slots, {ncfg.control_rate_hz} Hz, '
            f'{ncfg.odom_topic} + {ncfg.ellipses_topic} + {ncfg.goal_topic} -> '
            f'{ncfg.cmd_force_topic}')

    # ------------------------------------------------------------ parameters
    def _on_config(self, config: PlannerConfig) -> None:
        """A changed MPC parameter: rebuild the NLP on the next tick (never here)."""
        if config != self.config:
            self._pending_config = config

    def _on_node_config(self, config: PlannerNodeConfig) -> None:
        """Timeouts and logging apply at once; topics and the rate need a restart."""
        self.node_config = config

    # ------------------------------------------------------------ subscriptions: store only
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_odom(self, msg: Odometry) -> None:
        _, state = odometry_to_state(msg, self.node_config.twist_in_child_frame)
        if not np.all(np.isfinite(state)):
            self.counters['rejected_odom'] += 1
            self.get_logger().warning(
                f'rejected non-finite odometry ({self.counters["rejected_odom"]} so far)',
                throttle_duration_sec=2.0)
            return
        with self._lock:
            self._inputs.state = state
            self._inputs.odom_received = self._now()

    def _on_goal(self, msg: PoseStamped) -> None:
        goal = pose_stamped_to_goal(msg)
        if not np.all(np.isfinite(goal)):
            self.counters['rejected_goal'] += 1
            self.get_logger().warning(
                f'rejected non-finite goal ({self.counters["rejected_goal"]} so far)',
                throttle_duration_sec=2.0)
            return
        if msg.header.frame_id and msg.header.frame_id != self.node_config.frame_id:
            self.get_logger().warning(
                f'goal frame {msg.header.frame_id!r} is not {self.node_config.frame_id!r}; '
                'used as if it were (no tf here)', throttle_duration_sec=5.0)
        with self._lock:
            self._inputs.goal = goal
        self.get_logger().info(f'new goal ({goal[0]:.2f}, {goal[1]:.2f})')

    def _on_ellipses(self, msg: Float64MultiArray) -> None:
        try:
            tracks = tuple(decode_tracks(msg))
        except TableFormatError as error:
            self.counters['bad_ellipses'] += 1
            self.get_logger().warning(
                f'rejected ellipse message: {error} ({self.counters["bad_ellipses"]} so far)',
                throttle_duration_sec=2.0)
            return
        with self._lock:
            self._inputs.tracks = tracks
            self._inputs.ellipses_received = self._now()

    # ------------------------------------------------------------ timer: plan and publish
    def _on_timer(self) -> None:
        if self._pending_config is not None or self._planner is None:
            self._rebuild()
        now = self._now()
        with self._lock:
            inputs = _Inputs(**vars(self._inputs))
        ncfg = self.node_config
        logger = self.get_logger()
        if inputs.state is None:
            logger.warning('no odometry yet: publishing zero force', throttle_duration_sec=5.0)
            self._publish_force(np.zeros(2), now)
            return
        if now - inputs.odom_received > ncfg.odom_timeout:
            logger.warning(f'odometry is {now - inputs.odom_received:.2f} s old '
                           f'(> {ncfg.odom_timeout} s): publishing zero force',
                           throttle_duration_sec=5.0)
            self._publish_force(np.zeros(2), now)
            return
        state, planner = inputs.state, self._planner
        if inputs.goal is None:
            logger.info('no goal yet: braking', throttle_duration_sec=10.0)
            self._publish_force(planner.brake_command(state), now)
            return
        if self._goal_reached(state, inputs.goal):
            logger.info('goal reached: holding position', throttle_duration_sec=10.0)
            self._publish_force(planner.brake_command(state), now)
            return
        if inputs.ellipses_received is None and ncfg.wait_for_ellipses:
            logger.info('no ellipse message yet: braking until perception speaks',
                        throttle_duration_sec=5.0)
            self._publish_force(planner.brake_command(state), now)
            return
        if inputs.ellipses_received is None:
            logger.warning('no ellipse message yet: planning in free space',
                           throttle_duration_sec=5.0)
        elif now - inputs.ellipses_received > ncfg.ellipses_timeout:
            logger.warning(f'ellipses are {now - inputs.ellipses_received:.2f} s old: '
                           'planning with them extrapolated', throttle_duration_sec=5.0)
        result = planner.solve(state, inputs.goal, inputs.tracks, now)
        self._publish_result(result, now)
        self._log_solve(result, now)

    def _build_once(self) -> None:
        self._build_timer.cancel()
        if self._planner is None:
            self._rebuild()
            # One throw-away solve so IPOPT's first-call costs are not paid in the loop.
            self._planner.solve(np.zeros(4), np.array([1.0, 0.0]), (), 0.0)
            self._planner.reset()

    def _rebuild(self) -> None:
        config = self._pending_config or self.config
        self._pending_config = None
        self.config = config
        self._planner = MpcPlanner(config)
        self.get_logger().info(f'MPC built: N={config.horizon}, {config.max_ellipses} slots')

    def _goal_reached(self, state: np.ndarray, goal: np.ndarray) -> bool:
        cfg = self.config
        return (float(np.hypot(*(state[0:2] - goal))) < cfg.goal_tolerance
                and float(np.hypot(*state[2:4])) < cfg.goal_speed_tolerance)

    def _publish_force(self, force: np.ndarray, now: float) -> None:
        self._force_pub.publish(force_to_wrench_stamped(force, seconds_to_stamp(now),
                                                        self.node_config.frame_id))

    def _publish_result(self, result: MpcResult, now: float) -> None:
        self._publish_force(result.force, now)
        stamp = seconds_to_stamp(now)
        self._path_pub.publish(trajectory_to_path(result.trajectory, self.node_config.frame_id,
                                                  stamp, self.config.dt))
        if self._vel_pub is not None:
            twist = Twist()
            twist.linear.x = float(result.trajectory[1, 2])
            twist.linear.y = float(result.trajectory[1, 3])
            self._vel_pub.publish(twist)

    def _log_solve(self, result: MpcResult, now: float) -> None:
        logger = self.get_logger()
        self.counters['solves'] += 1
        self._solve_ms.append(result.solve_ms)
        self._recent_solve_ms.append(result.solve_ms)
        if not result.ok:
            self.counters['failures'] += 1
            logger.warning(f'MPC {result.status}', throttle_duration_sec=2.0)
        if self.node_config.debug_solves:
            logger.info(f'solve {result.status} {result.solve_ms:.1f} ms, {result.iterations} it, '
                        f'{result.n_obstacles_used} ellipses, F=({result.force[0]:.2f}, '
                        f'{result.force[1]:.2f}) N, max slack {result.max_slack:.3g}')
        if now - self._last_summary >= self.node_config.log_period and self._solve_ms:
            times = np.asarray(self._solve_ms)
            logger.info(f'MPC {times.size} solves: median {np.median(times):.1f} ms, '
                        f'p95 {np.percentile(times, 95):.1f} ms, '
                        f'{self.counters["failures"]} failures in total')
            self._solve_ms.clear()
            self._last_summary = now


    def _publish_diagnostics(self) -> None:
        values = {**timing_values('solve', self._recent_solve_ms),
                  'solves': self.counters['solves'], 'failures': self.counters['failures'],
                  'rejected_odom': self.counters['rejected_odom'],
                  'rejected_goal': self.counters['rejected_goal'],
                  'bad_ellipses': self.counters['bad_ellipses'],
                  'solver_ready': self._planner is not None}
        message = (f'{values["solves"]} solves, {values["solve_ms_median"]} ms median, '
                   f'{values["failures"]} failures')
        warn = bool(self.counters['failures'] or self.counters['rejected_odom']
                    or self.counters['bad_ellipses'])
        self._diagnostics_pub.publish(diagnostic_array(
            f'{self.get_name()}: planner', message, values, warn,
            self.get_clock().now().to_msg()))


def main(args=None):
    """Run ``planner_node`` until shutdown on the executor ``executor_threads`` asks for
    (default one thread; see :mod:`ellipsoid_nav.executors`)."""
    spin_node(PlannerNode, lambda node: node.node_config.executor_threads, args)


if __name__ == '__main__':
    main()
