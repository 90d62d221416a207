"""
Every simulator parameter in one typed config: core (rates, sensing, vehicle) and node shell.

Loaded from ``config/sim_world.yaml`` with ``SimConfig.from_yaml(path)``; ``sim_world_node``
declares each leaf as a ROS parameter (``lidar.beams`` …) with the description given here.
The core (:class:`sim_world.world.SimWorld`) ignores the node-only fields.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ellipsoid_common.config_io import describe, from_ros_params_yaml, validate_fields

SENSING_MODES = ('map', 'lidar')
COMMAND_TIMEOUT_ACTIONS = ('brake', 'coast')
COMMAND_TIMINGS = ('frame', 'arrival')
CLOUD_FRAMES = ('fixed', 'sensor')
SENSOR_OFFSET_LIMIT_M = 5.0   # largest |sensor_offset_x_m|: a sensor on the vehicle
BASE_TYPES = ('holonomic', 'unicycle')


@dataclass
class LidarConfig:
    """A 2D range sensor on the vehicle, ray-cast against the true polygons."""

    beams: int = describe(360, 'Number of beams over the field of view', low=1)
    fov_rad: float = describe(6.283185307179586, 'Field of view [rad]; 2 pi = all around, '
                                                 'centred on the sensor frame +x', above=0.0,
                                                 high=6.2832)
    max_range_m: float = describe(10.0, 'Returns farther than this are not reported [m]',
                                  above=0.0)
    min_range_m: float = describe(0.05, 'Returns nearer than this are not reported [m]', low=0.0)
    range_noise_std_m: float = describe(0.0, 'Gaussian range noise std [m]', low=0.0)


@dataclass
class SimConfig:
    """Simulator settings; defaults are the team's fixed choices (DESIGN §7)."""

    # --- scenario and episode
    scenario: str = describe('map-5', 'Scenario name (map-1 .. map-5) or path to a YAML file',
                             nonempty=True)
    physics_rate_hz: float = describe(200.0, 'Vehicle integration and collision-check rate [Hz]',
                                      above=0.0)
    sensor_rate_hz: float = describe(20.0, 'Observation (cloud, odom) rate [Hz]', above=0.0)
    # --- sensing
    sensing_mode: str = describe('map', "'map': every obstacle point each frame (the paper); "
                                        "'lidar': ray-cast range sensor on the vehicle",
                                        choices=SENSING_MODES)
    point_noise_std_m: float = describe(0.0, 'Gaussian noise std added to map-mode points [m]',
                                        low=0.0)
    dropout_prob: float = describe(0.0, 'Probability that a map-mode point is dropped per frame',
                                   low=0.0, below=1.0)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    seed: int = describe(0, 'Seed of sensor noise and dropout (deterministic runs)', low=0)
    # --- vehicle (paper §V, Table I)
    mass_kg: float = describe(1.0, 'Point-mass vehicle mass [kg]', above=0.0)
    max_force_n: float = describe(20.0, 'Force saturation per axis [N]', above=0.0)
    max_speed_mps: float = describe(20.0, 'Velocity clip per axis [m/s]', above=0.0)
    base_type: str = describe(
        'holonomic', "'holonomic': the paper's point mass driven by /cmd_force; 'unicycle': a "
        'differential-drive base driven by /cmd_vel (v, omega), its axle at the vehicle disc '
        'centre, starting at rest facing the goal', choices=BASE_TYPES)
    unicycle_max_speed_mps: float = describe(3.0, 'Unicycle |v| limit (reverse allowed) [m/s]',
                                             above=0.0)
    unicycle_max_yaw_rate_rps: float = describe(6.0, 'Unicycle |omega| limit [rad/s]',
                                                above=0.0)
    unicycle_max_accel_mps2: float = describe(10.0, 'Unicycle |dv/dt| limit [m/s^2]',
                                              above=0.0)
    unicycle_max_yaw_accel_rps2: float = describe(40.0, 'Unicycle |domega/dt| limit [rad/s^2]',
                                                  above=0.0)
    # --- node shell (ignored by the core)
    command_timeout_s: float = describe(0.5, 'A /cmd_force (/cmd_vel) older than this (sim '
                                             'time) counts as lost: command_timeout_action '
                                             'then [s]', above=0.0)
    command_timeout_action: str = describe(
        'brake', "On a command timeout: 'brake' decelerates to a stop with at most "
                 'max_force_n per axis (a real base; a unicycle: v = omega = 0 at its '
                 "acceleration limits); 'coast' applies zero force (the point mass keeps its "
                 'speed; a unicycle keeps its v and omega)', choices=COMMAND_TIMEOUT_ACTIONS)
    command_limit_n: float = describe(1000.0, 'Commands with a component beyond this are '
                                              'rejected as bad input [N] (in-range ones saturate '
                                              'at max_force_n)', above=0.0)
    real_time_factor: float = describe(1.0, 'Sim seconds per wall second (timer runs at '
                                            'sensor_rate_hz * real_time_factor)', above=0.0)
    publish_clock: bool = describe(False, 'Publish /clock with the sim time and stamp with it '
                                          '(run the other nodes with use_sim_time)')
    wait_for_subscribers: bool = describe(True, 'Hold the episode at t = 0 until the cloud (or '
                                                'the lidar scan) has a subscriber and '
                                                '/cmd_force a publisher')
    wait_timeout_s: float = describe(0.0, 'Start anyway after waiting this long [s] (0 = wait '
                                          'forever)', low=0.0)
    ready_topic: str = describe(
        '', 'While holding t = 0, publish the t = 0 frame and wait for one message on this '
            'std_msgs/Float64MultiArray topic (e.g. /ellipses), so the cold first perception '
            'frame is paid before time runs ('' = off)')
    lockstep: bool = describe(
        False, 'Synchronous loop: step t -> t + dt only once perception answered frame t on '
               'ready_topic and a /cmd_force stamped >= t arrived; with publish_clock, /clock '
               'reaches t only after that answer, so the planner plans frame t with its '
               'ellipses. Outcomes then do not depend on machine speed; real_time_factor '
               'becomes the top speed. Assumes the planner runs at sensor_rate_hz')
    lockstep_timeout_s: float = describe(2.0, 'In lockstep, wall time to wait for an answer '
                                              'before stepping anyway (warned and counted) [s]',
                                              above=0.0)
    lockstep_max_lag_s: float = describe(
        0.25, 'In lockstep, how far (wall time) the sim may fall behind its real-time schedule '
        'and still make it up by stepping as soon as the loop answers; beyond that the '
        'schedule restarts from now, so after a long stall the sim does not race. With a '
        'lag of a few frames real_time_factor is the mean speed whenever the loop answers in '
        'less than a period on average; 0 = never catch up [s]', low=0.0)
    command_timing: str = describe(
        'frame', "Free run: from when a command acts. 'frame' (before): the frame step that "
        'follows its arrival holds it for the whole frame, from the frame start on, so a '
        "command that arrives within a frame acts as if it had no latency; 'arrival': from "
        'its arrival (the wall time since the last step, times real_time_factor, rounded to '
        'physics steps), the force before it until then, as a real base. Lockstep and the '
        'in-process loop step with the command of the frame either way', choices=COMMAND_TIMINGS)
    start_delay_s: float = describe(0.5, 'Wall-time pause after the peers connect, before t '
                                         'starts running [s]', low=0.0)
    stop_on_outcome: bool = describe(True, 'Freeze the world when the episode ends')
    exit_on_outcome: bool = describe(False, 'Exit the process after publishing the outcome')
    exit_linger_s: float = describe(1.0, 'Keep spinning this long after the outcome before '
                                         'exiting, so latched topics reach late readers [s]',
                                         low=0.0)
    ground_truth_every: int = describe(1, 'Publish /sim/ground_truth every N frames', low=1)
    fixed_frame: str = describe('odom', 'Fixed frame of clouds, odometry and markers',
                                nonempty=True)
    vehicle_frame: str = describe('base_link', 'Vehicle frame (child of odometry)',
                                  nonempty=True)
    sensor_frame: str = describe(
        'base_link', "Frame of /scan (and of the cloud with cloud_frame 'sensor'): the sensor "
                     'on the vehicle, sensor_offset_x_m ahead of vehicle_frame; equal to '
                     'vehicle_frame = the sensor at the vehicle origin', nonempty=True)
    sensor_offset_x_m: float = describe(
        0.0, 'Sensor origin ahead of the vehicle origin along its +x [m]; lidar beams start '
             'there (needs a sensor_frame of its own)',
        low=-SENSOR_OFFSET_LIMIT_M, high=SENSOR_OFFSET_LIMIT_M)
    cloud_frame: str = describe(
        'fixed', "Frame of /obstacles/points: 'fixed' = fixed_frame (the paper's point map), "
                 "'sensor' = sensor_frame (as a robot's sensor gives it)", choices=CLOUD_FRAMES)

    @property
    def physics_dt(self) -> float:
        """Physics step [s]."""
        return 1.0 / self.physics_rate_hz

    @property
    def sensor_dt(self) -> float:
        """Observation period [s]."""
        return 1.0 / self.sensor_rate_hz

    def validate(self) -> None:
        """Raise ``ValueError`` on a field outside its rule, or on inconsistent fields."""
        validate_fields(self)
        if self.physics_rate_hz < self.sensor_rate_hz:
            raise ValueError('physics_rate_hz must be >= sensor_rate_hz')
        if not self.lidar.min_range_m < self.lidar.max_range_m:
            raise ValueError('lidar needs min_range_m < max_range_m')
        if self.sensor_frame == self.fixed_frame:
            raise ValueError('sensor_frame must be on the vehicle, not the fixed_frame')
        if self.sensor_frame == self.vehicle_frame and self.sensor_offset_x_m != 0.0:
            raise ValueError('sensor_offset_x_m != 0 needs a sensor_frame other than '
                             'vehicle_frame')

    @property
    def cloud_frame_id(self) -> str:
        """Return the frame id of the published cloud (``cloud_frame`` resolved)."""
        return self.sensor_frame if self.cloud_frame == 'sensor' else self.fixed_frame

    @classmethod
    def from_yaml(cls, path: str | Path, node_name: str = 'sim_world_node') -> 'SimConfig':
        """Load the ``ros__parameters`` of ``node_name`` from a ROS parameter file."""
        return from_ros_params_yaml(cls, path, node_name)
