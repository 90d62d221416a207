# perception_node parameters for a real 2D laser (LaserScan or a projected scan cloud).
#   ros2 run ellipsoid_nav perception_node --ros-args --params-file config/perception_lidar.yaml
#   ellipsoid-nav replay BAG --config config/perception_lidar.yaml
# A laser sees obstacle SURFACES (thin, partial, growing as the robot moves), not the filled
# shapes of the paper's maps that config/perception.yaml is tuned for. On those the map-tuned
# VB-GMM priors and the per-object over-segmentation split walls into pieces whose visible
# extent changes frame to frame, which reads as wall motion (measured on
# ../shared/realdata/neato_person_follower: mean wall speed up to 0.41 m/s vs <= 0.09 m/s
# here). So this file goes back to scikit-learn's default priors and k-means init.
# Even so the visible part of a wall slides with the robot, and its ellipse centre with it, so
# the tracker measures motion from each track's POINTS (tracker.motion_source: points,
# ellipsoid_perception/registration.py) and matches by point overlap: static structure speed
# p90 went from 0.2-6.8 m/s to <= 0.06 m/s in sim lidar (maps 1, 4, 5; 20 and 5 Hz) and to
# 0.11 / 0.16 m/s on the Neato cloud / scan paths; the same file for all of them
# (docs/design.md §9 has the numbers and what is not solved).
# Everything else (Table I values) is as in config/perception.yaml.
perception_node:
  ros__parameters:
    clustering:
      method: vbgmm
      vbgmm_backend: fast
      n_components_max: 30          # Table I n_ell_max
      covariance_prior_scale: 0.0   # 0 = the cloud covariance (scikit-learn's default)
      mean_precision_prior: 1.0     # scikit-learn's default
      init_by_object: false         # plain k-means initialisation (scikit-learn's default)
      cold_restart_every: 10        # a laser's point set changes: restart more often
      restart_point_iterations: 0   # ... and at once, not in the background
    mvee:
      tolerance: 0.05               # Table I Khachiyan tolerance
    refinement:
      merge_threshold: 0.6          # Table I r_ell_threshold
    tracker:
      match_gate: 2.0
      max_missed_frames: 3
      shape_change_noise: 1.0       # [m^2/m^2] centre shift a refit's semi-axis change explains
      motion_source: points         # motion from the track's points, not the sliding centre
      registration_gate_m: 0.2      # [m] > beam spacing at ~5 m (1 deg: 0.09 m) + noise
      registration_min_inliers: 0.3
      static_preference: 0.7
      overlap_min_share: 0.3
    # Static/dynamic evidence from the beams (ellipsoid_perception/occupancy.py): a log-odds
    # grid in the fixed frame carved along each beam; a track on cells occupied without a
    # break for static_after_s (2 s, longer than a person's pause) is static: velocity 0
    # with a small covariance and the /ellipses column static = 1. Needs the sensor origin
    # (a scan's frame pose; for a cloud already in fixed_frame the base_frame pose).
    evidence:
      enabled: true
    # --- node only ---
    use_scan: true                # a LaserScan on scan_topic (converted in its own frame)
    use_points: false
    # Frames (README "Frames"): clouds not in fixed_frame are placed with tf2 where tf2_ros is
    # importable (frame_source auto), else with odometry plus static sensor poses; any other
    # frame is rejected as unknown_frame. A laser 0.1 m ahead of base_link, without tf2:
    #   sensor_frames: [laser]
    #   sensor_poses: [0.1, 0.0, 0.0]     # x [m], y [m], yaw [rad] in base_frame
    base_frame: base_link
    frame_source: auto
