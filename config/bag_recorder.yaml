# bag_recorder: records the demo's topics into a rosbag2 MCAP bag (DESIGN §6).
#   ros2 run ellipsoid_nav bag_recorder --ros-args --params-file config/bag_recorder.yaml \
#       -p bag_path:=bags/my_run
bag_recorder:
  ros__parameters:
    # Output bag directory (must not exist or be empty); '' = rosbag2_YYYY_MM_DD-HH_MM_SS here.
    bag_path: ''
    # Each topic is subscribed (raw, QoS adapted to its publishers) once a publisher appears.
    topics:
      - /obstacles/points
      - /scan
      - /odom
      - /ellipses
      - /ellipses/markers
      - /goal_pose
      - /cmd_force
      - /cmd_vel
      - /planner/path
      - /sim/ground_truth
      - /sim/obstacle_states
      - /sim/outcome
      - /clock
      - /diagnostics
    flush_period_s: 1.0        # [s] a killed recorder loses at most this much
    discovery_period_s: 0.5    # [s] how often to look for wanted topics
    write_period_s: 0.05       # [s] how often queued messages go into the bag
    queue_depth: 100           # [messages] keep-last depth of each recording subscription
    chunk_size_bytes: 262144   # [bytes] MCAP chunk size before zstd compression
    log_time_source: system    # 'system' (wall clock, like rosbag2) or 'node' (sim time if use_sim_time)
