"""
The closed loop in one process: sim -> perception -> MPC -> sim, deterministic, no DDS.

The same core classes the ROS nodes wrap (``SimWorld``, ``EllipsoidPerception``, ``MpcPlanner``)
are called in sequence once per control period, so a run is reproducible bit for bit and a
benchmark measures the algorithms, not the middleware. Perception and planning are treated as
instantaneous in simulated time (the sim waits for them); their wall-clock cost is recorded.
The planner's safety rules are :func:`ellipsoid_planner.supervisor.supervise`, the sim's
stepping and watchdog :class:`sim_world.episode.Episode`, as in the nodes. IPOPT's CPU-time cap
makes a solve depend on the machine's speed; ``deterministic=True`` turns it off
(:func:`deterministic_planner_config`) so only ``max_iter`` caps a solve. With a unicycle base
(``SimConfig.base_type``) the MPC plans the point ahead of the axle and its command goes to the
sim as ``(v, omega)`` (:mod:`ellipsoid_planner.unicycle`), as ``planner_node`` does.

Velocity error (DESIGN §8) is measured per frame and per track: each estimated ellipse is matched
to the true obstacle whose points it contains most (ties and empty ellipses: the obstacle nearest
to the ellipse centre). The truth it is compared with is the rigid-body velocity of that obstacle
*at the ellipse centre*, ``v_obs + omega x (c - p_obs)``, because an ellipse that covers one arm
of a rotating obstacle moves with that arm; ``omega_hat`` is compared with ``omega``.

Why an episode failed, for lidar sensing (issue 16) above all: every frame records whether the
vehicle centre lay inside an ellipse perception gave (``inside_ellipse``: an ellipse that
bridged free space, since the vehicle cannot be inside an obstacle) and how many such ellipses
the supervisor shrank to the vehicle (``bridged_ellipses``), and a collision is
explained by :func:`contact_account` (was the part hit inside an ellipse the planner had, seen
but outside every ellipse, or not seen at all in the last frame).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import time
from typing import Any

from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_common.track import Track
from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_perception.frontend import PerceptionFrontEnd, Rejection
from ellipsoid_planner.config import config_replace, PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.mpc import MpcPlanner
from ellipsoid_planner.reference_path import ReferencePath
from ellipsoid_planner.supervisor import PlannerInputs, supervise
from ellipsoid_planner.unicycle import (is_unicycle, planned_state, point_planner_config,
                                        twist_command)
import numpy as np
from sim_world.config import SimConfig
from sim_world.episode import Episode
from sim_world.geometry import polygon_area, signed_distance
from sim_world.scenario import load_scenario

VELOCITY_ERROR_COLUMNS: tuple[str, ...] = (
    'frame', 't', 'track_id', 'track_age', 'obstacle_id', 'err_v', 'err_omega',
    'true_vx', 'true_vy', 'true_omega', 'est_vx', 'est_vy', 'est_omega')
TRAJECTORY_COLUMNS: tuple[str, ...] = ('t', 'px', 'py', 'vx', 'vy')
FINAL_STATUSES: tuple[str, ...] = ('reached', 'collided', 'timeout')
STAGE_NAMES: tuple[str, ...] = ('clustering', 'mvee', 'refinement', 'tracking', 'total')
DETERMINISTIC_CPU_TIME_S = 1e3   # IPOPT CPU-time cap of a deterministic run: in effect none [s]
# What the vehicle hit, seen from what perception gave the planner in the last frame.
CONTACT_KINDS: dict[str, str] = {
    'in_ellipse': 'the part hit was inside an ellipse the planner had (it drove into it)',
    'seen_uncovered': 'the part hit was seen (a point within SEEN_RADIUS_M) but outside every '
                      'ellipse',
    'unseen': 'the part hit had no point within SEEN_RADIUS_M in the last frame (its back, '
              'occluded or out of view)'}
SEEN_RADIUS_M = 0.15   # a contact point this close to an observed point was seen [m]


@dataclass
class Snapshot:
    """What perception believed at one instant, for figures."""

    frame: int
    t: float                   # [s]
    state: np.ndarray          # vehicle (px, py, vx, vy) [m, m/s]
    points: np.ndarray         # (n, 2) observed points [m]
    tracks: list[Track]
    plan: np.ndarray           # (N+1, >=2) predicted MPC trajectory [m]


@dataclass
class EpisodeResult:
    """Everything one closed-loop episode produced (numpy arrays, picklable)."""

    scenario: str
    method: str
    status: str                             # reached / collided / timeout
    time_to_goal_s: float                   # nan unless reached
    min_clearance_m: float
    path_length_m: float
    sim_time_s: float
    wall_s: float
    n_frames: int
    perception_ms: np.ndarray               # (frames,) total per frame [ms]
    perception_stages: dict[str, np.ndarray]  # stage -> (frames,) [ms]
    n_points: np.ndarray                    # (frames,)
    n_ellipses: np.ndarray                  # (frames,)
    coverage: np.ndarray                    # (frames,) share of points inside an ellipse
    area_ratio: np.ndarray                  # (frames,) ellipse area / true area (nan: unknown)
    mpc_ms: np.ndarray                      # (solves,) [ms]
    mpc_ok: np.ndarray                      # (solves,) bool
    mpc_status: list[str]
    mpc_n_obstacles: np.ndarray             # (solves,) ellipses the NLP used
    mpc_max_slack: np.ndarray               # (solves,) largest collision slack (0 = met)
    clearance: np.ndarray                   # (frames,) true vehicle-disc gap at the frame [m]
    trajectory: np.ndarray                  # (steps, 5) TRAJECTORY_COLUMNS
    velocity_errors: np.ndarray             # (rows, 13) VELOCITY_ERROR_COLUMNS
    snapshots: list[Snapshot] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    # (frames,) bool: the vehicle centre inside an ellipse the planner was given
    inside_ellipse: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    contact: str = ''                       # collided: CONTACT_KINDS key of the part hit
    # (frames,) ellipses the supervisor left out: the vehicle deep inside (bridged free space)
    bridged_ellipses: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    @property
    def reached(self) -> bool:
        """Tell whether the vehicle reached the goal without collision before the time limit."""
        return self.status == 'reached'

    def frame_velocity_errors(self, how: str = 'mean') -> tuple[np.ndarray, np.ndarray]:
        """
        Return per-frame ``(err_v [m/s], err_omega [rad/s])`` over the frame's tracks.

        :param how: ``'mean'`` or ``'max'`` over the tracks seen in that frame; frames without
            a track give nan.
        """
        reduce = np.nanmean if how == 'mean' else np.nanmax
        err_v = np.full(self.n_frames, np.nan)
        err_w = np.full(self.n_frames, np.nan)
        rows = self.velocity_errors
        for frame in range(self.n_frames):
            sel = rows[:, 0] == frame
            if np.any(sel):
                err_v[frame] = reduce(rows[sel, 5])
                err_w[frame] = reduce(rows[sel, 6])
        return err_v, err_w

    def summary(self) -> dict[str, Any]:
        """Return scalar results (JSON-friendly) for tables."""
        return {
            'scenario': self.scenario, 'method': self.method, 'status': self.status,
            'time_to_goal_s': self.time_to_goal_s, 'min_clearance_m': self.min_clearance_m,
            'path_length_m': self.path_length_m, 'n_frames': self.n_frames,
            'perception_ms_median': _percentile(self.perception_ms, 50),
            'perception_ms_p95': _percentile(self.perception_ms, 95),
            'mpc_ms_median': _percentile(self.mpc_ms, 50),
            'mpc_ms_p95': _percentile(self.mpc_ms, 95),
            'mpc_failures': int(np.sum(~self.mpc_ok)) if self.mpc_ok.size else 0,
            'ellipses_median': _percentile(self.n_ellipses, 50),
            'coverage_min': float(np.min(self.coverage)) if self.coverage.size else float('nan'),
            'wall_s': self.wall_s,
        }


def _percentile(values: np.ndarray, q: float) -> float:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.percentile(values, q)) if values.size else float('nan')


# --------------------------------------------------------------------------------------------
# Ground truth: which obstacle each point belongs to, rigid-body velocity at a point
# --------------------------------------------------------------------------------------------

def assign_points_to_polygons(points: np.ndarray, polygons: list[np.ndarray]) -> np.ndarray:
    """
    Return, per point, the index of the nearest polygon (0 distance inside it); -1 if none.

    :param points: (n, 2) [m].
    :param polygons: closed polygons, each (k, 2) [m].
    """
    if len(polygons) == 0 or len(points) == 0:
        return np.full(len(points), -1, dtype=np.int64)
    distances = np.empty((len(points), len(polygons)))
    for index, polygon in enumerate(polygons):
        distances[:, index] = np.maximum(signed_distance(points, polygon), 0.0)
    return np.argmin(distances, axis=1)


def rigid_velocity_at(point: np.ndarray, obstacle_state: np.ndarray) -> np.ndarray:
    """Return ``v + omega x (point - p)`` [m/s] for an obstacle row (id, x, y, θ, vx, vy, ω)."""
    _, x, y, _, vx, vy, omega = obstacle_state[:7]
    return np.array([vx - omega * (point[1] - y), vy + omega * (point[0] - x)])


@dataclass
class GroundTruthFrame:
    """The true world at one observation: polygons, their obstacle rows, point ownership."""

    polygons: list[np.ndarray]
    polygon_obstacle: np.ndarray     # (m,) row index into ``states`` for each polygon
    states: np.ndarray               # (k, 7) id, x, y, θ, vx, vy, ω
    point_obstacle: np.ndarray       # (n,) row index into ``states`` for each point (-1 none)
    true_area: float                 # [m^2] sum of polygon areas


def ground_truth_frame(world: Any, t: float, points: np.ndarray,
                       point_ids: np.ndarray | None = None) -> GroundTruthFrame:
    """
    Collect the truth the sim knows at time ``t`` and tell which obstacle each point is on.

    :param point_ids: the observation's true obstacle id per point, when the sim gives it;
        otherwise each point goes to the nearest true polygon.
    """
    states = np.asarray(world.obstacle_states(t), dtype=float).reshape(-1, 7)
    polygons, owners = _world_polygons(world, t, states)
    if point_ids is not None and len(point_ids) == len(points):
        point_ids = np.asarray(point_ids).astype(np.int64)
        point_obstacle = np.full(len(points), -1, dtype=np.int64)
        for index, obstacle_id in enumerate(states[:, 0].astype(np.int64)):
            point_obstacle[point_ids == obstacle_id] = index
    else:
        point_polygon = assign_points_to_polygons(points, polygons)
        point_obstacle = np.where(point_polygon >= 0, owners[np.maximum(point_polygon, 0)], -1)
    area = float(sum(polygon_area(p) for p in polygons))
    return GroundTruthFrame(polygons, owners, states, point_obstacle, area)


def _world_polygons(world: Any, t: float, states: np.ndarray
                    ) -> tuple[list[np.ndarray], np.ndarray]:
    """
    Return the world's polygons at ``t`` and, per polygon, the row of its obstacle.

    ``SimWorld.polygons(t)`` may give plain arrays (one per obstacle, in state order) or
    ``(obstacle_id, polygon)`` pairs (several parts per obstacle); both are accepted.
    """
    raw = world.polygons(t)
    if isinstance(raw, dict):
        raw = list(raw.items())
    polygons: list[np.ndarray] = []
    owners: list[int] = []
    ids = [int(row[0]) for row in states]
    for index, item in enumerate(raw):
        if isinstance(item, tuple) and len(item) == 2 and np.ndim(item[1]) == 2:
            obstacle_id, polygon = item
            owner = ids.index(int(obstacle_id)) if int(obstacle_id) in ids else index
        else:
            polygon, owner = item, index
        polygons.append(np.asarray(polygon, dtype=float).reshape(-1, 2))
        owners.append(min(owner, max(len(ids) - 1, 0)))
    return polygons, np.asarray(owners, dtype=np.int64)


def match_track(track: Track, points: np.ndarray, truth: GroundTruthFrame) -> int:
    """
    Return the row in ``truth.states`` of the obstacle this track covers (-1 if no truth).

    The obstacle with most of its points inside the ellipse wins; an ellipse that contains no
    points goes to the obstacle with the nearest polygon to its centre.
    """
    from ellipsoid_perception.geometry import Ellipse
    if truth.states.shape[0] == 0:
        return -1
    ellipse = Ellipse(track.cx, track.cy, track.r1, track.r2, track.theta)
    inside = ellipse.contains(points) & (truth.point_obstacle >= 0) if len(points) else []
    if np.any(inside):
        counts = np.bincount(truth.point_obstacle[inside], minlength=truth.states.shape[0])
        return int(np.argmax(counts))
    if not truth.polygons:
        centres = truth.states[:, 1:3]
        return int(np.argmin(np.linalg.norm(centres - track.center, axis=1)))
    nearest = assign_points_to_polygons(track.center[None, :], truth.polygons)[0]
    return int(truth.polygon_obstacle[nearest])


def velocity_error_rows(frame: int, t: float, tracks: list[Track], points: np.ndarray,
                        truth: GroundTruthFrame) -> list[list[float]]:
    """Return one ``VELOCITY_ERROR_COLUMNS`` row per matched track."""
    rows = []
    for track in tracks:
        row_index = match_track(track, points, truth)
        if row_index < 0:
            continue
        state = truth.states[row_index]
        v_true = rigid_velocity_at(track.center, state)
        err_v = float(np.hypot(track.vx - v_true[0], track.vy - v_true[1]))
        err_w = float(abs(track.omega - state[6]))
        rows.append([frame, t, track.id, track.age, state[0], err_v, err_w,
                     v_true[0], v_true[1], state[6], track.vx, track.vy, track.omega])
    return rows


def coverage_and_area(tracks: list[Track], points: np.ndarray, true_area: float
                      ) -> tuple[float, float]:
    """Return (share of points inside some ellipse, total ellipse area / true area)."""
    from ellipsoid_perception.geometry import Ellipse
    ellipses = [Ellipse(t.cx, t.cy, t.r1, t.r2, t.theta) for t in tracks]
    area = float(sum(np.pi * e.r1 * e.r2 for e in ellipses))
    ratio = area / true_area if true_area > 0.0 else float('nan')
    if len(points) == 0:
        return 1.0, ratio
    covered = np.zeros(len(points), dtype=bool)
    for ellipse in ellipses:
        covered |= ellipse.contains(points, 1e-6)
    return float(np.mean(covered)), ratio


# --------------------------------------------------------------------------------------------
# The episode
# --------------------------------------------------------------------------------------------

def _status_of(outcome: Any) -> str:
    if outcome is None:
        return 'running'
    status = getattr(outcome, 'status', outcome)
    return str(getattr(status, 'value', status))


def _scenario_name(scenario: Any) -> str:
    return str(getattr(scenario, 'name', 'scenario'))


def method_name(config: PerceptionConfig) -> str:
    """Return a short label for the perception configuration (the clustering method)."""
    return config.clustering.method


def _record_frame_stats(stats: dict[str, Any], stages: dict[str, list[float]], frame: int
                        ) -> None:
    """Append the per-stage [ms] values of one frame; a stage missing in a frame gives nan."""
    for key, value in (stats or {}).items():
        is_stage = key.endswith('_ms') or key in STAGE_NAMES
        if is_stage and isinstance(value, (int, float)):
            name = key[:-3] if key.endswith('_ms') else key
            stages.setdefault(name, [float('nan')] * frame).append(float(value))
    for values in stages.values():
        if len(values) < frame + 1:
            values.append(float('nan'))


def deterministic_planner_config(config: PlannerConfig) -> PlannerConfig:
    """
    Return ``config`` with IPOPT's CPU-time and wall-time caps off; ``max_iter`` stays the cap.

    A CPU-time (or wall-time) cap ends a solve at a point that depends on the machine's speed
    (and load), so a closed loop under it is not reproducible across machines; an iteration
    cap is.
    """
    return config_replace(config, max_cpu_time=DETERMINISTIC_CPU_TIME_S, max_wall_time=0.0)


def unicycle_rules(sim_config: SimConfig) -> PlannerNodeConfig:
    """Return the planner node config of a unicycle base with the sim's speed limits."""
    rules = PlannerNodeConfig(base_type='unicycle',
                              unicycle_max_speed_mps=sim_config.unicycle_max_speed_mps,
                              unicycle_max_yaw_rate_rps=sim_config.unicycle_max_yaw_rate_rps)
    rules.validate()
    return rules


def _planner_rules(sim_config: SimConfig, node_config: PlannerNodeConfig | None
                   ) -> PlannerNodeConfig:
    """Return the node config of the loop; its base type must be the sim's."""
    if node_config is None:
        return unicycle_rules(sim_config) if sim_config.base_type == 'unicycle' \
            else PlannerNodeConfig()
    if node_config.base_type != sim_config.base_type:
        raise ValueError(f'planner base_type {node_config.base_type!r} does not drive the '
                         f'sim base_type {sim_config.base_type!r}')
    return node_config


def run_episode(scenario: Any, perception_config: PerceptionConfig | None = None,
                planner_config: Any = None, sim_config: Any = None, record_every: int = 0,
                record_frames: tuple[int, ...] = (), measure_velocity: bool = True,
                max_frames: int = 0, perception: Any = None,
                deterministic: bool = False,
                node_config: PlannerNodeConfig | None = None,
                path: np.ndarray | None = None,
                planner_factory: Any = None) -> EpisodeResult:
    """
    Run one closed-loop episode until the goal is reached, a collision or the time limit.

    :param scenario: a ``sim_world`` Scenario (or a name / path for ``load_scenario``).
    :param perception_config: perception configuration (method and knobs); default = ours.
    :param planner_config: ``PlannerConfig``; default = the planner's defaults.
    :param sim_config: ``SimConfig``; default = the sim's defaults.
    :param record_every: keep a snapshot (points, tracks, plan) every this many frames, from
        frame 0 (0 = none).
    :param record_frames: extra frame indices to snapshot.
    :param measure_velocity: compute velocity errors against ground truth per frame.
    :param max_frames: stop after this many frames (0 = run to the scenario's end).
    :param perception: an object with ``update(points, stamp) -> list[Track]`` (and optional
        ``last_stats``) used instead of ``EllipsoidPerception(perception_config)`` (tests).
    :param deterministic: plan with :func:`deterministic_planner_config` (no CPU-time cap), so
        the run does not depend on the machine's speed.
    :param node_config: the planner node's rules (timeouts, base type and unicycle settings);
        default: the node's defaults, or :func:`unicycle_rules` for a unicycle sim.
    :param path: a global path (n, 2) [m] the planner follows instead of tracking the goal
        (:class:`ReferencePath`, as a ``nav_msgs/Path`` in the node); the sim still ends the
        episode at the scenario's goal, so give a path that ends there.
    :param planner_factory: builds the planner from its config instead of ``MpcPlanner``
        (experiments that inject solver failures, ``ellipsoid_tools.failure_bench``).
    """
    if isinstance(scenario, str):
        scenario = load_scenario(scenario)
    perception_config = perception_config or PerceptionConfig()
    planner_config = planner_config or PlannerConfig()
    if deterministic:
        planner_config = deterministic_planner_config(planner_config)
    sim_config = sim_config or SimConfig()
    rules = _planner_rules(sim_config, node_config)  # inputs here are always fresh
    unicycle = is_unicycle(rules)
    episode = Episode(scenario, sim_config)
    world = episode.world
    if perception is None:
        from ellipsoid_perception.pipeline import EllipsoidPerception
        perception = EllipsoidPerception(perception_config)
    front = PerceptionFrontEnd(perception)     # the sim's points are in the fixed frame
    planner = (planner_factory or MpcPlanner)(point_planner_config(planner_config, rules))
    goal = np.asarray(scenario.goal, dtype=float)[:2]
    reference = ReferencePath(path) if path is not None else None

    wall_start = time.perf_counter()
    perception_ms: list[float] = []
    stages: dict[str, list[float]] = {}
    n_points: list[int] = []
    n_ellipses: list[int] = []
    coverage: list[float] = []
    area_ratio: list[float] = []
    mpc_ms: list[float] = []
    mpc_ok: list[bool] = []
    mpc_status: list[str] = []
    mpc_n_obstacles: list[int] = []
    mpc_max_slack: list[float] = []
    clearance: list[float] = []
    velocity_rows: list[list[float]] = []
    snapshots: list[Snapshot] = []
    notes: list[str] = []
    inside_ellipse: list[bool] = []
    bridged: list[int] = []
    tracks: list[Track] = []
    points = np.empty((0, 2))

    observation = episode.begin()
    total_true_area = _total_true_area(world)
    trajectory = [[observation.t, *np.asarray(observation.state, dtype=float)[:4]]]
    frame = 0
    while _status_of(observation.outcome) not in FINAL_STATUSES:
        points = np.asarray(observation.points, dtype=float).reshape(-1, 2)
        state = np.asarray(observation.state, dtype=float)[:4]
        t_now = float(observation.t)

        # As the node and replay; a lidar's beams start at the sensor (the beams' evidence).
        origin = observation.sensor_pose[:2] if observation.scan is not None else None
        answer = front.process(t_now, front.fixed_frame, points, sensor_origin=origin)
        if isinstance(answer, Rejection):
            raise RuntimeError(f'perception rejected frame {frame}: {answer}') from answer.error
        tracks, elapsed_ms, stats = answer.tracks, answer.compute_ms, answer.stats
        perception_ms.append(float(stats.get('total', stats.get('total_ms', elapsed_ms))))
        _record_frame_stats(stats, stages, frame)
        n_points.append(len(points))
        n_ellipses.append(len(tracks))

        truth = (ground_truth_frame(world, t_now, points,
                                    getattr(observation, 'point_obstacle_ids', None))
                 if measure_velocity else None)
        cov, ratio = coverage_and_area(tracks, points, total_true_area)
        coverage.append(cov)
        area_ratio.append(ratio)
        inside_ellipse.append(vehicle_inside(tracks, state[0:2]))
        if truth is not None:
            velocity_rows.extend(velocity_error_rows(frame, t_now, tracks, points, truth))

        plan_state = planned_state(state, observation.heading, observation.yaw_rate, rules)
        command = supervise(planner, PlannerInputs(t_now, plan_state, 0.0, goal, tuple(tracks),
                                                   0.0, reference), rules)
        result = command.result
        bridged.append(int(command.bridged_ellipses))
        mpc_ms.append(float(result.solve_ms) if result is not None else 0.0)
        mpc_ok.append(bool(result.ok) if result is not None else True)
        mpc_status.append(str(result.status) if result is not None
                          else f'{command.decision.action}: {command.decision.reason}')
        mpc_n_obstacles.append(int(getattr(result, 'n_obstacles_used', 0)))
        mpc_max_slack.append(float(getattr(result, 'max_slack', 0.0)))
        clearance.append(float(getattr(observation, 'clearance_m', float('nan'))))

        if _wants_snapshot(frame, record_every, record_frames):
            plan = result.trajectory if result is not None else state[None, :]
            snapshots.append(Snapshot(frame, t_now, state.copy(), points.copy(), tracks,
                                      np.asarray(plan, dtype=float)))
        sent = (twist_command(command, observation.heading, rules) if unicycle
                else np.asarray(command.force, dtype=float)[:2])
        observation = episode.apply(sent)
        trajectory.append([observation.t, *np.asarray(observation.state, dtype=float)[:4]])
        frame += 1
        if max_frames and frame >= max_frames:
            notes.append(f'stopped after max_frames={max_frames}')
            break

    outcome = observation.outcome if observation.outcome is not None else world.outcome
    status = _status_of(outcome)
    if status not in FINAL_STATUSES:
        status = 'timeout'
    ttg = getattr(outcome, 'time_to_goal_s', None)
    contact = (contact_account(world, outcome, tracks, points) if status == 'collided'
               else '')
    return EpisodeResult(
        scenario=_scenario_name(scenario), method=method_name(perception_config),
        status=status,
        time_to_goal_s=float(ttg) if (status == 'reached' and ttg is not None) else float('nan'),
        min_clearance_m=float(getattr(outcome, 'min_clearance_m', float('nan'))),
        path_length_m=float(getattr(outcome, 'path_length_m', float('nan'))),
        sim_time_s=float(observation.t), wall_s=time.perf_counter() - wall_start,
        n_frames=frame, perception_ms=np.asarray(perception_ms),
        perception_stages={k: np.asarray(v) for k, v in stages.items()},
        n_points=np.asarray(n_points), n_ellipses=np.asarray(n_ellipses),
        coverage=np.asarray(coverage), area_ratio=np.asarray(area_ratio),
        mpc_ms=np.asarray(mpc_ms), mpc_ok=np.asarray(mpc_ok, dtype=bool), mpc_status=mpc_status,
        mpc_n_obstacles=np.asarray(mpc_n_obstacles),
        mpc_max_slack=np.asarray(mpc_max_slack), clearance=np.asarray(clearance),
        trajectory=np.asarray(trajectory),
        velocity_errors=np.asarray(velocity_rows, dtype=float).reshape(
            -1, len(VELOCITY_ERROR_COLUMNS)),
        snapshots=snapshots, notes=notes,
        inside_ellipse=np.asarray(inside_ellipse, dtype=bool), contact=contact,
        bridged_ellipses=np.asarray(bridged, dtype=int))


def vehicle_inside(tracks: list[Track], position: np.ndarray) -> bool:
    """Tell whether ``position`` [m] lies inside one of the tracks' ellipses."""
    return any(ellipse_level(position[0], position[1], t.cx, t.cy, t.r1, t.r2, t.theta) <= 1.0
               for t in tracks)


def nearest_boundary_point(point: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Return the point of a closed polygon's boundary (k, 2) nearest to ``point`` [m]."""
    start = np.asarray(polygon, dtype=float)
    end = np.roll(start, -1, axis=0)
    edge = end - start
    length2 = np.maximum(np.sum(edge * edge, axis=1), 1e-18)
    share = np.clip(np.sum((point - start) * edge, axis=1) / length2, 0.0, 1.0)
    candidates = start + share[:, None] * edge
    return candidates[int(np.argmin(np.linalg.norm(candidates - point, axis=1)))]


def contact_account(world: Any, outcome: Any, tracks: list[Track], points: np.ndarray) -> str:
    """
    Return the :data:`CONTACT_KINDS` key of what the vehicle hit ('' when it cannot tell).

    The contact point is the point of the hit obstacle's polygons nearest to the vehicle when
    the episode ended; it is judged against the last frame's ellipses (the planner's input)
    and observed points.
    """
    final = getattr(outcome, 'final_state', None)
    hit = int(getattr(outcome, 'collided_with', -1))
    if final is None or hit < 0:
        return ''
    position = np.asarray(final, dtype=float)[0:2]
    t_end = float(getattr(outcome, 't', 0.0))
    states = np.asarray(world.obstacle_states(t_end), dtype=float).reshape(-1, 7)
    polygons, owners = _world_polygons(world, t_end, states)
    mine = [poly for poly, owner in zip(polygons, owners)
            if len(states) and int(states[owner, 0]) == hit]
    if not mine:
        return ''
    contacts = [nearest_boundary_point(position, poly) for poly in mine]
    contact = min(contacts, key=lambda c: float(np.linalg.norm(c - position)))
    if vehicle_inside(tracks, contact):
        return 'in_ellipse'
    if len(points) and float(np.min(np.linalg.norm(points - contact, axis=1))) <= SEEN_RADIUS_M:
        return 'seen_uncovered'
    return 'unseen'


def _total_true_area(world: Any) -> float:
    """Return the summed true obstacle area [m^2] (0 when the sim does not say)."""
    areas = getattr(world, 'true_areas', None)
    if callable(areas):
        return float(sum(areas().values()))
    return float(sum(polygon_area(p) for p in _world_polygons(
        world, 0.0, np.asarray(world.obstacle_states(), dtype=float).reshape(-1, 7))[0]))


def _wants_snapshot(frame: int, record_every: int, record_frames: tuple[int, ...]) -> bool:
    if frame in record_frames:
        return True
    return record_every > 0 and frame % record_every == 0


def _initial_observation(world: Any) -> Any:
    """Return the observation at t = 0 (before any force was applied)."""
    for name in ('observe', 'observation', 'reset'):
        method = getattr(world, name, None)
        if callable(method):
            observation = method()
            if observation is not None:
                return observation
    raise AttributeError('SimWorld offers no initial observation (observe/reset)')
