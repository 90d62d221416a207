# perception_node parameters (ros2 run ellipsoid_nav perception_node --ros-args --params-file
# config/perception.yaml). The same file loads without ROS:
#   PerceptionConfig.from_yaml('config/perception.yaml')
# Values not listed keep the defaults of ellipsoid_perception/config.py (each has a description).
# Table I of the paper: n_ell_max 30, Khachiyan tolerance 0.05, merge threshold 0.6.
#
# The node's own settings (topics, frames, inputs) are PerceptionNodeConfig in the same module;
# they share this section (PerceptionConfig.from_yaml skips them, typos still raise).
perception_node:
  ros__parameters:
    clustering:
      # ours: vbgmm; baselines: spectral, dbscan, affinity, kmeans, meanshift, hierarchical
      method: vbgmm
      vbgmm_backend: fast
      n_components_max: 30          # Table I n_ell_max
      # VB-GMM priors/init (the paper gives none; sklearn's defaults give Map-4 3, Map-5 8):
      covariance_prior_scale: 0.02  # [m^2] Wishart prior; 0 = cloud covariance (sklearn)
      mean_precision_prior: 0.03    # sklearn default 1 inflates components far from the centre
      init_by_object: true          # coarse fit -> k-means pieces per object -> real fit
      object_mean_precision_prior: 1.0
      random_state: 0
      cold_restart_every: 30        # warm frames between cold VB-GMM restarts
      restart_point_iterations: 36000  # a frame's budget of the background restart; 0 = at once
      tol_per_point: 2.0e-6         # [nats/point] convergence; 0 = absolute tol (sklearn)
      n_clusters: 6                 # baselines that need a cluster count
      dbscan_eps: 0.5               # [m]
      dbscan_min_samples: 3
    mvee:
      tolerance: 0.05               # Table I Khachiyan tolerance
      max_iter: 1000
    refinement:
      enabled: true
      merge_threshold: 0.6          # Table I r_ell_threshold
      solver: clarabel
      union_fill_threshold: 0.58    # ours: undo merges whose union its parts fill < 0.58
      reuse_unions: true            # congruent pair of the last frame: move its union, no SDP
    tracker:
      match_gate: 2.0
      max_missed_frames: 3
      shape_change_noise: 1.0       # [m^2/m^2] centre shift a refit's semi-axis change explains
    max_points: 20000               # cloud cap; larger clouds are stride-downsampled
    # --- node only (ellipsoid_perception.config.PerceptionNodeConfig) ---
    points_topic: /obstacles/points
    scan_topic: /scan
    odom_topic: /odom
    ellipses_topic: /ellipses
    markers_topic: /ellipses/markers
    fixed_frame: odom
    use_points: true
    use_scan: false               # true: also take sensor_msgs/LaserScan on scan_topic
    odom_buffer_length: 200
    odom_max_dt: 0.5              # [s] largest cloud-odometry stamp gap accepted
    diagnostics_period: 1.0       # [s]
    executor_threads: 1           # 1 = SingleThreadedExecutor (rclpy#1223); > 1 multi-threaded
    input_queue_depth: 1          # clouds queued while a frame runs: 1 = newest only (5 answered ~5
                                  # frames late in a loaded free run); lockstep never queues
    # Frames (README "Frames"): clouds not in fixed_frame are placed with tf2 where tf2_ros is
    # importable (frame_source auto), else with odometry plus static sensor poses; any other
    # frame is rejected as unknown_frame. A laser 0.1 m ahead of base_link, without tf2:
    #   sensor_frames: [laser]
    #   sensor_poses: [0.1, 0.0, 0.0]     # x [m], y [m], yaw [rad] in base_frame
    base_frame: base_link
    frame_source: auto
