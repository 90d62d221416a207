"""
Every planner parameter in one typed config (Table I of the paper plus what it leaves open).

Three profiles, each one parameter file: ``config/planner.yaml`` the default, the fast profile
of issue 13 (a smoothed-distance, time-to-go position cost, no velocity weight, a plan that
must end at rest inside the horizon, swept collision constraints and the guide) and the values
of the dataclass defaults here, so a node started without a parameter file, the launch file,
the demo and every library user of ``PlannerConfig()`` run the same profile (test_mpc.py
checks that planner.yaml and the defaults agree); ``config/planner_table1.yaml`` Table I with
our guide round the ellipses (the default before issue 13; the tracking bench's reference
drive loads it explicitly, so its sequences stay comparable); ``config/planner_paper.yaml``
Table I: ``Q = I``, quadratic tracking, no terminal constraint, no guide.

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
from pathlib import Path

from ellipsoid_common.config_io import describe, from_ros_params_yaml, validate_fields
from ellipsoid_planner.step_schedule import schedule_errors

DISCRETISATIONS = ('exact', 'euler')
SLACK_COSTS = ('linear', 'quadratic')
ENLARGEMENTS = ('minkowski', 'additive')
HESSIAN_APPROXIMATIONS = ('exact', 'limited-memory')
SOLVERS = ('ipopt', 'fatrop', 'scp')
SCP_QP_SOLVERS = ('hpipm', 'qpoases', 'osqp')
BASE_TYPES = ('holonomic', 'unicycle')
POSITION_COSTS = ('quadratic', 'distance')
FAILURE_ACTIONS = ('follow_last_plan', 'brake')
WARM_START_SHIFTS = ('zero_force', 'repeat')
LATENCY_COMPENSATIONS = ('auto', 'fixed', 'none')   # not 'off': YAML reads it as false
SOLVE_MODES = ('inline', 'async')   # planner_node: solve in the tick, or in a worker thread


@dataclass
class PlannerConfig:
    """The MPC of eq. (mpc): point mass, soft ellipse constraints, IPOPT through CasADi."""

    # --- model and horizon (Table I; dt is ours) ---
    dt: float = describe(0.05, 'MPC step and control period [s]', above=0.0)
    horizon: int = describe(20, 'Prediction horizon N [steps] (Table I)', low=1)
    mass: float = describe(1.0, 'Point mass m [kg] (Table I)', above=0.0)
    discretisation: str = describe(
        'exact', "Point-mass discretisation: 'exact' (zero-order hold, matches a fine "
        "simulator) or 'euler' (forward Euler, as the paper writes eq. (mpc))",
        choices=DISCRETISATIONS)
    # --- costs (the fast default; Table I: config/planner_table1.yaml) ---
    q_diag: list[float] = describe(
        [10.0, 10.0, 0.0, 0.0], 'Tracking weight Q diagonal on (px, py, vx, vy): position only, '
        "with the 'distance' cost (the fast default); Table I's eye(4) also weighs velocity, so "
        'the vehicle slows long before the goal (~4x the bang-bang bound)',
        length=4, low=0.0)
    p_diag: list[float] = describe([0.01, 0.01], 'Control weight P diagonal on (Fx, Fy) '
                                                 '[1/N^2] (Table I diag(.1, .1))',
                                   length=2, low=0.0)
    terminal_weight: float = describe(
        1.0, 'Multiplier of Q on the last stage (1 = the paper: no separate terminal cost)',
        low=0.0)
    position_cost: str = describe(
        'distance', "Stage cost of the position error: 'quadratic' e'Qe (the paper) or "
        "'distance' sqrt(e'Qe + eps^2), a smoothed distance (time-to-go) whose pull is bounded",
        choices=POSITION_COSTS)
    distance_smoothing: float = describe(
        0.5, "eps of the 'distance' position cost [m]: quadratic within about eps of the goal",
        above=0.0)
    terminal_speed: float = describe(
        0.0, 'Bound on each velocity component of the last planned state [m/s]: 0 makes the '
        'plan end at rest (a terminal set from which the vehicle can always stop inside the '
        "horizon's view); a value above v_max is no terminal constraint (the paper)", low=0.0)
    slack_weight: float = describe(
        100.0, 'Slack weight S. Table I has S = eye(n_ell), i.e. 1; with Q = I and goals metres '
        'away that lets the plan cut ~0.5 m into obstacles (bench), so we use 100', low=0.0)
    tie_break_weight: float = describe(
        0.01, 'Linear reward on moving right of the line to the goal [1/m], faded out within '
        '1 m of the goal: breaks the symmetry of an obstacle dead ahead', low=0.0)
    slack_cost: str = describe(
        'linear', "Slack cost form: 'linear' S*sum(s) (exact penalty) or 'quadratic' S*sum(s^2)",
        choices=SLACK_COSTS)
    psi: float = describe(0.15, 'Sensitivity psi of the relaxed collision constraint (Table I)',
                          above=0.0)
    swept_collision: bool = describe(
        True, 'Keep the whole step between two samples off each ellipse, not only the samples: '
        'the constraint becomes c >= 1 + l^2 / 4 with l the step length relative to the '
        "ellipse in its normalised frame (ellipsoid_planner.mpc.swept_term). Off = the paper's "
        'sampled constraint, which a fast plan (0.5 m per step at 10 m/s) can cut between '
        'samples (random seed 1012 collided so)')
    allow_slack: bool = describe(
        True, 'Soft collision constraints; false makes them hard (tests force solver failures)')
    # --- bounds (Table I) ---
    u_max: float = describe(20.0, 'Force bound |F| per axis [N] (Table I)', above=0.0)
    v_max: float = describe(20.0, 'Velocity bound |v| per axis [m/s] (Table I)', above=0.0)
    # --- obstacles ---
    max_ellipses: int = describe(12, 'Obstacle slots in the NLP (Map-5 has 12 ellipses); the '
                                     'nearest ellipses are used when there are more', low=0)
    obstacle_slot_counts: list[int] = describe(
        [], 'Smaller NLPs (obstacle slots) built besides max_ellipses (IPOPT and scp): a solve '
        'uses the smallest that holds every ellipse within relevance_distance of its start '
        'guess, checks the plan against all the others and solves again with any it breaks '
        '(ellipsoid_planner/obstacle_slots.py). An IPOPT iteration costs ~2x more with 12 '
        'slots than with 3, and most ellipses are metres from a 1 s plan: [3, 6] takes ~20 % '
        'off the median Map-5 solve (not off its p95), but changed loops (lidar Map-1 '
        'collided, Map-5 under the CPU cap 5.3 s; docs/design.md), so opt-in; [] = always '
        'max_ellipses slots', low=1)
    relevance_distance: float = describe(
        1.0, 'An ellipse (enlarged) closer than this to the start guess of a solve is in its '
        'NLP [m]; the others only in the check of the plan', low=0.0)
    vehicle_radius: float = describe(0.2, 'Vehicle disc radius [m]', low=0.0)
    safety_margin: float = describe(0.1, 'Extra clearance added to the vehicle radius [m] '
                                         '(covers motion between MPC samples)', low=0.0)
    enlargement: str = describe(
        'minkowski', "Enlarged ellipse: 'minkowski' (smallest-area ellipse of a family that "
        "contains the ellipse grown by the disc: never overlaps) or 'additive' (r1 + r, r2 + r "
        'as written in Brito 2019; not conservative for elongated ellipses)', choices=ENLARGEMENTS)
    max_extrapolation: float = describe(
        1.0, 'Largest age of an ellipse estimate extrapolated to the present [s]', low=0.0)
    max_obstacle_range: float = describe(
        50.0, 'Ellipses whose surface is farther than this from the vehicle are ignored [m]',
        above=0.0)
    # --- solver ---
    stall_progress: float = describe(
        0.05, 'A plan that brings the vehicle less than this closer to the goal, with a '
        'collision constraint active, is stalled: the next solve starts from a detour guess [m]',
        above=0.0)
    stall_multiplier: float = describe(
        1e-3, 'A collision constraint blocks a plan when its multiplier exceeds this. Real '
        'blocks measured 10-700; an interior-point solve leaves ~1e-6 on constraints far from '
        'the plan, which once read as a block kept a detour reward on for good (random seed '
        '1094 orbited its goal at 0.6 m until timeout)', above=0.0)
    detour_weight: float = describe(
        3.0, 'Sideways reward while a stalled plan is being steered around an obstacle [1/m]',
        low=0.0)
    detour_hold: float = describe(1.0, 'How long the detour reward stays on after a stall [s]',
                                  low=0.0)
    guess_speed: float = describe(3.0, 'Speed of the straight-line detour guess [m/s]', above=0.0)
    guide: bool = describe(
        True, 'Global guide (ours, not in the paper): when the straight line to the goal crosses '
        'an enlarged ellipse, the MPC tracks a virtual goal in the direction of the shortest grid '
        'path round the ellipses, as far away as that path is long (ellipsoid_planner/guide.py); '
        "false = the paper's MPC that tracks the goal directly")
    guide_resolution: float = describe(0.1, 'Grid cell of the guide [m]', above=0.0)
    guide_padding: float = describe(
        4.0, 'The guide grid covers the ellipses, but at most this far beyond the vehicle-goal '
        'box [m]', low=0.0)
    guide_window: float = describe(
        20.0, 'Half-size of the square window round the vehicle the guide and the MPC look at '
        '[m]: a goal outside it is approached through the point where the line to it leaves '
        'the window, so the grid (at most window + guide_padding from the vehicle) and the '
        'tracking cost stay bounded whatever the goal distance', above=0.0)
    guide_lookahead: float = describe(
        1.0, 'Arc length along the guide path of the point the virtual goal is aimed at [m]',
        above=0.0)
    guide_margin: float = describe(
        0.1, 'Extra growth of the enlarged ellipses on the guide grid, so the path keeps off '
        'the MPC constraint boundary [m]', low=0.0)
    guide_escape_radius: float = describe(
        0.5, 'The guide path may start this far from the vehicle (the vehicle can stand inside '
        'a grown ellipse) [m]', above=0.0)
    guide_reuse_solves: int = describe(
        0, 'A guide path found by a grid search is used again for up to this many following '
        'solves while the goal stays, a path cell is within guide_escape_radius of the vehicle '
        'and every cell on from there is still free (ellipsoid_planner/guide_memory.py); 0 = '
        'search every solve', low=0)
    guide_retry_slack: float = describe(
        0.5, 'When the guide is engaged and a solve fails or its largest slack exceeds this, '
        'a second solve starts cold from the guide path and the cheaper usable plan is kept',
        low=0.0)
    failure_action: str = describe(
        'follow_last_plan', 'What a failed solve (CPU or iteration cap, infeasible, error) '
        "sends: 'follow_last_plan' the last successful plan's force of the present step (that "
        'plan was checked against the predicted obstacles; with terminal_speed 0 it ends at '
        'rest), the brake once it has run out or when it is unusable (none, another goal, the '
        "vehicle off it by more than failure_drift_tolerance); 'brake' always the brake, "
        'straight along the velocity and checked against nothing (the only choice before)',
        choices=FAILURE_ACTIONS)
    failure_drift_tolerance: float = describe(
        0.1, 'The last plan is followed only while following it open loop keeps the vehicle '
        'within this of the plan [m]: max(|dp|, |dp + dv T|) for the position and velocity '
        'errors dp, dv against the planned state now and T the time left in the plan; about '
        'the safety margin, which covers it', low=0.0)
    solver: str = describe(
        'ipopt', "NLP solver: 'ipopt' (MUMPS on the whole KKT system), 'fatrop' (the same "
        'interior-point method with a Riccati recursion over the horizon, in the casadi wheel; '
        "ellipsoid_planner/solver_fatrop.py) or 'scp' (sequential convex QPs solved by HPIPM, "
        'the scp_* fields; ellipsoid_planner/solver_scp.py); fatrop and scp are opt-in, see '
        'docs/design.md for the measurements. The caps below apply to all; a fatrop or scp '
        'result is only used when it is finite and meets every constraint', choices=SOLVERS)
    scp_qpsol: str = describe(
        'hpipm', 'solver: scp (sequential convex QPs, ellipsoid_planner/solver_scp.py): the QP '
        "solver; 'hpipm' (Riccati interior point on the stage structure) was the only one "
        'near IPOPT: qpoases and osqp took 89-190 ms per Map-5 solve', choices=SCP_QP_SOLVERS)
    scp_max_iter: int = describe(
        8, 'solver: scp: QPs per solve; at the cap a feasible plan with no slack above '
        'scp_unconverged_max_slack is used (a real-time-iteration plan), else the solve fails',
        low=1)
    scp_step_tol: float = describe(
        1e-3, 'solver: scp: converged when no variable moves more than this in a QP step '
        '[m, m/s, N]', above=0.0)
    scp_proximal_weight: float = describe(
        1e-4, 'solver: scp: rho of the proximal term rho |step|^2 added to the QP (keeps it '
        'strictly convex; Map-5 replay: 1e-2 -> 10, 1e-4 -> 4 QPs median)', above=0.0)
    scp_line_search: int = describe(
        6, 'solver: scp: halvings of a QP step tried until the l1 merit (cost + weight x row '
        'violations) decreases enough; 0 = full steps, which bounced between the sides of a '
        'curved row on the Map-1 replay (30 QPs, no convergence) where 6 converged in 4-7',
        low=0)
    scp_unconverged_max_slack: float = describe(
        1e-3, 'solver: scp: the largest collision slack an unconverged (capped) plan may have '
        'to be used', low=0.0)
    max_iter: int = describe(100, 'IPOPT iteration cap per solve', low=1)
    max_cpu_time: float = describe(0.04, 'IPOPT CPU-time cap per solve [s]', above=0.0)
    max_wall_time: float = describe(
        0.0, 'IPOPT wall-clock cap per solve [s]; 0 = none (max_cpu_time only). The CPU-time cap '
        'does not bound the latency when processes share the cores: on 2 loaded cores a solve '
        'within its 0.04 s of CPU took 150-300 ms, the base meanwhile holding the last force. A '
        'capped solve fails like any other (failure_action). The deterministic closed loop '
        'ignores it (ellipsoid_tools/closed_loop.py); fatrop and scp do not use it', low=0.0)
    tol: float = describe(1e-4, 'IPOPT convergence tolerance', above=0.0)
    acceptable_tol: float = describe(1e-2, 'IPOPT acceptable tolerance (an acceptable, finite '
                                           'result is used)', above=0.0)
    warm_start: bool = describe(True, 'Warm-start primal and dual values from the shifted '
                                      'previous solution')
    warm_start_shift: str = describe(
        'zero_force', "How the warm start's plan is shifted one step: 'zero_force' ends it with "
        'a zero-force step from its last state (meets the dynamics and, ending at rest, the '
        "terminal set; Map-5 replay: CPU-capped solves 2-4 -> 0), 'repeat' repeats its last "
        'state and force (before: the last step breaks the dynamics by u dt / m)',
        choices=WARM_START_SHIFTS)
    hessian_approximation: str = describe(
        'exact', "IPOPT Hessian: 'exact' or 'limited-memory'", choices=HESSIAN_APPROXIMATIONS)
    jit: bool = describe(
        False, "Compile the NLP's functions to C with jit_compiler: IPOPT through casadi's "
        'nlpsol jit (every planner compiles, ~20 s per NLP on a loaded machine; Map-5 replay '
        "~10 % off the median solve, the same plans), the SCP's derivatives through "
        'ellipsoid_planner/compiled.py (cached on disk by source hash: compiled once per NLP '
        'shape; ~2 % off). No compiler or a failed compile = no jit, never an error')
    jit_compiler: str = describe('gcc', 'C compiler command of jit', nonempty=True)
    # --- goal ---
    goal_tolerance: float = describe(0.15, 'Goal reached when the position is this close [m]',
                                     above=0.0)
    goal_speed_tolerance: float = describe(0.3, 'and the speed below this [m/s]', low=0.0)
    # --- global path (issue 14) ---
    path_lookahead: float = describe(
        2.0, 'When following a path (path_topic_in), the MPC is solved toward the point this '
        'far along the path beyond the point nearest to the vehicle (the carrot) [m]',
        above=0.0)
    # --- plan steps (issue 13: fewer stages, same time covered) ---
    plan_step_schedule: list[float] = describe(
        [], 'The lengths of the horizon plan steps [s], each a whole number of dt (the control '
        'period, still the command period): e.g. [0.1] * 10 plans the same 1 s in 10 stages, '
        'each step discretised exactly (ellipsoid_planner/step_schedule.py); plans are '
        'returned and kept on the dt grid. [] = horizon steps of dt. Opt-in: ~25-40 % off the '
        'Map-5 replay solves, but the loops take other ways (docs/design.md)', above=0.0)

    def validate(self) -> None:
        """Raise ``ValueError`` naming every field outside its rule (the problem is ill-posed)."""
        validate_fields(self)
        errors = schedule_errors(self.plan_step_schedule, self.horizon, self.dt,
                                 self.discretisation)
        if errors:
            raise ValueError('; '.join(errors))

    @classmethod
    def from_yaml(cls, path: str | Path, node_name: str = 'planner_node') -> 'PlannerConfig':
        """Load from the node's ROS params file, ignoring the node-only parameters."""
        return from_ros_params_yaml(cls, path, node_name, ignore=(PlannerNodeConfig,))


@dataclass
class PlannerNodeConfig:
    """What only ``planner_node`` needs: topics, rates, timeouts, logging."""

    odom_topic: str = describe('/odom', 'Odometry input (nav_msgs/Odometry)', nonempty=True)
    ellipses_topic: str = describe('/ellipses', 'Ellipse array input (DESIGN §3)', nonempty=True)
    goal_topic: str = describe('/goal_pose', 'Goal input (geometry_msgs/PoseStamped)',
                               nonempty=True)
    path_topic_in: str = describe(
        '/plan', "Global path input (nav_msgs/Path, Nav2's planner topic), followed through a "
        'carrot path_lookahead ahead; a path and a goal: the newer wins', nonempty=True)
    cmd_force_topic: str = describe('/cmd_force', 'Force command output (WrenchStamped) [N]',
                                    nonempty=True)
    path_topic: str = describe('/planner/path', 'Predicted trajectory output (nav_msgs/Path)',
                               nonempty=True)
    cmd_vel_topic: str = describe('/cmd_vel', 'Velocity output (Twist): the unicycle command, '
                                  'or the next-step velocity with publish_cmd_vel',
                                  nonempty=True)
    publish_cmd_vel: bool = describe(False, 'Holonomic base: also publish the next-step velocity '
                                            '(vx, vy in frame_id) on cmd_vel_topic')
    base_type: str = describe(
        'holonomic', "'holonomic': the paper's point mass, /cmd_force (and cmd_vel with "
        "publish_cmd_vel); 'unicycle': a differential-drive base, cmd_vel_topic carries "
        '(linear.x = v, angular.z = omega) in the base frame, by feedback linearisation of the '
        'point unicycle_lookahead_m ahead of the axle (ellipsoid_planner/unicycle.py); '
        "odometry is the axle's pose and twist. Start-up only, with the unicycle_* settings",
        choices=BASE_TYPES)
    unicycle_lookahead_m: float = describe(
        0.1, 'Unicycle: distance l of the planned point ahead of the axle [m]; the MPC avoids '
        'obstacles with vehicle_radius + l, and the axle stops up to goal_tolerance + l from '
        'the goal (keep that inside the goal area: 0.25 m < 0.3 m in the sim). Small l: tight '
        'tracking, sharp turns', above=0.0)
    unicycle_max_speed_mps: float = describe(3.0, 'Unicycle |v| limit of the commands [m/s]',
                                             above=0.0)
    unicycle_max_yaw_rate_rps: float = describe(6.0, 'Unicycle |omega| limit of the commands '
                                                     '[rad/s]', above=0.0)
    frame_id: str = describe('odom', 'Fixed frame of commands and paths; odometry and goals in '
                                     'another frame are rejected (no tf here)', nonempty=True)
    base_frame: str = describe('base_link', 'Expected child_frame_id of the odometry (the '
                                            'robot); other odometry is rejected', nonempty=True)
    control_rate_hz: float = describe(20.0, 'Rate of the MPC solve timer [Hz]', above=0.0)
    odom_timeout: float = describe(0.5, 'Odometry older than this stops the planner (zero '
                                        'force) [s]', above=0.0)
    ellipses_timeout: float = describe(
        0.3, 'Ellipses received longer ago than this brake the vehicle until fresh ones arrive '
        '(a few perception frames) [s]', above=0.0)
    path_timeout: float = describe(
        30.0, 'A path received longer ago than this brakes the vehicle until a new path or goal '
        'arrives [s]; 0 = a path never goes stale', low=0.0)
    max_input_ellipses: int = describe(
        100, 'Rows of an /ellipses message turned into obstacles, nearest to the vehicle first '
        '(bounded cost per message); the rest are counted as ellipses_capped', low=1)
    unknown_velocity_margin: float = describe(
        0.5, 'An ellipse whose velocity is not finite is kept as static with both semi-axes '
        'grown by this [m]', low=0.0)
    bridged_ellipse_depth: float = describe(
        0.5, 'An ellipse that holds the vehicle centre at least this deep inside (distance to '
        'its boundary) is left out of the plan [m]: the vehicle cannot be inside an obstacle, so '
        "the ellipse bridged free space (a laser's clusters across a gap), and its collision "
        'slack would push the vehicle out through whatever lies nearest. 0 = keep every '
        'ellipse', low=0.0)
    wait_for_ellipses: bool = describe(
        True, 'Brake until the first ellipse message arrives (never drive blind at start-up); '
              'false = plan in free space until perception speaks')
    twist_in_child_frame: bool = describe(
        False, 'Odometry twist is in child_frame_id (REP 105); false = in the odom frame '
        '(our sim)')
    log_period: float = describe(5.0, 'Period of the throttled solve-time summary [s]', above=0.0)
    executor_threads: int = describe(
        1, 'Executor threads (start-up only): 1 = SingleThreadedExecutor (a message arriving '
        'during a solve waits for it, ~10 ms, nothing is lost: reliable keep-last queues); > 1 = '
        'MultiThreadedExecutor, the solve timer in its own callback group so it can never delay '
        "the subscriptions. rclpy's MultiThreadedExecutor spins while a mutually exclusive group "
        'is busy (ros2/rclpy#1223, #1452), which slowed the lockstep demo loop measurably', low=1)
    debug_solves: bool = describe(False, 'Log one line per solve')
    # --- latency compensation (issue 13: a free-running loop; ellipsoid_planner/latency.py) ---
    latency_compensation: str = describe(
        'auto', 'Plan from the state the vehicle will be in when the command acts, not the '
        "odometry's: the state is predicted from its stamp under the commands already sent, "
        "and the obstacles to the same time. 'auto': the odometry's age plus the median of "
        'the recent measured command latencies (period start -> publish on the steady clock, '
        "times the node clock's rate); 'fixed': the age plus latency_compensation_s; 'none': "
        'plan from the odometry as it is (before; a lockstep sim, which waits for each command)',
        choices=LATENCY_COMPENSATIONS)
    latency_compensation_s: float = describe(
        0.05, "The command latency of 'fixed' [s]", low=0.0)
    latency_window: int = describe(
        20, "How many recent command latencies 'auto' takes the median of (20 = 1 s at 20 Hz)",
        low=1)
    max_prediction_s: float = describe(
        0.5, 'The state is predicted at most this far past its odometry stamp [s] (odometry '
        'older than odom_timeout stops the planner anyway)', low=0.0)
    hold_average: bool = describe(
        True, 'Send the mean of the forces of the plan over the time the command will be held '
        '(the median control period measured on the node clock) instead of its first force: a '
        'starved planner ticks every 150-200 ms and the fast profile often starts a plan with a '
        'full push it takes back a step later; a brake is sized to rest over that time, not one '
        'step (held 4 steps it would reverse the vehicle). Every period on time (lockstep): the '
        'first force and the one-step brake')
    latency_speed_budget_m: float = describe(
        1.0, 'Speed governor (ellipsoid_planner/speed_governor.py): the vehicle may cover at '
        'most this distance on one obstacle view, so above budget / age (the age of the newest '
        'ellipse stamp when the command acts) the push along the velocity becomes a brake back '
        'to that speed [m]; 1 m: 14 m/s on a view 0.07 s old (a quiet loop), 4 m/s on one '
        '0.25 s old (a starved loop). 0 = off', low=0.0)
    solve_mode: str = describe(
        'inline', "'inline': each control tick solves the MPC and publishes its first force (a "
        'slow solve delays the tick: on loaded cores it ticked every 100-400 ms); '
        "'async' (ellipsoid_planner/async_solve.py): the tick never waits for a solve, which "
        'runs in a worker thread; every tick publishes the force of the present step of the '
        'newest successful plan (braking when the vehicle left it or it ran out), and the '
        'rules that need no solve (odometry, ellipses, goal) act at once',
        choices=SOLVE_MODES)
    async_drift_tolerance: float = describe(
        0.3, 'solve_mode async: the newest plan is followed while following it open loop until '
        'a newer one takes over keeps the vehicle within this of it [m] (else the brake); '
        'after a failed solve failure_drift_tolerance applies, as inline. Ticks 10-20 ms off '
        "the plan's steps under the fast profile's full pushes (20 N: 0.2-0.4 m/s) exceeded "
        '0.1 m at most ticks (Map-5 free run)', above=0.0)

    def validate(self) -> None:
        """Raise ``ValueError`` naming every field outside its rule (e.g. a rate <= 0)."""
        validate_fields(self)

    @classmethod
    def from_yaml(cls, path: str | Path, node_name: str = 'planner_node') -> 'PlannerNodeConfig':
        """Load from the node's ROS params file, ignoring the MPC parameters."""
        return from_ros_params_yaml(cls, path, node_name, ignore=(PlannerConfig,))


def config_replace(config: PlannerConfig, **changes) -> PlannerConfig:
    """Return a validated copy of ``config`` with some fields changed."""
    new = dataclasses.replace(config, **changes)
    new.validate()
    return new
