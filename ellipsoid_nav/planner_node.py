"""
``planner_node``: the ROS wiring of :class:`ellipsoid_planner.mpc.MpcPlanner`.

Subscriptions store the latest odometry, ellipses, goal, path, each checked first by
:class:`ellipsoid_planner.input_guard.InputGuard` (wrong frame, not finite, unusable rows:
refused, counted, logged; at most ``max_input_ellipses`` decoded, nearest first). A timer at
``control_rate_hz`` (its own callback group) moves the inputs to when the command acts
(:mod:`ellipsoid_planner.latency`), asks the ``solve_mode``'s solver
(:mod:`ellipsoid_planner.async_solve`: ``inline`` = :func:`ellipsoid_planner.supervisor.supervise`
in the tick; ``async`` = a worker thread solves, the tick follows the newest plan) for zero
force, the brake or a plan, bounds the speed by the obstacle view's age
(:mod:`ellipsoid_planner.speed_governor`) and publishes ``/cmd_force`` (force in ``odom`` [N])
and ``/planner/path``; counters and the decision go to ``/diagnostics``. ``base_type:
unicycle``: the MPC plans a point ahead of the axle, ``cmd_vel_topic`` carries ``(v, omega)``.
Without a parameter file the node runs the ``PlannerConfig`` defaults (= config/planner.yaml).
"""
from __future__ import annotations

import threading
import time
from typing import Sequence

from diagnostic_msgs.msg import DiagnosticArray
from ellipsoid_common.track import REQUIRED_TRACK_FIELDS
from ellipsoid_nav import qos
from ellipsoid_nav.diagnostics import diagnostic_array, timing_values
from ellipsoid_nav.ellipse_array import decode_table, TableFormatError
from ellipsoid_nav.executors import spin_node
from ellipsoid_nav.nav_conversions import (force_to_wrench_stamped, odometry_to_state,
                                           path_to_points, pose_stamped_to_goal,
                                           quaternion_to_yaw, seconds_to_stamp,
                                           stamp_to_seconds, trajectory_to_path)
from ellipsoid_nav.ros_params import declare_config
from ellipsoid_planner.async_solve import tick_solver
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.input_guard import InputGuard, LogLine
from ellipsoid_planner.latency import LatencyCompensator
from ellipsoid_planner.mpc import MpcPlanner, MpcResult
from ellipsoid_planner.solve_stats import describe_solve, SolveStats
from ellipsoid_planner.speed_governor import SpeedGovernor
from ellipsoid_planner.supervisor import LatestInputs
from ellipsoid_planner.unicycle import (is_unicycle, planned_state, point_planner_config,
                                        twist_command)
from geometry_msgs.msg import PoseStamped, Twist, Vector3, WrenchStamped
from nav_msgs.msg import Odometry, Path
import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray


class PlannerNode(Node):
    """MPC planner: odometry + ellipses + goal in, force commands and the predicted path out."""

    def __init__(self, **kwargs):
        super().__init__('planner_node', **kwargs)
        self.config = declare_config(self, PlannerConfig, on_change=self._on_config)
        self.node_config = declare_config(self, PlannerNodeConfig,
                                          on_change=self._on_node_config)
        self.guard = InputGuard(self.node_config)
        self.counters = self.guard.counters     # the input counters (tests read them)
        self.latency = LatencyCompensator(self.node_config, self.config)
        self.governor = SpeedGovernor()
        self._lock = threading.Lock()
        self._inputs = LatestInputs()
        self._planner: MpcPlanner | None = None      # built by a one-shot timer, not here
        self._solver = tick_solver(self.node_config.solve_mode, None)   # planner: _rebuild's
        self._pending_config: PlannerConfig | None = None
        self._heading = 0.0      # yaw of the latest odometry [rad]
        ncfg = self.node_config
        self.base = ncfg        # base_type and unicycle_* as at start-up (a restart changes them)

        self._force_pub = self.create_publisher(WrenchStamped, ncfg.cmd_force_topic,
                                                qos.reliable(10))
        self._path_pub = self.create_publisher(Path, ncfg.path_topic, qos.reliable(1))
        self._vel_pub = (self.create_publisher(Twist, ncfg.cmd_vel_topic, qos.reliable(10))
                         if ncfg.publish_cmd_vel or is_unicycle(ncfg) else None)
        self.create_subscription(Odometry, ncfg.odom_topic, self._on_odom, qos.reliable(10))
        self.create_subscription(Float64MultiArray, ncfg.ellipses_topic, self._on_ellipses,
                                 qos.reliable(5))
        self.create_subscription(PoseStamped, ncfg.goal_topic, self._on_goal, qos.latched())
        # volatile: matches Nav2's /plan (reliable, volatile, depth 1) and latched publishers
        self.create_subscription(Path, ncfg.path_topic_in, self._on_path, qos.reliable(1))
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
        self.stats = SolveStats(self._now())
        self.get_logger().info(
            f'planner_node: N={self.config.horizon}, dt={self.config.dt} s, {ncfg.solve_mode}, '
            f'{self.config.max_ellipses} ellipse slots, {ncfg.control_rate_hz} Hz, '
            f'{ncfg.odom_topic} + {ncfg.ellipses_topic} + {ncfg.goal_topic} -> '
            f'{ncfg.cmd_force_topic}')

    # ------------------------------------------------------------ parameters
    def _on_config(self, config: PlannerConfig) -> None:
        """Schedule a changed MPC config: the NLP is rebuilt on the next tick (never here)."""
        if config != self.config:
            self._pending_config = config

    def _on_node_config(self, config: PlannerNodeConfig) -> None:
        """Timeouts, frames and logging apply at once; topics, rate and base need a restart."""
        self.node_config = self.guard.rules = self.latency.rules = config

    # ------------------------------------------------------------ subscriptions: store only
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _emit(self, logs: Sequence[LogLine]) -> None:
        """Log the guard's lines (already throttled there, on the steady clock)."""
        for line in logs:
            if line.warn:     # rclpy: one severity per call site
                self.get_logger().warning(line.text)
            else:
                self.get_logger().info(line.text)

    def _on_odom(self, msg: Odometry) -> None:
        _, state = odometry_to_state(msg, self.node_config.twist_in_child_frame)
        heading = quaternion_to_yaw(msg.pose.pose.orientation)
        state = planned_state(state, heading, msg.twist.twist.angular.z, self.base)
        verdict = self.guard.odometry(msg.header.frame_id, msg.child_frame_id, state)
        self._emit(verdict.logs)
        if verdict.value is not None:
            with self._lock:
                self._inputs.set_odometry(verdict.value, self._now(),
                                          stamp_to_seconds(msg.header.stamp))
                self._heading = heading

    def _on_goal(self, msg: PoseStamped) -> None:
        verdict = self.guard.goal(msg.header.frame_id, pose_stamped_to_goal(msg))
        self._emit(verdict.logs)
        if verdict.value is not None:
            with self._lock:
                self._inputs.set_goal(verdict.value)

    def _on_path(self, msg: Path) -> None:
        verdict = self.guard.path(msg.header.frame_id, path_to_points(msg))
        self._emit(verdict.logs)
        if verdict.value is not None:
            with self._lock:
                self._inputs.set_path(verdict.value, self._now())

    def _on_ellipses(self, msg: Float64MultiArray) -> None:
        try:
            fields, rows = decode_table(msg, REQUIRED_TRACK_FIELDS)
        except TableFormatError as error:
            self._emit(self.guard.layout_error(error).logs)
            return
        with self._lock:
            state = self._inputs.state
        verdict = self.guard.ellipses(fields, rows, np.zeros(2) if state is None else state[0:2])
        self._emit(verdict.logs)
        if verdict.value is not None:
            with self._lock:
                self._inputs.set_ellipses(verdict.value, self._now())

    # ------------------------------------------------------------ timer: plan and publish
    def _on_timer(self) -> None:
        if self._pending_config is not None or self._planner is None:
            self._rebuild()
        now, tick_steady = self._now(), time.monotonic()
        with self._lock:
            inputs, heading = self._inputs.at(now), self._heading
        inputs = self.latency.compensate(inputs)     # plan for when the command acts
        command, solved = self._solver.step(inputs, self.node_config)
        planned, command = command.result, self.governor.govern(
            self.latency.held(command, inputs.state), inputs,
            self.node_config.latency_speed_budget_m, self.config, self.latency.hold_s())
        self._solver.plan_next(command.force)     # async: the next solve, under this force
        if is_unicycle(self.base):
            self._publish_twist(*twist_command(command, heading, self.base))
        decision = command.decision
        self._emit(self.guard.period(decision.reason, decision.message, decision.warn,
                                     decision.throttle_s))
        self._emit(self.guard.bridged(command.bridged_ellipses))
        if command.result is None:
            self._publish_force(command.force, now)
        else:
            self._publish_result(command.result, now, inputs.now)
        if solved is not None:    # inline: the solve as sent (as before); async: as it came back
            self._log_solve(command.result if solved is planned else solved, now)
        self.latency.record_command(now, tick_steady, time.monotonic(), command.force)

    def _build_once(self) -> None:
        self._build_timer.cancel()
        if self._planner is None:
            self._rebuild()
            self._planner.solve(np.zeros(4), np.array([1.0, 0.0]), (), 0.0)  # IPOPT warm-up
            self._planner.reset()

    def _rebuild(self) -> None:
        config = self.config = self._pending_config or self.config
        self._pending_config = None
        self._planner = MpcPlanner(point_planner_config(config, self.base))
        self._solver.replace_planner(self._planner)    # async: after the running solve
        self.latency.vehicle = config
        self.get_logger().info(f'MPC built: N={config.horizon}, {config.max_ellipses} slots')

    def _publish_force(self, force: np.ndarray, now: float) -> None:
        self._force_pub.publish(force_to_wrench_stamped(force, seconds_to_stamp(now),
                                                        self.node_config.frame_id))

    def _publish_result(self, result: MpcResult, now: float, plan_t: float) -> None:
        # the force is stamped with the period (now), the plan with its first pose's time
        self._publish_force(result.force, now)
        stamp = seconds_to_stamp(plan_t)
        self._path_pub.publish(trajectory_to_path(result.trajectory, self.node_config.frame_id,
                                                  stamp, self.config.dt))
        if self._vel_pub is not None and not is_unicycle(self.base):
            self._publish_twist(result.trajectory[1, 2], vy=result.trajectory[1, 3])

    def _publish_twist(self, vx: float, omega: float = 0.0, vy: float = 0.0) -> None:
        """Publish a unicycle's ``(v, omega)`` (base frame) or a holonomic ``(vx, vy)``."""
        self._vel_pub.publish(Twist(linear=Vector3(x=float(vx), y=float(vy)),
                                    angular=Vector3(z=float(omega))))

    def _log_solve(self, result: MpcResult, now: float) -> None:
        self.stats.add(result.solve_ms, result.ok)
        self.counters['solves'], self.counters['failures'] = self.stats.solves, self.stats.failures
        if self.node_config.debug_solves:
            self.get_logger().info(describe_solve(result))
        summary = self.stats.summary(now, self.node_config.log_period)
        if summary is not None:
            self.get_logger().info(summary)

    def _publish_diagnostics(self) -> None:
        values = {**timing_values('solve', self.stats.recent_ms),
                  'solves': self.stats.solves, 'failures': self.stats.failures,
                  **self.guard.diagnostics(), **self.latency.diagnostics(),
                  **self.governor.diagnostics(), 'solver_ready': self._planner is not None,
                  **self._solver.diagnostics()}
        message = (f'{values["solves"]} solves, {values["solve_ms_median"]} ms median, '
                   f'{values["failures"]} failures, decision {values["decision"] or "-"}')
        warn = bool(self.stats.failures or self.guard.refused_any)
        self._diagnostics_pub.publish(diagnostic_array(
            f'{self.get_name()}: planner', message, values, warn,
            self.get_clock().now().to_msg()))


def main(args=None):
    """Run ``planner_node`` on the executor ``executor_threads`` asks for, until shutdown."""
    spin_node(PlannerNode, lambda node: node.node_config.executor_threads, args)


if __name__ == '__main__':
    main()
