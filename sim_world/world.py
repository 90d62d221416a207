"""
The simulated world: moving rigid obstacles, the vehicle, sensing, the episode.

``SimWorld.step(command)`` holds the command for one sensor period: a (saturated) force [N]
for the point mass, ``(v, omega)`` for a unicycle base (``SimConfig.base_type``). It integrates
the vehicle exactly at the physics rate, checks the vehicle disc against the true polygons after
every physics step and returns what the sensor sees at the end of the period. Deterministic for a
given scenario and seed, with no ROS, so benchmarks can run the closed loop in-process.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
import json
import math

import numpy as np

from sim_world import geometry
from sim_world.config import SimConfig
from sim_world.obstacles import RigidObstacle
from sim_world.scenario import Scenario
from sim_world.sensing import Lidar, LidarScan, map_points
from sim_world.vehicle import PointMass, Unicycle

OBSTACLE_STATE_FIELDS = ('id', 'x', 'y', 'theta', 'vx', 'vy', 'omega')
OUTCOME_STATUSES = ('reached', 'collided', 'timeout')
_TIME_EPS = 1e-9


@dataclass
class EpisodeOutcome:
    """How an episode ended (DESIGN §8)."""

    status: str                      # 'reached' | 'collided' | 'timeout'
    t: float                         # sim time the episode ended [s]
    time_to_goal_s: float | None     # = t when reached, else None
    min_clearance_m: float           # smallest disc-to-polygon gap seen [m]
    path_length_m: float             # distance driven [m]
    final_state: list[float]         # [px, py, vx, vy]
    scenario: str = ''
    collided_with: int = -1          # obstacle id on 'collided'

    def to_dict(self) -> dict:
        """Return a JSON-ready dict."""
        return asdict(self)

    def to_json(self) -> str:
        """Return the outcome as one JSON line (what ``/sim/outcome`` carries)."""
        return json.dumps(self.to_dict(), sort_keys=True)


@dataclass
class Observation:
    """What the vehicle knows at time ``t``: its state and the sensed obstacle points."""

    t: float                          # sim time [s]
    state: np.ndarray                 # [px, py, vx, vy] [m, m/s]
    points: np.ndarray                # (M, 2) obstacle points in the fixed frame [m]
    point_obstacle_ids: np.ndarray    # (M,) true obstacle id of each point
    clearance_m: float                # current disc-to-polygon gap [m]
    scan: LidarScan | None = None     # lidar mode: ranges and angles
    outcome: EpisodeOutcome | None = None
    sensor_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)   # sensor frame in fixed frame
    cloud_in_sensor: bool = False     # cloud_points in the sensor frame (cloud_frame 'sensor')
    heading: float = 0.0              # vehicle yaw [rad] (0: the point mass never turns)
    yaw_rate: float = 0.0             # vehicle turn rate [rad/s]

    @property
    def cloud_points(self) -> np.ndarray:
        """Return the points as the cloud carries them: fixed frame, or the sensor frame."""
        if not self.cloud_in_sensor:
            return self.points
        x, y, yaw = self.sensor_pose
        c, s = math.cos(yaw), math.sin(yaw)
        rotation_to_sensor = np.array([[c, s], [-s, c]])   # R(yaw)^T
        relative = np.asarray(self.points, dtype=float).reshape(-1, 2) - (x, y)
        return relative @ rotation_to_sensor.T

    @property
    def ranges(self) -> np.ndarray | None:
        """Return the lidar ranges [m] (``inf`` = no return), shape (B,), or None in map mode."""
        return None if self.scan is None else self.scan.ranges


@dataclass
class _EpisodeStats:
    min_clearance_m: float = math.inf
    path_length_m: float = 0.0
    collided_with: int = -1


class SimWorld:
    """A scenario brought to life: obstacles move, the vehicle obeys commands, sensors sense."""

    def __init__(self, scenario: Scenario, config: SimConfig | None = None):
        """
        Place the vehicle at rest at the scenario start, at t = 0.

        :param scenario: obstacles, start, goal and limits.
        :param config: rates, sensing and vehicle limits (defaults: the team's fixed values).
        """
        self.scenario = scenario
        self.config = config if config is not None else SimConfig()
        self.config.validate()
        self.obstacles = [RigidObstacle.from_spec(spec) for spec in scenario.obstacles]
        self.vehicle = make_vehicle(self.config)
        self.lidar = Lidar(self.config.lidar)
        self.rng = np.random.default_rng(self.config.seed)
        self.radius = scenario.vehicle_radius_m
        self.goal = np.asarray(scenario.goal, dtype=float)
        self.state = np.array([scenario.start[0], scenario.start[1], 0.0, 0.0])
        # a unicycle's own state [x, y, theta, v, omega]: at rest, facing the goal
        self.base_state = (np.array([*self.state[:2], _heading_to(self.state[:2], self.goal),
                                     0.0, 0.0]) if isinstance(self.vehicle, Unicycle) else None)
        self.point_ids = np.concatenate(
            [np.full(obs.local_points.shape[0], obs.obstacle_id) for obs in self.obstacles]
        ).astype(int) if self.obstacles else np.zeros(0, dtype=int)
        self._physics_steps = 0
        self._stats = _EpisodeStats()
        self.outcome: EpisodeOutcome | None = None
        self._judge()

    # ------------------------------------------------------------------ time and truth
    @property
    def t(self) -> float:
        """Sim time [s], an exact multiple of the physics step."""
        return self._physics_steps * self.config.physics_dt

    def _time(self, t: float | None) -> float:
        return self.t if t is None else float(t)

    def polygons(self, t: float | None = None) -> list[tuple[int, np.ndarray]]:
        """Return ``(obstacle_id, polygon (k, 2))`` of every obstacle at ``t`` (default: now)."""
        tt = self._time(t)
        return [(obs.obstacle_id, obs.polygon(tt)) for obs in self.obstacles]

    def obstacle_points(self, t: float | None = None) -> np.ndarray:
        """Return all true obstacle points (M, 2) at ``t``; row order matches ``point_ids``."""
        tt = self._time(t)
        if not self.obstacles:
            return np.zeros((0, 2))
        return np.concatenate([obs.points(tt) for obs in self.obstacles])

    def point_velocities(self, t: float | None = None) -> np.ndarray:
        """Return the true velocity (M, 2) [m/s] of every obstacle point at ``t``."""
        tt = self._time(t)
        if not self.obstacles:
            return np.zeros((0, 2))
        return np.concatenate([obs.point_velocities(tt) for obs in self.obstacles])

    def obstacle_states(self, t: float | None = None) -> np.ndarray:
        """Return one row per obstacle with :data:`OBSTACLE_STATE_FIELDS` at ``t``."""
        tt = self._time(t)
        rows = [(obs.obstacle_id, *obs.pose(tt), obs.vx, obs.vy, obs.omega)
                for obs in self.obstacles]
        return np.asarray(rows, dtype=float).reshape(-1, len(OBSTACLE_STATE_FIELDS))

    def true_areas(self) -> dict[int, float]:
        """Return the true area [m^2] of every obstacle by id."""
        return {obs.obstacle_id: obs.area for obs in self.obstacles}

    def clearance(self, position: np.ndarray | None = None, t: float | None = None) -> float:
        """
        Return the gap [m] between the vehicle disc and the nearest true polygon.

        At ``position`` and ``t`` (defaults: now); <= 0 means collision.
        """
        pos = self.state[:2] if position is None else np.asarray(position, dtype=float)
        gaps = geometry.signed_distances_to_polygons(pos, [p for _, p in self.polygons(t)])
        return float(gaps.min()) - self.radius if gaps.size else math.inf

    @property
    def heading(self) -> float:
        """Vehicle yaw [rad]; always 0 for the point mass (it never turns)."""
        return 0.0 if self.base_state is None else float(self.base_state[2])

    @property
    def yaw_rate(self) -> float:
        """Vehicle turn rate [rad/s]; always 0 for the point mass."""
        return 0.0 if self.base_state is None else float(self.base_state[4])

    def brake_command(self, period_s: float) -> np.ndarray:
        """Return the command of a base that lost its commands and brakes (held ``period_s``)."""
        return self.vehicle.brake_command(self._vehicle_state(), period_s)

    def coast_command(self) -> np.ndarray:
        """Return the command of a base that lost its commands and coasts."""
        return self.vehicle.coast_command(self._vehicle_state())

    def _vehicle_state(self) -> np.ndarray:
        return self.state if self.base_state is None else self.base_state

    # ------------------------------------------------------------------ stepping
    def step(self, command: np.ndarray, duration: float | None = None) -> Observation:
        """
        Hold ``command`` for one sensor period or ``duration`` [s].

        The command is a force [N] (saturated per axis) for the point mass, ``[v [m/s],
        omega [rad/s]]`` (clipped to the limits) for a unicycle. Integrates at the physics
        rate, judging collision, goal and timeout after every physics step; a finished episode
        is frozen (further steps change nothing).
        """
        self.advance(command, duration)
        return self.observe()

    def advance(self, command: np.ndarray, duration: float | None = None) -> None:
        """Integrate as :meth:`step` does, without sensing the result (part of a frame)."""
        if self.outcome is None:
            period = self.config.sensor_dt if duration is None else float(duration)
            n_steps = max(1, int(round(period / self.config.physics_dt)))
            command = np.asarray(command, dtype=float).reshape(2)
            if not np.all(np.isfinite(command)):
                raise ValueError(f'command must be finite, got {command}')
            for _ in range(n_steps):
                before = self.state[:2].copy()
                self._advance(command)
                self._physics_steps += 1
                self._stats.path_length_m += float(np.linalg.norm(self.state[:2] - before))
                if self._judge():
                    break

    def _advance(self, command: np.ndarray) -> None:
        """Integrate the vehicle over one physics step."""
        dt = self.config.physics_dt
        if self.base_state is None:
            self.state = self.vehicle.step(self.state, command, dt)
        else:
            self.base_state = self.vehicle.step(self.base_state, command, dt)
            self.state = Unicycle.odometry_state(self.base_state)

    def _judge(self) -> bool:
        """Update clearance stats and end the episode on collision, goal or timeout."""
        polygons = self.polygons()
        gaps = geometry.signed_distances_to_polygons(
            self.state[:2], [poly for _, poly in polygons]) - self.radius
        gap = float(gaps.min()) if gaps.size else math.inf
        self._stats.min_clearance_m = min(self._stats.min_clearance_m, gap)
        status = None
        if gap <= 0.0:
            status = 'collided'
            self._stats.collided_with = polygons[int(np.argmin(gaps))][0]
        elif np.linalg.norm(self.state[:2] - self.goal) <= self.scenario.goal_tolerance_m:
            status = 'reached'
        elif self.t >= self.scenario.time_limit_s - _TIME_EPS:
            status = 'timeout'
        if status is not None:
            self.outcome = EpisodeOutcome(
                status=status, t=self.t,
                time_to_goal_s=self.t if status == 'reached' else None,
                min_clearance_m=self._stats.min_clearance_m,
                path_length_m=self._stats.path_length_m,
                final_state=[float(v) for v in self.state], scenario=self.scenario.name,
                collided_with=self._stats.collided_with)
        return status is not None

    # ------------------------------------------------------------------ sensing
    def sensor_pose(self) -> tuple[float, float, float]:
        """
        Return the sensor frame's pose ``(x [m], y [m], yaw [rad])`` in the fixed frame.

        ``sensor_offset_x_m`` ahead of the vehicle along its heading (the point mass keeps the
        fixed frame's heading, yaw 0, so ahead is +x of the fixed frame; a unicycle turns).
        """
        yaw = float(self.heading)
        x = float(self.state[0]) + self.config.sensor_offset_x_m * math.cos(yaw)
        y = float(self.state[1]) + self.config.sensor_offset_x_m * math.sin(yaw)
        return x, y, yaw

    def observe(self) -> Observation:
        """Return the observation at the current time (draws sensor noise from the seed)."""
        scan = None
        sensor = self.sensor_pose()
        if self.config.sensing_mode == 'lidar':   # beams start at the sensor, not the vehicle
            scan = self.lidar.scan(sensor[:2], self.polygons(), self.rng, sensor[2])
            points, ids = scan.points, scan.point_obstacle_ids
        else:
            points, keep = map_points(self.obstacle_points(), self.rng,
                                      self.config.point_noise_std_m, self.config.dropout_prob)
            ids = self.point_ids[keep]
        return Observation(t=self.t, state=self.state.copy(), points=points,
                           point_obstacle_ids=ids, clearance_m=self.clearance(), scan=scan,
                           outcome=self.outcome, sensor_pose=sensor,
                           cloud_in_sensor=self.config.cloud_frame == 'sensor',
                           heading=self.heading, yaw_rate=self.yaw_rate)


def make_vehicle(config: SimConfig) -> PointMass | Unicycle:
    """Return the vehicle model ``config.base_type`` names, with its limits."""
    if config.base_type == 'unicycle':
        return Unicycle(config.unicycle_max_speed_mps, config.unicycle_max_yaw_rate_rps,
                        config.unicycle_max_accel_mps2, config.unicycle_max_yaw_accel_rps2)
    return PointMass(config.mass_kg, config.max_force_n, config.max_speed_mps)


def _heading_to(start: np.ndarray, goal: np.ndarray) -> float:
    """Return the yaw [rad] from ``start`` towards ``goal`` (0 when they coincide)."""
    dx, dy = (np.asarray(goal, dtype=float)[:2] - np.asarray(start, dtype=float)[:2])
    return math.atan2(dy, dx) if dx or dy else 0.0
