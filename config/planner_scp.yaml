# planner_node parameters: the fast profile of config/planner.yaml with the quicker solver
# (issue 13, opt-in). Only five fields differ: solver scp (sequential convex programming, each
# step a structure-exploiting HPIPM QP), obstacle_slot_counts [3, 6] (smaller NLPs, every plan
# checked against the ellipses left out), plan_step_schedule 10 x 0.05 s + 5 x 0.1 s (horizon 15,
# still 1 s), scp_step_tol 0.01. Measured (docs/design.md section 9): replayed Map-5 solves
# median / p95 7.9 / 13.2 ms against IPOPT's 14.7 / 24.9 in the same run; `make demo MAP=map-5
# PLANNER=config/planner_scp.yaml` 0.99x real time (cycle median 47 ms, MPC 8.8-9.2 / 15.5 ms,
# 0 failed solves, 3.42 s, clearance 0.45 m) against the default's 0.87-0.89x (16-17 ms, 3 of
# 64 failed), alternating runs on a quiet machine. Not the default: its closed loops take other
# local minima (random seed 1003 4.71x the bang-bang bound against IPOPT's 2.29x; Maps 1 / 3 / 4
# / 5 1.14 / 1.10 / 1.12 / 1.71x); in lidar sensing 43 of 45 deterministic loops reached against
# IPOPT's 45 of 45 (`python -m ellipsoid_tools.solver_bench --no-replay --sensing lidar`).
planner_node:
  ros__parameters:
    # --- MPC model and horizon ---
    dt: 0.05                      # [s] MPC step = control period (ours; the paper gives none)
    horizon: 15                   # N: 10 steps of 0.05 s, then 5 of 0.1 s (1.0 s, as 20 x 0.05)
    plan_step_schedule: [0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05,
                         0.1, 0.1, 0.1, 0.1, 0.1]
                                  # [s] the N plan steps, each a whole number of dt ([] = N x dt);
                                  # e.g. [0.05]*10 + [0.1]*5 (horizon 15): the same 1 s in fewer
                                  # stages, commands still every dt; ~25-40 % off the Map-5
                                  # replay's solves, but the loops take other ways (Map-5 +13 %
                                  # with IPOPT, seeds 1003/1007 with scp): opt-in (design.md §9)
    mass: 1.0                     # [kg] (Table I)
    discretisation: exact         # 'exact' zero-order hold, or 'euler' as eq. (mpc) is written
    # --- costs ---
    q_diag: [10.0, 10.0, 0.0, 0.0]  # position only (Table I eye(4) also weighs velocity: crawls)
    p_diag: [0.01, 0.01]          # (Table I diag(.1, .1))
    position_cost: distance       # sqrt(e' Q e + eps^2): a bounded pull, time-to-go like
    distance_smoothing: 0.5       # [m] eps: quadratic near the goal
    terminal_weight: 1.0          # 1 = no separate terminal cost
    terminal_speed: 0.0           # [m/s] the plan ends at rest: speed never outruns the horizon
    slack_weight: 100.0           # Table I: S = eye(n_ell) (= 1); 1 lets plans cut ~0.5 m into
                                  # obstacles (python -m ellipsoid_tools.planner_bench), hence 100
    tie_break_weight: 0.01        # keep-right reward [1/m]: breaks dead-ahead symmetry
    slack_cost: linear            # S * sum(s) (exact penalty) or 'quadratic'
    psi: 0.15                     # relaxed-constraint sensitivity (Table I)
    allow_slack: true
    swept_collision: true         # the whole step between samples stays off the ellipses (a
                                  # 10 m/s plan cut 0.05 m between samples: seed 1012 collided)
    # --- bounds (Table I) ---
    u_max: 20.0                   # [N] per axis
    v_max: 20.0                   # [m/s] per axis
    # --- obstacles ---
    max_ellipses: 12              # NLP obstacle slots (Map-5 has 12 ellipses)
    obstacle_slot_counts: [3, 6]  # [3, 6]: smaller NLPs, a solve uses the smallest holding the
                                  # ellipses near its guess, checks the plan against all others
                                  # and re-solves with any it breaks (~20 % off the median Map-5
                                  # solve); opt-in: it changed loops (lidar Map-1; design.md §9)
    relevance_distance: 1.0       # [m] ellipses this close to the guess go in the NLP
    vehicle_radius: 0.2           # [m] (ours, DESIGN §7)
    safety_margin: 0.1            # [m] extra clearance (motion between MPC samples)
    enlargement: minkowski        # or 'additive' (alpha = r2 + r, beta = r1 + r, Brito 2019)
    max_extrapolation: 1.0        # [s]
    max_obstacle_range: 50.0      # [m]
    # --- global guide (ours; guide: false = the paper's MPC, which tracks the goal directly) ---
    guide: true                   # blocked straight line -> virtual goal along a grid path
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
    # A failed solve (CPU cap on a loaded machine, max_iter, infeasible) follows the rest of
    # the last plan: it was checked against the obstacles' predicted motion and ends at rest
    # (terminal_speed 0). The brake, straight along the velocity, is checked against nothing: at
    # 10 m/s bursts of 5 failed solves collided on random seeds (docs/design.md §10).
    failure_action: follow_last_plan  # or brake
    failure_drift_tolerance: 0.1  # [m] off the plan by more -> brake
    # --- IPOPT caps ---
    solver: scp                   # fatrop: opt-in, ~15 % faster median, worse tail; scp:
                                  # opt-in, sequential convex QPs (HPIPM): a few % off the
                                  # median and p95 of the Map-5 replay, its max halved; with
                                  # obstacle_slot_counts [3, 6] ~30 % off both; the loops take
                                  # other ways (Map-1 +25 %, 0.07 m clearance; design.md §9)
    # --- solver: scp (ellipsoid_planner/solver_scp.py; used only with solver: scp) ---
    scp_qpsol: hpipm              # Riccati interior point; qpoases / osqp were 5-10x slower
    scp_max_iter: 8               # QPs per solve; a capped plan is used only feasible, no slack
    scp_step_tol: 0.01            # converged: no variable moves more in a step [m, m/s, N];
                                  # 0.01: one QP fewer at the median (~6 % off the Map-5
                                  # replay), loops the same but seed 1007 0.045 -> 0.039 m
    scp_proximal_weight: 0.0001   # rho |step|^2: strictly convex QP (1e-2 took 10 QPs, 1e-4 4)
    scp_line_search: 6            # step halvings until the l1 merit decreases (0: full steps
                                  # bounced between the sides of a row, Map-1 replay)
    scp_unconverged_max_slack: 0.001  # largest slack a capped (unconverged) plan may have
    max_iter: 100
    max_cpu_time: 0.04            # [s]
    max_wall_time: 0.0            # [s] wall-clock cap, 0 = none: 0.045 failed 72 of 87 Map-5 solves
                                  # on loaded cores (free run, docs/design.md §5)
    tol: 0.0001
    acceptable_tol: 0.01
    warm_start: true
    warm_start_shift: zero_force  # the shifted plan ends with a zero-force step (meets the
                                  # dynamics; 'repeat' = before: its last step broke them)
    hessian_approximation: exact
    jit: false                    # true: the NLP compiled to C (IPOPT ~10 % faster, the same
                                  # plans, but ~20 s of gcc per NLP at start; design.md §9)
    jit_compiler: gcc             # no compiler or a failed compile = no jit, never an error
    # --- goal ---
    goal_tolerance: 0.15          # [m]
    goal_speed_tolerance: 0.3     # [m/s]
    path_lookahead: 2.0           # [m] carrot along a followed path (path_topic_in)
    # --- node only ---
    odom_topic: /odom
    ellipses_topic: /ellipses
    goal_topic: /goal_pose
    path_topic_in: /plan          # nav_msgs/Path (Nav2's planner); a path and a goal: newer wins
    cmd_force_topic: /cmd_force
    path_topic: /planner/path
    cmd_vel_topic: /cmd_vel
    publish_cmd_vel: false        # holonomic: also the next-step (vx, vy) on cmd_vel_topic
    base_type: holonomic          # or unicycle: (v, omega) on cmd_vel_topic, point l ahead planned
    unicycle_lookahead_m: 0.1     # [m] l; the MPC avoids obstacles with vehicle_radius + l
    unicycle_max_speed_mps: 3.0   # [m/s] |v| of the commands (the base's limit)
    unicycle_max_yaw_rate_rps: 6.0  # [rad/s] |omega| of the commands (the base's limit)
    frame_id: odom                # odometry and goals in another frame are rejected
    base_frame: base_link         # expected odometry child_frame_id
    control_rate_hz: 20.0         # [Hz]
    odom_timeout: 0.5             # [s]
    ellipses_timeout: 0.3         # [s] older /ellipses -> brake until fresh ones arrive
    path_timeout: 30.0            # [s] older path -> brake (0 = never stale)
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
