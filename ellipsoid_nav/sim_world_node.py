"""
``sim_world_node``: the ROS wiring of :class:`sim_world.episode.Episode`.

Publishes ``/obstacles/points`` (PointCloud2, sensor-data QoS, in ``odom`` or the sensor frame),
``/scan`` (lidar mode, in the sensor frame), ``/odom`` (``odom`` -> ``base_link``; a unicycle's
heading and turn rate too; also on ``/tf`` where tf2_ros is importable, the sensor frame on
``/tf_static``),
``/sim/ground_truth`` (MarkerArray), ``/sim/obstacle_states`` (self-describing table),
``/goal_pose`` (latched), ``/clock`` (``publish_clock``) and the outcome on ``/sim/outcome``
(latched JSON). Subscriptions (``/cmd_force``, or ``/cmd_vel`` for ``base_type: unicycle``;
the ready topic) store into the episode (message checks:
:mod:`ellipsoid_nav.sim_commands`); a steady timer at ``sensor_rate_hz * real_time_factor``
(more often in lockstep) ticks it and publishes what the tick returns. In lockstep an answer
or a command also ticks it at once, so ``/clock`` is released and the world steps the moment
the loop allows, not at the timer's next check (up to 5 ms later, twice per frame, when it
checked 10 times per period; now twice); the tick is the same one the timer makes, so what is
computed does not change. Phases, watchdog and lockstep live in the episode
(:mod:`sim_world.episode`).

Stamps are exact sim times: ``t`` itself with ``publish_clock`` (run the others with
``use_sim_time``), otherwise the wall time the episode started plus ``t``, so stamp differences
are always the true 0.05 s and velocity estimates never see timer jitter.
"""
from __future__ import annotations

import json
import time

from builtin_interfaces.msg import Time
from ellipsoid_nav import qos
from ellipsoid_nav.ellipse_array import encode_table
from ellipsoid_nav.marker_conversions import polygons_to_markers
from ellipsoid_nav.nav_conversions import goal_to_pose_stamped, seconds_to_stamp
from ellipsoid_nav.ros_params import declare_config
from ellipsoid_nav.sensor_conversions import ranges_to_scan, xy_to_cloud
from ellipsoid_nav.sim_commands import answer_stamp, check_force, check_twist, vehicle_odometry
from ellipsoid_nav.tf_broadcast import SimFrames
from geometry_msgs.msg import PoseStamped, Twist, WrenchStamped
from nav_msgs.msg import Odometry
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import LaserScan, PointCloud2
from sim_world.config import SimConfig
from sim_world.episode import (CLOCK, Episode, FRAME, INFO, OUTCOME, Output, REST, RUNNING,
                               STARTED, WARN_PERIOD_S, WARNING)
from sim_world.scenario import load_scenario
from sim_world.world import Observation, OBSTACLE_STATE_FIELDS
from std_msgs.msg import Float64MultiArray, String
from visualization_msgs.msg import MarkerArray

# Lockstep: timer checks per frame period. Answers tick the episode at once; the checks keep the
# timeouts and take a step whose slot on the schedule had not come when it was answered (then
# up to half a period late, the same offset every frame, so the rate stays). Each check is an
# executor wake-up: 10 per period cost the sim ~20 ms CPU per frame on a loaded 2-core machine
# (a 180 ms demo cycle, 37 checks), CPU that perception and the planner wait for.
LOCKSTEP_CHECKS_PER_FRAME = 2


# ----------------------------------------------------------------------------- node

class SimWorldNode(Node):
    """Publish the episode of :class:`sim_world.episode.Episode` on a wall timer."""

    def __init__(self) -> None:
        super().__init__('sim_world_node')
        self.config: SimConfig = declare_config(self, SimConfig, self._on_config_change)
        self.scenario = load_scenario(self.config.scenario)
        self.episode = Episode(self.scenario, self.config, time.monotonic())
        self.rejected_commands = self.frames_published = 0
        self.frames = SimFrames(self, self.config)   # /tf, /tf_static where tf2_ros is there
        # Stamps are epoch + sim t; in wall-clock mode the epoch is reset when t starts.
        self._epoch_s = 0.0 if self.config.publish_clock else time.time()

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
        self.unicycle = self.config.base_type == 'unicycle'
        self.command_topic = '/cmd_vel' if self.unicycle else '/cmd_force'
        if self.unicycle:
            self.create_subscription(Twist, '/cmd_vel', self._on_twist, qos.reliable(10))
        else:
            self.create_subscription(WrenchStamped, '/cmd_force', self._on_force,
                                     qos.reliable(10))
        if self.config.ready_topic:
            self.create_subscription(Float64MultiArray, self.config.ready_topic,
                                     self._on_ready_message, qos.reliable(5))
        self.goal_pub.publish(goal_to_pose_stamped(self.scenario.goal, self._stamp_now(),
                                                   self.config.fixed_frame))
        checks = LOCKSTEP_CHECKS_PER_FRAME if self.episode.gate is not None else 1
        self.timer = self.create_timer(self.episode.period_s / checks, self._on_timer,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(self.episode.describe())

    # ------------------------------------------------------------------ inputs: store only
    def _on_config_change(self, config: SimConfig) -> None:
        self.get_logger().warning('sim_world_node reads its parameters at start-up; '
                                  'restart it to use the new values')

    def _on_force(self, msg: WrenchStamped) -> None:
        """Store a valid force command with its stamp; reject bad ones."""
        frames = ('', self.config.fixed_frame, self.config.vehicle_frame)
        force, reason = check_force(msg, self.config.command_limit_n, frames)
        stamp = msg.header.stamp
        self._store_command(force, reason, stamp.sec + stamp.nanosec * 1e-9 - self._epoch_s)

    def _on_twist(self, msg: Twist) -> None:
        """
        Store a valid ``(v, omega)`` command; reject bad ones.

        A Twist has no stamp: lockstep takes it as the answer to the frame being waited for
        (the planner's tick for the frame before was awaited before this frame went out).
        """
        command, reason = check_twist(msg)
        self._store_command(command, reason, self.episode.world.t)

    def _store_command(self, command, reason: str, stamp_t: float) -> None:
        if command is None:
            self.rejected_commands += 1
            self.get_logger().warning(f'rejected {self.command_topic} ({self.rejected_commands} '
                                      f'so far): {reason}', throttle_duration_sec=WARN_PERIOD_S)
            return
        self.episode.command(command, stamp_t, time.monotonic())
        self._tick_in_lockstep()

    def _on_ready_message(self, msg: Float64MultiArray) -> None:
        """Store that perception answered a frame (lockstep releases /clock on the timer)."""
        stamp = answer_stamp(msg)
        self.episode.answer(None if stamp is None else stamp - self._epoch_s, time.monotonic())
        self._tick_in_lockstep()

    def _tick_in_lockstep(self) -> None:
        """Tick the running lockstep episode now: an answer may release /clock or a step."""
        if self.episode.gate is not None and self.episode.phase == RUNNING:
            self._on_timer()

    # ------------------------------------------------------------------ timer: publish
    def _connected(self) -> bool:
        """
        Tell whether the sensor output has a subscriber and the command topic a publisher.

        The cloud or, in lidar sensing, the scan: a perception on the laser configuration
        (config/perception_lidar.yaml) reads only ``/scan``, and without a recorder nobody
        else would subscribe to the cloud.
        """
        sensed = self.cloud_pub.get_subscription_count() > 0 or (
            self.scan_pub is not None and self.scan_pub.get_subscription_count() > 0)
        return sensed and self.count_publishers(self.command_topic) > 0

    def _on_timer(self) -> None:
        for output in self.episode.tick(time.monotonic(), self._connected):
            self._dispatch(output)

    def _dispatch(self, output: Output) -> None:
        """Publish or log one output of the episode."""
        kind, value = output.kind, output.value
        if kind == CLOCK and self.clock_pub is not None:
            self.clock_pub.publish(ClockMsg(clock=seconds_to_stamp(value)))
        elif kind == REST:
            world = self.episode.world
            self.odom_pub.publish(vehicle_odometry(value, self._stamp_now(),
                                                   self.config.fixed_frame,
                                                   self.config.vehicle_frame, world.heading))
        elif kind == FRAME:
            self._publish_observation(value)
        elif kind == STARTED:
            self._epoch_s = 0.0 if self.config.publish_clock else time.time()
            self.goal_pub.publish(goal_to_pose_stamped(
                self.scenario.goal, seconds_to_stamp(self._epoch_s), self.config.fixed_frame))
        elif kind == OUTCOME:
            payload = dict(value, rejected_commands=self.rejected_commands)
            self.outcome_pub.publish(String(data=json.dumps(payload, sort_keys=True)))
        elif kind == INFO:
            self.get_logger().info(value)
        elif kind == WARNING:   # rclpy: one severity per call site
            self.get_logger().warning(value)

    def _stamp_now(self) -> Time:
        """Stamp for messages outside the running episode (waiting, goal)."""
        return seconds_to_stamp(self.episode.world.t if self.config.publish_clock else time.time())

    def _publish_observation(self, obs: Observation) -> None:
        stamp = seconds_to_stamp(self._epoch_s + obs.t)
        frame = self.config.fixed_frame
        self.odom_pub.publish(vehicle_odometry(obs.state, stamp, frame, self.config.vehicle_frame,
                                               obs.heading, obs.yaw_rate))
        self.frames.publish(obs.state, obs.heading, stamp)
        self.cloud_pub.publish(xy_to_cloud(obs.cloud_points, self.config.cloud_frame_id, stamp))
        if self.scan_pub is not None and obs.scan is not None:
            scan = obs.scan
            self.scan_pub.publish(ranges_to_scan(scan.ranges, scan.angle_min,
                                                 scan.angle_increment, scan.range_min,
                                                 scan.range_max, self.config.sensor_frame,
                                                 stamp))
        self.states_pub.publish(encode_table('obstacles', OBSTACLE_STATE_FIELDS,
                                             self.episode.world.obstacle_states(obs.t)))
        if self.frames_published % self.config.ground_truth_every == 0:
            polygons = self.episode.world.polygons(obs.t)
            self.truth_pub.publish(polygons_to_markers(polygons, frame, stamp))
        self.frames_published += 1


def main(args: list[str] | None = None) -> int:
    """
    Run ``sim_world_node`` until SIGINT (or the episode's end with ``exit_on_outcome``).

    Returns 1 when the scenario or a parameter cannot be used (the reason is logged).
    """
    rclpy.init(args=args)
    node = None
    try:
        node = SimWorldNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.episode.finished:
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
