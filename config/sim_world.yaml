# sim_world_node parameters (sim_world/config.py SimConfig documents every one).
# Team-wide fixed choices (DESIGN §7; the paper gives no dt, radius or map coordinates):
#   physics 200 Hz, exact zero-order-hold integration of the point mass (m = 1 kg,
#   |F| <= 20 N and |v| <= 20 m/s per axis, Table I); sensor/perception 20 Hz (= the planner's
#   dt 0.05 s, horizon 20 -> 1 s look-ahead); vehicle disc radius 0.2 m (in each scenario file);
#   frames odom (fixed) -> base_link (vehicle, no heading: the point mass does not turn).
# Map points are sampled over each obstacle's area (see config/scenarios/*.yaml).
sim_world_node:
  ros__parameters:
    scenario: map-5                 # map-1 .. map-5 or a path to a scenario YAML
    physics_rate_hz: 200.0
    sensor_rate_hz: 20.0
    sensing_mode: map               # map: every point each frame (the paper) | lidar
    point_noise_std_m: 0.0
    dropout_prob: 0.0
    lidar:
      beams: 360
      fov_rad: 6.283185307179586
      max_range_m: 10.0
      min_range_m: 0.05
      range_noise_std_m: 0.0
    seed: 0
    mass_kg: 1.0
    max_force_n: 20.0
    max_speed_mps: 20.0
    base_type: holonomic            # holonomic: point mass on /cmd_force | unicycle: /cmd_vel
    unicycle_max_speed_mps: 3.0     # [m/s] |v| (reverse allowed)
    unicycle_max_yaw_rate_rps: 6.0  # [rad/s] |omega|
    unicycle_max_accel_mps2: 10.0   # [m/s^2] |dv/dt|
    unicycle_max_yaw_accel_rps2: 40.0  # [rad/s^2] |domega/dt|
    command_timeout_s: 0.5          # sim seconds without /cmd_force -> command_timeout_action
    command_timeout_action: brake   # brake: stop with <= max_force_n per axis | coast: zero force
    command_limit_n: 1000.0         # |component| beyond this -> rejected (in-range saturates)
    real_time_factor: 1.0
    publish_clock: false
    wait_for_subscribers: true      # hold t = 0 until perception and planner are connected
    wait_timeout_s: 0.0
    ready_topic: /ellipses          # ... and until perception answered the t = 0 frame
    lockstep: false                 # true: step only when perception + planner answered the frame
    lockstep_timeout_s: 2.0         # ... or after this much wall time (warned, counted) [s]
    lockstep_max_lag_s: 0.25        # [s] behind the real-time schedule that is still made up
    command_timing: frame           # free run: frame = a command acts over the whole frame it
                                    # arrives in; arrival = from its arrival, as a real base
    start_delay_s: 0.5
    stop_on_outcome: true
    exit_on_outcome: false
    exit_linger_s: 1.0
    ground_truth_every: 1
    fixed_frame: odom
    vehicle_frame: base_link
