"""``sim_world_node``: a thin ROS 2 shell over :class:`sim_world.world.SimWorld`.

Publishes ``/obstacles/points`` (PointCloud2, sensor-data QoS), ``/scan`` (lidar mode),
``/odom`` (``odom`` -> ``base_link``), ``/sim/ground_truth`` (MarkerArray),
``/sim/obstacle_states`` (self-describing table), ``/goal_pose`` (latched), ``/clock``
(``publish_clock``) and the episode outcome on ``/sim/outcome`` (latched JSON). Subscribes
``/cmd_force`` (WrenchStamped): the callback only stores the force and the sim time it arrived;
a wall timer at ``sensor_rate_hz * real_time_factor`` steps the world with the latest fresh force
(stale -> zero, the watchdog). With ``lockstep`` a step also waits until perception and planner
answered the last frame (:mod:`sim_world.lockstep`): the loop is then synchronous and its outcome
does not depend on how fast the machine is.

Stamps are exact sim times: ``t`` itself with ``publish_clock`` (run the others with
``use_sim_time``), otherwise the wall time the episode started plus ``t``, so stamp differences
are always the true 0.05 s and velocity estimates never see timer jitter.
"""
from __future__ import annotations

import json
import math
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import LaserScan, PointCloud2
from std_msgs.msg import Float64MultiArray, String
from visualization_msgs.msg import MarkerArray

from ellipsoid_nav import qos
from ellipsoid_nav.ellipse_array import TableFormatError, decode_table, encode_table
from ellipsoid_nav.marker_conversions import polygons_to_markers
from ellipsoid_nav.nav_conversions import (goal_to_pose_stamped, seconds_to_stamp,
                                           state_to_odometry, wrench_stamped_to_force)
from ellipsoid_nav.ros_params import declare_config
from ellipsoid_nav.sensor_conversions import ranges_to_scan, xy_to_cloud
from sim_world.config import SimConfig
from sim_world.lockstep import PERCEPTION, LockstepGate, next_step_due
from sim_world.scenario import load_scenario
from sim_world.world import OBSTACLE_STATE_FIELDS, Observation, SimWorld

WARN_PERIOD_S = 2.0   # throttle of repeated warnings [s]
WAITING_FRAME_PERIOD_S = 1.0   # resend period of the t = 0 frame while holding t = 0 [s]
LOCKSTEP_CHECKS_PER_FRAME = 5  # lockstep: timer checks per frame period (answers come any time)


# ----------------------------------------------------------------------------- messages

def answer_stamp(msg: Float64MultiArray) -> float | None:
    """The newest ``stamp`` of a self-describing table (an ``/ellipses`` answer), if any.

    An empty world is an answer with no rows and hence no stamp: ``None``.
    """
    try:
        fields, rows = decode_table(msg)
    except TableFormatError:
        return None
    if 'stamp' not in fields or len(rows) == 0:
        return None
    return float(np.max(np.asarray(rows, dtype=float)[:, list(fields).index('stamp')]))


def check_force(msg: WrenchStamped, limit_n: float, frames: tuple[str, ...]
                ) -> tuple[np.ndarray | None, str]:
    """Return ``(force [N], '')`` for a usable command or ``(None, reason)``.

    ``base_link`` is parallel to ``odom`` (the point mass never turns), so a force in either
    frame (or with no frame) is the same vector.
    """
    force = wrench_stamped_to_force(msg)
    if not np.all(np.isfinite(force)):
        return None, f'non-finite force {force.tolist()}'
    if np.any(np.abs(force) > limit_n):
        return None, f'force {force.tolist()} beyond command_limit_n = {limit_n} N'
    if msg.header.frame_id not in frames:
        return None, f'frame {msg.header.frame_id!r} is not one of {frames}'
    return force, ''


# ----------------------------------------------------------------------------- node

class SimWorldNode(Node):
    """Steps the simulated world on a wall timer and publishes what ROS consumers need."""

    def __init__(self) -> None:
        super().__init__('sim_world_node')
        self.config: SimConfig = declare_config(self, SimConfig, self._on_config_change)
        self.scenario = load_scenario(self.config.scenario)
        self.world = SimWorld(self.scenario, self.config)
        self.phase = 'waiting'          # waiting -> delay -> running -> done
        self.finished = False           # main() exits when set (exit_on_outcome)
        self.rejected_commands = 0
        self.frames_published = 0
        self._command: tuple[np.ndarray, float] | None = None   # (force [N], sim time [s])
        # Stamps are epoch + sim t; in wall-clock mode the epoch is reset when t starts.
        self._epoch_s = 0.0 if self.config.publish_clock else time.time()
        self._phase_since = time.monotonic()
        self._done_since = 0.0
        self._episode_wall_start = 0.0
        self._next_step_wall = math.inf    # lockstep: when the next step is due (monotonic)
        self._waiting_published = -math.inf
        self._period_s = self.config.sensor_dt / self.config.real_time_factor
        self.gate = (LockstepGate(self.config.lockstep_timeout_s,
                                  wait_for_perception=bool(self.config.ready_topic))
                     if self.config.lockstep else None)
        frame = self.config.fixed_frame

        self.cloud_pub = self.create_publisher(PointCloud2, '/obstacles/points', qos.sensor_data())
        self.scan_pub = (self.create_publisher(LaserScan, '/scan', qos.sensor_data())
                         if self.config.sensing_mode == 'lidar' else None)
        self.odom_pub = self.create_publisher(Odometry, '/odom', qos.reliable(10))
        self.truth_pub = self.create_publisher(MarkerArray, '/sim/ground_truth', qos.reliable(5))
        self.states_pub = self.create_publisher(Float64MultiArray, '/sim/obstacle_states',
                                                qos.reliable(10))
        self.goal_pub = self.create_publisher(PoseStamped, '/goal_pose', qos.latched())
        self.outcome_pub = self.create_publisher(String, '/sim/outcome', qos.latched())
        self.clock_pub = (self.create_publisher(ClockMsg, '/clock', qos.reliable(1))
                          if self.config.publish_clock else None)
        self.create_subscription(WrenchStamped, '/cmd_force', self._on_force, qos.reliable(10))
        self._ready_seen = not self.config.ready_topic
        self._waiting_frame_sent = False
        self._waiting_frame_time = -math.inf      # monotonic [s]
        if self.config.ready_topic:
            self.create_subscription(Float64MultiArray, self.config.ready_topic,
                                     self._on_ready_message, qos.reliable(5))

        self.goal_pub.publish(goal_to_pose_stamped(self.scenario.goal, self._stamp_now(), frame))
        tick_s = self._period_s / (LOCKSTEP_CHECKS_PER_FRAME if self.gate is not None else 1)
        self.timer = self.create_timer(tick_s, self._on_timer,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'{self.scenario.name}: {len(self.scenario.obstacles)} obstacles, '
            f'{self.scenario.n_points} points, sensing {self.config.sensing_mode}, '
            f'{self.config.sensor_rate_hz:g} Hz x rtf {self.config.real_time_factor:g}, '
            f'start {self.scenario.start} goal {self.scenario.goal}'
            + (', lockstep' if self.gate is not None else '')
            + (', waiting for perception and planner' if self.config.wait_for_subscribers
               else ''))

    # ------------------------------------------------------------------ inputs
    def _on_config_change(self, config: SimConfig) -> None:
        self.get_logger().warning('sim_world_node reads its parameters at start-up; '
                                  'restart it to use the new values')

    def _on_force(self, msg: WrenchStamped) -> None:
        """Store a valid force command with the sim time it arrived; reject bad ones."""
        frames = ('', self.config.fixed_frame, self.config.vehicle_frame)
        force, reason = check_force(msg, self.config.command_limit_n, frames)
        if force is None:
            self.rejected_commands += 1
            self.get_logger().warning(f'rejected /cmd_force ({self.rejected_commands} so far): '
                                      f'{reason}', throttle_duration_sec=WARN_PERIOD_S)
            return
        self._command = (force, self.world.t)
        if self.gate is not None and self.phase == 'running':
            stamp = msg.header.stamp
            stamp_t = stamp.sec + stamp.nanosec * 1e-9 - self._epoch_s
            if self.gate.command_arrived(stamp_t, time.monotonic()):
                self._step_if_due(time.monotonic())

    def _on_ready_message(self, msg: Float64MultiArray) -> None:
        """Perception answered a frame: the loop is live; in lockstep, release /clock."""
        self._ready_seen = True
        if self.gate is None or self.phase != 'running':
            return
        stamp = answer_stamp(msg)
        stamp_t = None if stamp is None else stamp - self._epoch_s
        if self.gate.perception_answered(stamp_t, time.monotonic()):
            self._publish_clock(self.world.t)

    def current_force(self) -> np.ndarray:
        """Return the latest command, or zero when none is fresher than the timeout (watchdog)."""
        if self._command is None:
            return np.zeros(2)
        force, received_t = self._command
        if self.world.t - received_t > self.config.command_timeout_s:
            self.get_logger().warning(
                f'no /cmd_force for {self.world.t - received_t:.2f} s (sim): zero force',
                throttle_duration_sec=WARN_PERIOD_S)
            return np.zeros(2)
        return force

    # ------------------------------------------------------------------ time
    def _stamp(self, t: float) -> Time:
        return seconds_to_stamp(self._epoch_s + t)

    def _stamp_now(self) -> Time:
        """Stamp for messages outside the running episode (waiting, goal)."""
        if self.config.publish_clock:
            return seconds_to_stamp(self.world.t)
        return seconds_to_stamp(time.time())

    def _publish_clock(self, t: float) -> None:
        if self.clock_pub is not None:
            self.clock_pub.publish(ClockMsg(clock=seconds_to_stamp(t)))

    # ------------------------------------------------------------------ timer
    def _connected(self) -> bool:
        """The cloud has a subscriber and ``/cmd_force`` a publisher."""
        return (self.cloud_pub.get_subscription_count() > 0
                and self.count_publishers('/cmd_force') > 0)

    def _peers_ready(self) -> bool:
        connected = self._connected()
        if not connected or not self.config.ready_topic:
            return connected
        # Not "a /cmd_force arrived": under use_sim_time the planner's timer only ticks once
        # /clock moves (its solver is built and warmed up on the steady clock instead).
        return self._ready_seen

    def _on_timer(self) -> None:
        now = time.monotonic()
        if self.phase == 'waiting':
            self._publish_waiting()
            waited = now - self._phase_since
            timed_out = 0.0 < self.config.wait_timeout_s <= waited
            if not self.config.wait_for_subscribers or self._peers_ready() or timed_out:
                if timed_out and not self._peers_ready():
                    self.get_logger().warning(f'peers not connected after {waited:.1f} s: '
                                              'starting anyway')
                self.phase, self._phase_since = 'delay', now
            return
        if self.phase == 'delay':
            self._publish_waiting()
            if now - self._phase_since >= self.config.start_delay_s:
                self._start_episode()
            return
        if self.phase == 'running':
            if self.gate is not None and not self.gate.ready:
                if not self.gate.expired(now):
                    return
                self._give_up_waiting(now)
            self._step_if_due(now)
            return
        self._after_outcome(now)

    def _step_if_due(self, now: float) -> None:
        """Step the world: every timer tick when running free; in lockstep once the frame is
        answered and its slot on the real-time schedule has come.

        The lockstep schedule is one frame per period from the episode start, so a late frame
        is made up by the next ones, stepped as soon as they are answered, up to
        ``lockstep_max_lag_s`` behind (after a longer stall the schedule restarts from now and
        the sim does not race): ``real_time_factor`` is then the mean speed whenever the
        loop's answers take less than a period on average.
        """
        if self.phase != 'running':
            return
        if self.gate is not None:
            if not self.gate.ready or now < self._next_step_wall:
                return
            self._next_step_wall = next_step_due(self._next_step_wall, now, self._period_s,
                                                 self.config.lockstep_max_lag_s)
        observation = self.world.step(self.current_force())
        self._publish_observation(observation)
        if self.gate is not None:
            self.gate.frame_published(observation.t, now)
        if observation.outcome is not None:
            self._finish(observation)

    def _give_up_waiting(self, now: float) -> None:
        stage = self.gate.give_up(now)
        what = ('perception answer on ' + self.config.ready_topic if stage == PERCEPTION
                else '/cmd_force (is the planner running at sensor_rate_hz?)')
        self.get_logger().warning(
            f'lockstep: no {what} for frame t = {self.world.t:.2f} s within '
            f'{self.config.lockstep_timeout_s:g} s: stepping anyway '
            f'({self.gate.timeouts} timeouts so far)', throttle_duration_sec=WARN_PERIOD_S)
        if stage == PERCEPTION:
            self._publish_clock(self.world.t)

    def _publish_waiting(self) -> None:
        """Before t starts: vehicle at rest on /odom (and /clock at 0).

        With ``ready_topic`` the t = 0 frame is published too, until perception has answered,
        so its first (cold, slow) frame is not paid while the obstacles already move.
        Once per frame period, however often the timer checks.
        """
        now = time.monotonic()
        if now - self._waiting_published < 0.99 * self._period_s:
            return
        self._waiting_published = now
        self._publish_clock(0.0)
        self.odom_pub.publish(state_to_odometry(self.world.state, self._stamp_now(),
                                                self.config.fixed_frame,
                                                self.config.vehicle_frame))
        if not (self.config.wait_for_subscribers and self.config.ready_topic) or self._ready_seen:
            return    # not holding for perception: t = 0 is published when the episode starts
        if not self._connected():
            return    # the t = 0 frame goes out once the planner is up: a recorder started
                      # before it (the demo's order) then hears the answer too
        if now - self._waiting_frame_time >= WAITING_FRAME_PERIOD_S:   # resend if it was lost
            self._publish_observation(self.world.observe())
            self._waiting_frame_sent, self._waiting_frame_time = True, now

    def _start_episode(self) -> None:
        self._epoch_s = 0.0 if self.config.publish_clock else time.time()
        self.phase = 'running'
        self._episode_wall_start = time.monotonic()
        self._next_step_wall = self._episode_wall_start + self._period_s
        self.get_logger().info(f'episode started: {self.scenario.name}')
        self.goal_pub.publish(goal_to_pose_stamped(self.scenario.goal, self._stamp(0.0),
                                                   self.config.fixed_frame))
        if not self._waiting_frame_sent:    # else perception has this very frame already
            self._publish_observation(self.world.observe())
            if self.gate is not None:
                self.gate.frame_published(0.0, self._episode_wall_start)

    def _publish_observation(self, obs: Observation) -> None:
        stamp = self._stamp(obs.t)
        frame = self.config.fixed_frame
        if self.gate is None or not self.gate.wait_for_perception or self.phase != 'running':
            self._publish_clock(obs.t)   # else released when perception answered (lockstep)
        self.odom_pub.publish(state_to_odometry(obs.state, stamp, frame,
                                                self.config.vehicle_frame))
        self.cloud_pub.publish(xy_to_cloud(obs.points, frame, stamp))
        if self.scan_pub is not None and obs.scan is not None:
            scan = obs.scan
            self.scan_pub.publish(ranges_to_scan(scan.ranges, scan.angle_min,
                                                 scan.angle_increment, scan.range_min,
                                                 scan.range_max, self.config.vehicle_frame,
                                                 stamp))
        self.states_pub.publish(encode_table('obstacles', OBSTACLE_STATE_FIELDS,
                                             self.world.obstacle_states(obs.t)))
        if self.frames_published % self.config.ground_truth_every == 0:
            self.truth_pub.publish(polygons_to_markers(self.world.polygons(obs.t), frame, stamp))
        self.frames_published += 1

    def _finish(self, obs: Observation) -> None:
        outcome = obs.outcome
        payload = outcome.to_dict()
        payload['rejected_commands'] = self.rejected_commands
        payload['wall_s'] = time.monotonic() - self._episode_wall_start
        payload['lockstep'] = self.gate is not None
        if self.gate is not None:
            payload['lockstep_timeouts'] = self.gate.timeouts
            payload['lockstep_wait_s'] = self.gate.waited_s
        self.outcome_pub.publish(String(data=json.dumps(payload, sort_keys=True)))
        ttg = outcome.time_to_goal_s
        self.get_logger().info(
            f'episode {outcome.status} at t = {outcome.t:.2f} s'
            + (f', time to goal {ttg:.2f} s' if ttg is not None else '')
            + f', min clearance {outcome.min_clearance_m:.3f} m, '
            f'path {outcome.path_length_m:.2f} m')
        self.phase, self._done_since = 'done', time.monotonic()

    def _after_outcome(self, now: float) -> None:
        """Frozen world: exit or restart once the outcome has had time to reach readers."""
        if now - self._done_since < self.config.exit_linger_s:
            return
        if self.config.exit_on_outcome:
            self.finished = True
        elif not self.config.stop_on_outcome:
            self.world = SimWorld(self.scenario, self.config)
            self._command = None
            self._waiting_frame_sent = False     # the new episode's t = 0 frame goes out
            if self.gate is not None:
                self.gate.reset()
            self._start_episode()


def main(args: list[str] | None = None) -> int:
    """Run ``sim_world_node`` until SIGINT (or the episode's end with ``exit_on_outcome``).

    Returns 1 when the scenario or a parameter cannot be used (the reason is logged).
    """
    rclpy.init(args=args)
    node = None
    try:
        node = SimWorldNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.finished:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (FileNotFoundError, ValueError) as error:
        rclpy.logging.get_logger('sim_world_node').error(f'cannot start: {error}')
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
