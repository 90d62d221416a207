"""
Every planner parameter in one typed config (Table I of the paper plus what it leaves open).

``PlannerConfig`` is the MPC core's config (no ROS); ``PlannerNodeConfig`` holds what only the
ROS shell needs (topics, rates, timeouts). Both live in ``config/planner.yaml`` under
``planner_node: ros__parameters:`` with flat names, and the node declares both with
``ellipsoid_nav.ros_params.declare_config``.

Choices the paper leaves open (DESIGN §7), fixed team-wide: dt = 0.05 s, vehicle disc radius
0.2 m.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from pathlib import Path

from ellipsoid_common.config_io import describe, from_ros_params_yaml

DISCRETISATIONS = ('exact', 'euler')
SLACK_COSTS = ('linear', 'quadratic')
ENLARGEMENTS = ('minkowski', 'additive')


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f'{name} must be a positive number, got {value!r}')


def _non_negative(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f'{name} must be a non-negative number, got {value!r}')


@dataclass
class PlannerConfig:
    """The MPC of eq. (mpc): point mass, soft ellipse constraints, IPOPT through CasADi."""

    # --- model and horizon (Table I; dt is ours) ---
    dt: float = describe(0.05, 'MPC step and control period [s]')
    horizon: int = describe(20, 'Prediction horizon N [steps] (Table I)')
    mass: float = describe(1.0, 'Point mass m [kg] (Table I)')
    discretisation: str = describe(
        'exact', "Point-mass discretisation: 'exact' (zero-order hold, matches a fine "
        "simulator) or 'euler' (forward Euler, as the paper writes eq. (mpc))")
    # --- costs (Table I) ---
    q_diag: list[float] = describe(
        [1.0, 1.0, 1.0, 1.0], 'Tracking weight Q diagonal on (px, py, vx, vy) (Table I eye(4))')
    p_diag: list[float] = describe([0.1, 0.1], 'Control weight P diagonal on (Fx, Fy) [1/N^2] '
                                               '(Table I diag(.1, .1))')
    terminal_weight: float = describe(
        1.0, 'Multiplier of Q on the last stage (1 = the paper: no separate terminal cost)')
    slack_weight: float = describe(
        100.0, 'Slack weight S. Table I has S = eye(n_ell), i.e. 1; with Q = I and goals metres '
        'away that lets the plan cut ~0.5 m into obstacles (bench), so we use 100')
    tie_break_weight: float = describe(
        0.01, 'Linear reward on moving right of the line to the goal [1/m], faded out within '
        '1 m of the goal: breaks the symmetry of an obstacle dead ahead')
    slack_cost: str = describe(
        'linear', "Slack cost form: 'linear' S*sum(s) (exact penalty) or 'quadratic' S*sum(s^2)")
    psi: float = describe(0.15, 'Sensitivity psi of the relaxed collision constraint (Table I)')
    allow_slack: bool = describe(
        True, 'Soft collision constraints; false makes them hard (tests force solver failures)')
    # --- bounds (Table I) ---
    u_max: float = describe(20.0, 'Force bound |F| per axis [N] (Table I)')
    v_max: float = describe(20.0, 'Velocity bound |v| per axis [m/s] (Table I)')
    # --- obstacles ---
    max_ellipses: int = describe(12, 'Obstacle slots in the NLP (Map-5 has 12 ellipses); the '
                                     'nearest ellipses are used when there are more')
    vehicle_radius: float = describe(0.2, 'Vehicle disc radius [m]')
    safety_margin: float = describe(0.1, 'Extra clearance added to the vehicle radius [m] '
                                         '(covers motion between MPC samples)')
    enlargement: str = describe(
        'minkowski', "Enlarged ellipse: 'minkowski' (smallest-area ellipse of a family that "
        "contains the ellipse grown by the disc: never overlaps) or 'additive' (r1 + r, r2 + r "
        'as written in Brito 2019; not conservative for elongated ellipses)')
    max_extrapolation: float = describe(
        1.0, 'Largest age of an ellipse estimate extrapolated to the present [s]')
    max_obstacle_range: float = describe(
        50.0, 'Ellipses whose surface is farther than this from the vehicle are ignored [m]')
    # --- solver ---
    stall_progress: float = describe(
        0.05, 'A plan that brings the vehicle less than this closer to the goal, with a '
        'collision constraint active, is stalled: the next solve starts from a detour guess [m]')
    stall_multiplier: float = describe(
        1e-3, 'A collision constraint blocks a plan when its multiplier exceeds this. Real '
        'blocks measured 10-700; an interior-point solve leaves ~1e-6 on constraints far from '
        'the plan, which once read as a block kept a detour reward on for good (random seed '
        '1094 orbited its goal at 0.6 m until timeout)')
    detour_weight: float = describe(
        3.0, 'Sideways reward while a stalled plan is being steered around an obstacle [1/m]')
    detour_hold: float = describe(1.0, 'How long the detour reward stays on after a stall [s]')
    guess_speed: float = describe(3.0, 'Speed of the straight-line detour guess [m/s]')
    guide: bool = describe(
        True, 'Global guide (ours, not in the paper): when the straight line to the goal crosses '
        'an enlarged ellipse, the MPC tracks a virtual goal in the direction of the shortest grid '
        'path round the ellipses, as far away as that path is long (ellipsoid_planner/guide.py); '
        "false = the paper's MPC that tracks the goal directly")
    guide_resolution: float = describe(0.1, 'Grid cell of the guide [m]')
    guide_padding: float = describe(
        4.0, 'The guide grid covers the ellipses, but at most this far beyond the vehicle-goal '
        'box [m]')
    guide_window: float = describe(
        20.0, 'Half-size of the square window round the vehicle the guide and the MPC look at '
        '[m]: a goal outside it is approached through the point where the line to it leaves '
        'the window, so the grid (at most window + guide_padding from the vehicle) and the '
        'tracking cost stay bounded whatever the goal distance')
    guide_lookahead: float = describe(
        1.0, 'Arc length along the guide path of the point the virtual goal is aimed at [m]')
    guide_margin: float = describe(
        0.1, 'Extra growth of the enlarged ellipses on the guide grid, so the path keeps off '
        'the MPC constraint boundary [m]')
    guide_escape_radius: float = describe(
        0.5, 'The guide path may start this far from the vehicle (the vehicle can stand inside '
        'a grown ellipse) [m]')
    guide_retry_slack: float = describe(
        0.5, 'When the guide is engaged and a solve fails or its largest slack exceeds this, '
        'a second solve starts cold from the guide path and the cheaper usable plan is kept')
    max_iter: int = describe(100, 'IPOPT iteration cap per solve')
    max_cpu_time: float = describe(0.04, 'IPOPT CPU-time cap per solve [s]')
    tol: float = describe(1e-4, 'IPOPT convergence tolerance')
    acceptable_tol: float = describe(1e-2, 'IPOPT acceptable tolerance (an acceptable, finite '
                                           'result is used)')
    warm_start: bool = describe(True, 'Warm-start primal and dual values from the shifted '
                                      'previous solution')
    hessian_approximation: str = describe(
        'exact', "IPOPT Hessian: 'exact' or 'limited-memory'")
    # --- goal ---
    goal_tolerance: float = describe(0.15, 'Goal reached when the position is this close [m]')
    goal_speed_tolerance: float = describe(0.3, 'and the speed below this [m/s]')

    def validate(self) -> None:
        """Raise ``ValueError`` when a value makes the problem ill-posed."""
        _positive('dt', self.dt)
        if self.horizon < 1:
            raise ValueError(f'horizon must be >= 1, got {self.horizon}')
        if self.max_ellipses < 0:
            raise ValueError(f'max_ellipses must be >= 0, got {self.max_ellipses}')
        if self.max_iter < 1:
            raise ValueError(f'max_iter must be >= 1, got {self.max_iter}')
        for name in ('mass', 'psi', 'stall_progress', 'stall_multiplier', 'guess_speed',
                     'u_max', 'v_max',
                     'max_cpu_time', 'tol', 'acceptable_tol',
                     'goal_tolerance', 'max_obstacle_range', 'guide_resolution',
                     'guide_lookahead', 'guide_escape_radius', 'guide_window'):
            _positive(name, getattr(self, name))
        for name in ('slack_weight', 'vehicle_radius', 'safety_margin', 'max_extrapolation',
                     'goal_speed_tolerance', 'terminal_weight', 'tie_break_weight',
                     'detour_weight', 'detour_hold', 'guide_padding', 'guide_margin',
                     'guide_retry_slack'):
            _non_negative(name, getattr(self, name))
        if len(self.q_diag) != 4 or len(self.p_diag) != 2:
            raise ValueError('q_diag needs 4 values and p_diag 2 values')
        for value in list(self.q_diag) + list(self.p_diag):
            _non_negative('q_diag/p_diag entry', value)
        if self.discretisation not in DISCRETISATIONS:
            raise ValueError(f'discretisation must be one of {DISCRETISATIONS}')
        if self.slack_cost not in SLACK_COSTS:
            raise ValueError(f'slack_cost must be one of {SLACK_COSTS}')
        if self.enlargement not in ENLARGEMENTS:
            raise ValueError(f'enlargement must be one of {ENLARGEMENTS}')
        if self.hessian_approximation not in ('exact', 'limited-memory'):
            raise ValueError("hessian_approximation must be 'exact' or 'limited-memory'")

    @classmethod
    def from_yaml(cls, path: str | Path, node_name: str = 'planner_node') -> 'PlannerConfig':
        """Load from the node's ROS params file, ignoring the node-only parameters."""
        return from_ros_params_yaml(cls, path, node_name, ignore=(PlannerNodeConfig,))


@dataclass
class PlannerNodeConfig:
    """What only ``planner_node`` needs: topics, rates, timeouts, logging."""

    odom_topic: str = describe('/odom', 'Odometry input (nav_msgs/Odometry)')
    ellipses_topic: str = describe('/ellipses', 'Ellipse array input (DESIGN §3)')
    goal_topic: str = describe('/goal_pose', 'Goal input (geometry_msgs/PoseStamped)')
    cmd_force_topic: str = describe('/cmd_force', 'Force command output (WrenchStamped) [N]')
    path_topic: str = describe('/planner/path', 'Predicted trajectory output (nav_msgs/Path)')
    cmd_vel_topic: str = describe('/cmd_vel', 'Optional next-step velocity output (Twist)')
    publish_cmd_vel: bool = describe(False, 'Also publish the next-step velocity on cmd_vel_topic')
    frame_id: str = describe('odom', 'Fixed frame of commands and paths; odometry and goals in '
                                     'another frame are rejected (no tf here)')
    base_frame: str = describe('base_link', 'Expected child_frame_id of the odometry (the '
                                            'robot); other odometry is rejected')
    control_rate_hz: float = describe(20.0, 'Rate of the MPC solve timer [Hz]')
    odom_timeout: float = describe(0.5, 'Odometry older than this stops the planner (brake) [s]')
    ellipses_timeout: float = describe(
        0.3, 'Ellipses received longer ago than this brake the vehicle until fresh ones arrive '
        '(a few perception frames) [s]')
    max_input_ellipses: int = describe(
        100, 'Rows of an /ellipses message turned into obstacles, nearest to the vehicle first '
        '(bounded cost per message); the rest are counted as ellipses_capped')
    unknown_velocity_margin: float = describe(
        0.5, 'An ellipse whose velocity is not finite is kept as static with both semi-axes '
        'grown by this [m]')
    wait_for_ellipses: bool = describe(
        True, 'Brake until the first ellipse message arrives (never drive blind at start-up); '
              'false = plan in free space until perception speaks')
    twist_in_child_frame: bool = describe(
        False, 'Odometry twist is in child_frame_id (REP 105); false = in the odom frame '
        '(our sim)')
    log_period: float = describe(5.0, 'Period of the throttled solve-time summary [s]')
    executor_threads: int = describe(
        1, 'Executor threads (start-up only): 1 = SingleThreadedExecutor (a message arriving '
        'during a solve waits for it, ~10 ms, nothing is lost: reliable keep-last queues); > 1 = '
        'MultiThreadedExecutor, the solve timer in its own callback group so it can never delay '
        "the subscriptions. rclpy's MultiThreadedExecutor spins while a mutually exclusive group "
        'is busy (ros2/rclpy#1223, #1452), which slowed the lockstep demo loop measurably')
    debug_solves: bool = describe(False, 'Log one line per solve')

    def validate(self) -> None:
        """Raise ``ValueError`` on non-positive rates or timeouts, or empty frames."""
        for name in ('control_rate_hz', 'odom_timeout', 'ellipses_timeout', 'log_period',
                     'executor_threads', 'max_input_ellipses'):
            _positive(name, getattr(self, name))
        _non_negative('unknown_velocity_margin', self.unknown_velocity_margin)
        for name in ('frame_id', 'base_frame'):
            if not getattr(self, name):
                raise ValueError(f'{name} must not be empty')

    @classmethod
    def from_yaml(cls, path: str | Path, node_name: str = 'planner_node') -> 'PlannerNodeConfig':
        """Load from the node's ROS params file, ignoring the MPC parameters."""
        return from_ros_params_yaml(cls, path, node_name, ignore=(PlannerConfig,))


def config_replace(config: PlannerConfig, **changes) -> PlannerConfig:
    """Return a validated copy of ``config`` with some fields changed."""
    new = dataclasses.replace(config, **changes)
    new.validate()
    return new
