# The paper's planner profile (Kaymaz & Ure 2023, Table I; no guide): select it by passing this
# file instead of planner.yaml (the default, fast profile of issue 13). ellipsoid_planner/config.py
# documents every parameter; dt and the vehicle radius are the team-wide choices of DESIGN §7.
planner_node:
  ros__parameters:
    # --- MPC model and horizon ---
    dt: 0.05                      # [s] MPC step = control period (ours; the paper gives none)
    horizon: 20                   # N (Table I)
    mass: 1.0                     # [kg] (Table I)
    discretisation: exact         # 'exact' zero-order hold, or 'euler' as eq. (mpc) is written
    # --- costs ---
    q_diag: [1.0, 1.0, 1.0, 1.0]  # Q = eye(4) (Table I)
    p_diag: [0.1, 0.1]            # P = diag(.1, .1) (Table I)
    position_cost: quadratic      # e' Q e, as eq. (mpc)
    distance_smoothing: 0.5       # [m] (unused with the quadratic cost)
    terminal_weight: 1.0          # 1 = no separate terminal cost, as in the paper
    terminal_speed: 1000.0        # [m/s] above v_max = no terminal constraint, as in the paper
    slack_weight: 100.0           # Table I: S = eye(n_ell) (= 1); 1 lets plans cut ~0.5 m into
                                  # obstacles (python -m ellipsoid_tools.planner_bench), hence 100
    tie_break_weight: 0.01        # keep-right reward [1/m]: breaks dead-ahead symmetry
    slack_cost: linear            # S * sum(s) (exact penalty) or 'quadratic'
    psi: 0.15                     # relaxed-constraint sensitivity (Table I)
    allow_slack: true
    swept_collision: false        # sampled constraints, as the paper (the default, planner.yaml,
                                  # keeps the whole step between samples off the ellipses)
    # --- bounds (Table I) ---
    u_max: 20.0                   # [N] per axis
    v_max: 20.0                   # [m/s] per axis
    # --- obstacles ---
    max_ellipses: 12              # NLP obstacle slots (Map-5 has 12 ellipses)
    obstacle_slot_counts: []      # no smaller NLPs (opt-in, planner.yaml)
    relevance_distance: 1.0       # [m] (used only with obstacle_slot_counts)
    vehicle_radius: 0.2           # [m] (ours, DESIGN §7)
    safety_margin: 0.1            # [m] extra clearance (motion between MPC samples)
    enlargement: minkowski        # or 'additive' (alpha = r2 + r, beta = r1 + r, Brito 2019)
    max_extrapolation: 1.0        # [s]
    max_obstacle_range: 50.0      # [m]
    # --- global guide (ours; guide: false = the paper's MPC, which tracks the goal directly) ---
    guide: false                  # the paper's MPC tracks the goal directly
    guide_resolution: 0.1         # [m] grid cell
    guide_padding: 4.0            # [m] grid covers the ellipses, at most this beyond the box
    guide_window: 20.0            # [m] half-size of the window round the vehicle (far goals)
    guide_lookahead: 1.0          # [m] carrot arc length along the path
    guide_margin: 0.1             # [m] extra ellipse growth on the grid
    guide_escape_radius: 0.5      # [m] the path may start this far from the vehicle
    guide_reuse_solves: 0         # >0: reuse the last guide path for up to this many solves
                                  # while it stays free (guide_memory.py): guide median 2.3 ->
                                  # 0.7 ms on Map-5, but a longer way is kept after a shorter
                                  # one opens (Map-1 1.34 -> 2.26 s, seed 1003 3.2 -> 8.1 s
                                  # with 5): opt-in (design.md §9)
    guide_retry_slack: 0.5        # failed solve or slack above this -> 2nd solve from the path
    # --- IPOPT and warm start ---
    stall_progress: 0.05          # [m] less progress per plan = stalled -> detour guess
    stall_multiplier: 0.001       # a collision multiplier above this = the plan is blocked
    detour_weight: 3.0            # [1/m] sideways reward while steering round a stall
    detour_hold: 1.0              # [s]
    guess_speed: 3.0              # [m/s] straight-line detour guess
    # --- failed solve ---
    # The paper's plans do not end at rest (no terminal set): the rest of one is no safe
    # fallback past its end, so a failed solve brakes, as before (docs/design.md §10).
    failure_action: brake         # or follow_last_plan
    failure_drift_tolerance: 0.1  # [m] off the plan by more -> brake
    # --- IPOPT caps ---
    max_iter: 100
    max_cpu_time: 0.04            # [s]
    max_wall_time: 0.0            # [s] wall-clock cap, 0 = none: 0.045 failed 72 of 87 Map-5 solves
                                  # on loaded cores (free run, docs/design.md §5)
    tol: 0.0001
    acceptable_tol: 0.01
    warm_start: true
    warm_start_shift: zero_force  # the shifted plan ends with a zero-force step
    hessian_approximation: exact
    jit: false                    # true: the NLP compiled to C (IPOPT ~10 % faster, the same
                                  # plans, but ~20 s of gcc per NLP at start; design.md §9)
    jit_compiler: gcc             # no compiler or a failed compile = no jit, never an error
    # --- goal ---
    goal_tolerance: 0.15          # [m]
    goal_speed_tolerance: 0.3     # [m/s]
    # --- node only ---
    odom_topic: /odom
    ellipses_topic: /ellipses
    goal_topic: /goal_pose
    cmd_force_topic: /cmd_force
    path_topic: /planner/path
    cmd_vel_topic: /cmd_vel
    publish_cmd_vel: false
    frame_id: odom                # odometry and goals in another frame are rejected
    base_frame: base_link         # expected odometry child_frame_id
    control_rate_hz: 20.0         # [Hz]
    odom_timeout: 0.5             # [s]
    ellipses_timeout: 0.3         # [s] older /ellipses -> brake until fresh ones arrive
    max_input_ellipses: 100       # rows per /ellipses message used, nearest first
    unknown_velocity_margin: 0.5  # [m] growth of an ellipse with a non-finite velocity
    bridged_ellipse_depth: 0.5    # [m] vehicle centre this deep in an ellipse -> left out: the
                                  # vehicle is never inside an obstacle, so the ellipse bridged
                                  # free space (a laser's clusters across a gap; issue 16: kept,
                                  # its slack pushed the vehicle through a plus on Map-5); 0 = off
    wait_for_ellipses: true       # brake until the first /ellipses message (never drive blind)
    twist_in_child_frame: false
    log_period: 5.0               # [s]
    executor_threads: 1           # 1 = SingleThreadedExecutor (rclpy#1223); > 1 multi-threaded
    debug_solves: false
    # Latency compensation (issue 13; ellipsoid_planner/latency.py): in a free-running loop the
    # command acts 0-250 ms (Map-5 demo, 2 loaded cores) after the odometry it was planned from;
    # plan from the state predicted to then under the commands already sent, the obstacles
    # extrapolated to the same time. A lockstep sim waits for the command: none (the demo does).
    latency_compensation: auto    # auto (median measured latency) | fixed | none (before; lockstep)
    latency_compensation_s: 0.05  # [s] the latency of 'fixed'
    latency_window: 20            # latencies auto takes the median of (1 s at 20 Hz)
    max_prediction_s: 0.5         # [s] the longest prediction past the odometry stamp
    hold_average: true            # send the plan's mean force over the measured hold (a starved
                                  # planner's first force, often a full push, was held 3-4 steps)
    latency_speed_budget_m: 1.0   # [m] at most this travel on one obstacle view: speed <= 1 m /
                                  # its age (0.25 s old on starved cores -> 4 m/s); 0 = off
    # inline: solve in the control tick (a slow solve delays the tick: 100-400 ms on loaded
    # cores); async: the tick keeps its period and sends the present step of the newest plan
    # while a worker thread solves (ellipsoid_planner/async_solve.py; start-up only).
    solve_mode: inline            # inline | async
    async_drift_tolerance: 0.3    # [m] async: the newest plan is followed while within this
