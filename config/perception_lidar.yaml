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
    # Range-adaptive segments first (ellipsoid_perception/segmentation.py): the VB-GMM and the
    # merges never cover two objects across a gap the beams show is empty (a person next to a
    # wall stays apart; without it the cloud-covariance prior above let 1.5-2.5 m ellipses take
    # the Neato's person together with nearby structure in ~1 frame of 10, and a person 0.25 m
    # before a wall at 4 m shares a 2.3 m ellipse with it: test/test_segmentation.py). ON: with
    # it (bench tracking --config, one run, off -> on) the Neato person keeps one id for the
    # whole bag on both paths (92 -> 100 % cloud, 48 -> 100 % scan; IDF1 0.91 / 0.48 -> 0.96 /
    # 0.97), and the lidar closed loop reaches 45 / 45 (random seed 1010 no longer collides:
    # no cluster bridges the gap it drove through). Its cost, in sim: a rotating or non-convex
    # obstacle breaks into pieces (its arms hide each other, the view changes every frame),
    # each its own track: ids / part at 20 Hz maps 1.61 -> 1.96, random 1.51 -> 1.78 (docs/
    # design.md §9 has what was tried against the pieces). A far piece of 1-3 returns also
    # gave phantom velocities, hence tracker.registration_min_pairs and velocity_evidence_max_s
    # below.
    segmentation:
      enabled: true
      beam_spacing_deg: 0.0         # estimated per frame (1 deg on the Neato and the sim lidar)
      max_incidence_deg: 65.0       # gap = range x beam spacing x 2.4 (+ noise): 0.21 m at 4 m,
                                    # so a person 0.25 m before a wall at 4 m is apart
      grazing_incidence_deg: 85.0   # a wall seen edge-on up to 85 deg (11 beam spacings) stays
      spacing_growth: 1.5           # whole where both ends are that sparse (gaps grow x1.2/beam)
      range_noise_m: 0.01           # 1 cm range noise (the Neato's spec; the sim lidar's)
      min_gap_m: 0.0
      min_points_to_cluster: 6      # fewer returns: one ellipse, nothing for a mixture to split
      single_extent_m: 1.0          # a person, a chair, a post: one ellipse, not pieces that
                                    # change every frame and break its track
      part_gap_m: 0.4               # such pieces closer than a stride are one object (two legs)
      # Segments inside one tracked object's predicted ellipse grown by this [m] are one segment
      # (segmentation.py track_groups): a Neato person whose legs were a stride > 0.4 m apart
      # for a frame got a second id that took over (person under its main id 63 / 64 % ->
      # 100 / 100 %, cloud / scan; sim ids per part 2.56 -> 2.28 maps, 2.38 -> 2.06 random, at
      # 20 Hz, still above 1.44 / 1.12 with segmentation off). Below the 0.25 m a person keeps
      # from a wall, so a wall track never takes the person (test_segmentation.py).
      track_margin_m: 0.25
      # A 1-3 return piece inside no grown ellipse but within 2 x r2 + track_margin_m of a
      # compact track (r2 <= 1.5 m) is a piece of it, and every such tiny piece of a track's
      # group takes the cluster of the group's nearest point (segmentation.py _tip_owners,
      # attach_tips): the tip of a rotating cross's or L's hidden arm, seen alone 1.5 m from
      # the track's centre, started a track that later took the obstacle over (ids / part
      # on, before -> after, 20 Hz maps 2.28 -> 1.72, random 2.06 -> 1.84; 5 Hz 2.06 -> 2.11,
      # 1.75 -> 1.66; Neato person 100 / 100 % under one id either way). A person has more
      # returns; a wall track is not compact (test_segmentation.py).
      tip_max_points: 3
      # ... and a piece of no track within this [m] of a bigger segment joins it the same way
      # (far, sparse surfaces; before anything is tracked): random 20 Hz 1.84 -> 1.81, 5 Hz
      # 1.66 -> 1.62 ids / part, maps unchanged.
      tip_gap_m: 0.4
      # ... or, for a piece farther out, the gap a surface seen at grazing_incidence_deg
      # leaves at its range (range x beam spacing / cos 85 deg: 1.0 m at 5 m), if wider: the
      # last returns of a box side seen edge-on fall off one by one, 0.5-1.5 m apart, and
      # each started a track (segmentation.py stray_reach). A 0.4 m person has more than
      # 3 returns up to ~7.5 m. Measured (maps 1-5 + random 0-9, one process; ids / part
      # on -> on + this, 20 Hz maps 1.86 -> 1.82, random 1.86 -> 1.73; 5 Hz 1.96 -> 1.89,
      # 1.71 -> 1.51; switches / part / 100 frames 0.92 -> 1.00, 0.86 -> 0.88; 4.12 ->
      # 4.45, 2.79 -> 2.70; Neato person 100 / 100 % either way; docs/design.md §9).
      tip_gap_grazing: true
      # merges stay within a segment too (true measured: ids / part 20 Hz maps 1.72 -> 1.61,
      # random 1.81 -> 1.72, but then a merge may bridge the gap kept open before a wall)
      merge_across_segments: false
      # A segment of no track on the major axis of a thin track (a wall, a bar: r1 <= 0.2 m),
      # past the end of its predicted ellipse by at most max_gap_m, with no beam seeing through
      # the gap (a passing obstacle's shadow), is a piece of that track and joins its cluster
      # (ellipsoid_perception/track_continuation.py): a wall cut by a passer-by showed its far
      # piece outside the track's ellipse and away from its last points, a new id each time
      # (test/test_track_continuation.py). Measured with tracker.association.absorb_min_share
      # below (docs/design.md section 9, "Pieces joined").
      continuation:
        max_gap_m: 3.0
        max_track_speed_mps: 0.5    # only slow tracks: a turning bar's predicted line is off
                                    # (without: maps 5 Hz v RMSE 0.83 -> 1.04 m/s)
    mvee:
      tolerance: 0.05               # Table I Khachiyan tolerance
      # Khachiyan set by set in Python floats (ellipsoid_perception/khachiyan_sets.py): a laser
      # frame has ~5 clusters of ~9 hull points, where the lock-step's ~55 numpy calls per
      # iteration were the time and a cluster done early still rode along; the same iterates,
      # sums in another order (ellipses within ~4e-15). Khachiyan 1.0 -> 0.3 ms per frame;
      # bench tracking (5 maps + 12 random + the Neato bag, off beside on in one run): every
      # quality column the same; docs/design.md section 11.
      per_set: true
    refinement:
      merge_threshold: 0.6          # Table I r_ell_threshold
      # Free space of this frame's beams (sensor to 5 cm before each return) inside an
      # ellipse (ellipsoid_perception/free_space.py): a merge it reaches more than 0.3 m into
      # (vehicle radius + safety margin) is undone, a VB-GMM cluster it reaches more than 1 m
      # into is bisected. A laser sees surfaces, and Alg. 1's area tests take a mostly empty L
      # or corner ellipse for a filled obstacle: on lidar Map-5 merges joined two pluses into a
      # 5.7 m ellipse, then the whole scene with the robot inside, and the fast profile drove
      # through a plus; on random seed 1007 one cluster covered the scene and the vehicle.
      # Splits change from frame to frame and cost ids, hence the deeper 1 m (0.6 m: sim maps
      # 20 Hz ids / part 2.33 vs 1.72; docs/design.md §9).
      free_space_depth_m: 0.3
      free_space_split_depth_m: 1.0
      free_space_hit_margin_m: 0.05 # [m] before a return not counted free (noise, thickness)
    tracker:
      match_gate: 2.0
      max_missed_frames: 3
      shape_change_noise: 1.0       # [m^2/m^2] centre shift a refit's semi-axis change explains
      motion_source: points         # motion from the track's points, not the sliding centre
      registration_gate_m: 0.2      # [m] > beam spacing at ~5 m (1 deg: 0.09 m) + noise
      registration_min_inliers: 0.3
      # One or two returns pair with any return near them at full inlier share, and 3-4 of a
      # far sparse piece fit a large false rotation: no displacement evidence, the track
      # coasts (Neato /scan path with segmentation on: a far wall piece read 1.8 m/s p90
      # with 0 or 3, p90 0.23 m/s with 5; far-structure p90 0.20 -> 0.12 m/s).
      registration_min_pairs: 5
      # A frame without a registration measures nothing, so a velocity outlives its evidence:
      # a 2-return wall piece coasted at 0.27 m/s for 2 s on the Neato /scan path. [s]
      # bench tracking (map-2 map-5, 3 random, one run), bag scan static p90 / sim v RMSE
      # 20 Hz maps, random: off 0.17 / 1.09, 0.47; 1.0 s 0.03 / 1.09, 0.51; 0.5 s 0.00 /
      # 1.23, 0.58 (a fast obstacle's registration failing for 0.5 s loses its velocity).
      velocity_evidence_max_s: 1.0
      static_preference: 0.7
      overlap_min_share: 0.3
      # Along a straight surface the points leave the motion unobservable and the registration
      # pulls it to rest (right for a wall); a track already faster than this [m/s] is pulled
      # toward its prediction instead, so a moving bar keeps its motion along itself (same
      # frames as below: moving-part v RMSE at 5 Hz maps 1.61 -> 1.13, random 0.71 -> 0.67 m/s;
      # static p90 and the Neato bag unchanged; omega RMSE at 20 Hz maps 0.68 -> 0.87 rad/s).
      moving_prior_speed: 1.0
      # Velocity from displacements (issue 16): each frame's registration says how far the
      # track's last points moved, so after each update the position (re-set to the new
      # ellipse) is an exact anchor and the next registration reads as a velocity measurement
      # with registration_noise_m / dt noise (a frame without one measures nothing). Kept as a
      # position, consecutive displacements were taken as independent positions: the filter
      # soon trusted its first frames (a fast bar seen along itself reads as rest) and took a
      # second or more to follow (test/test_velocity_measurement.py). Along what the points
      # cannot show the registration's prior (rest) is no measurement for a track matched
      # fewer than rest_prior_min_age frames or faster than moving_prior_speed (there it is
      # its own prediction): unobserved_noise_m is added there. bench tracking (5 maps + 30
      # random seeds), old file beside this one in one run, old -> new: moving-part v RMSE
      # 20 Hz maps 1.49 -> 0.93, random 0.75 -> 0.74; 5 Hz maps 1.25 -> 1.20, random 0.61 ->
      # 0.66 m/s; omega maps 0.86 -> 0.42 rad/s; static "moving" maps 5 -> 3 %, random 6 %
      # either way; Neato cloud unchanged, scan person 6 -> 7 ids, static p90 0.11 -> 0.13
      # (docs/results_tracking_velocity.md, docs/design.md section 9).
      displacement_measurement: true
      registration_noise_m: 0.05    # [m] one registration's displacement error (0.02: real
                                    # bag static "moving" 3.2 -> 5.8 %, sim 20 Hz v no better)
      unobserved_noise_m: 1.0       # [m] i.e. not measured
      rest_prior_min_age: 3
      # The noise of each registration from its own fit (ellipsoid_perception/
      # registration_noise.py), not registration_noise_m in every direction: small across
      # what the points pin, registration_noise_m (+ unobserved_noise_m where the rest prior
      # is no evidence) along what they leave free, so a long-seen wall still rests while a
      # body whose foot or corner comes into view is believed within a few frames (the
      # isotropic 5 cm crept 0.25 m/s a frame from a rest read). The fit alone (floor 0.5 cm)
      # was overconfident at 5 Hz (maps v 0.86 -> 0.99 m/s), hence the velocity floor
      # min_velocity_noise_mps x dt. bench tracking (5 maps + 12 random + Neato bag, the
      # isotropic file beside this one in one run), isotropic -> fit: moving-part v RMSE maps
      # 20 Hz 0.97 -> 0.92, 5 Hz 1.04 -> 0.83, random 0.58 -> 0.54, 0.46 -> 0.42 m/s; static
      # "moving" 0 / 0 / 3 / 2 -> 0 / 0 / 2 / 2 %, Neato scan 2 -> 1 %, person 1 id either
      # way (docs/design.md section 9).
      registration_fit:
        model: fit
        min_velocity_noise_mps: 0.3 # [m/s] x dt added in every direction (0.1 / 0.2 / 0.3)
      # Motion model (ellipsoid_perception/rigid_model.py): constant velocity. rigid_body
      # (the tracked point of a turning body: its velocity turns with the body, its offset from
      # the turn centre in the state) follows the turning sim bodies the constant-velocity
      # filter trails (test/test_rigid_model.py), but over the whole bench it does not pay (bench
      # tracking, 5 maps + 30 random + the Neato bag, this file beside the same with
      # model: rigid_body, one run; docs/results_tracking_rigid.md), constant velocity ->
      # rigid body: moving-part v RMSE 20 Hz maps 0.92 -> 0.76, random 0.58 -> 0.65; 5 Hz
      # maps 0.83 -> 0.85, random 0.58 -> 0.59 m/s; 5 Hz switches / part / 100 fr maps 3.95
      # -> 3.62; Neato person v cloud 0.40 -> 0.42, scan 0.37 -> 0.38 m/s; static unchanged.
      # Its errors' bulk shrinks but their tail (coasting pieces, wrong turn rates of small
      # pieces) grows (docs/design.md section 9, "A rigid-body motion model").
      motion:
        model: constant_velocity
      # A laser loses an obstacle whenever another passes in front of it, and 3 missed frames
      # are 0.15 s at 20 Hz: each such occlusion was a new id (bench tracking frames, sim maps
      # 1-5 + random 0-9, before -> after: switches per part per 100 frames 1.20 -> 0.79 /
      # 1.12 -> 0.80 at 20 Hz, 3.42 -> 3.26 / 3.07 -> 2.65 at 5 Hz; Neato bag unchanged;
      # static p90 of random seeds 0-5 at 20 Hz 0.30 -> 0.33 m/s, 0.26 over seeds 0-9).
      max_coast_s: 1.0              # [s] an unseen track is kept this long (not 3 frames)
      reacquire_missed: 4           # ... and, matched again after > 3 frames unseen, starts
                                    # its velocity afresh (it may be on another obstacle now)
      # A measurement the assignment left over with half or more of its points on the carried
      # last points of a track matched this frame, in the same segment, is a piece the mixture
      # cut off that track's object (the far bar of a plus cut in two by the near one): its
      # points join the track's measurement, one covering ellipse no more than 0.5 m larger
      # in either semi-axis than the track's, instead of a new track
      # (ellipsoid_perception/absorption.py). With segmentation.continuation above, bench
      # tracking (5 maps + 30 random + Neato bag, the file before beside this one in one run),
      # before -> after, switches / part / 100 frames 20 Hz maps 1.04 -> 0.79, random 0.79 ->
      # 0.54; 5 Hz maps 3.95 -> 3.62, random 2.17 -> 1.41; ids / part 2.00 -> 1.79, 1.78 ->
      # 1.49, 1.96 -> 1.89, 1.53 -> 1.33; v RMSE 0.92 -> 0.76, 0.58 -> 0.60, 0.83 -> 0.85, 0.58
      # -> 0.56 m/s; coverage 100 %, static p90 within 0.01 m/s; Neato person 1 id, 100 %, both
      # paths (docs/results_tracking_pieces.md, docs/design.md section 9).
      association:
        absorb_min_share: 0.5
        absorb_max_growth_m: 0.5
      # The other tracker.association rules (fit_weight, static_coast_s)
      # stay off: with both on (bench tracking, 5 maps + 30 random, one run) switches per part
      # per 100 frames random 0.96 -> 0.95 / 2.76 -> 2.71 (20 / 5 Hz), maps unchanged; most
      # switches are new pieces of an object the segmentation cut (docs/design.md section 9).
      # Its re-identification (reacquire_speed_mps 1.5, reacquire_max_extra 0.6,
      # reacquire_max_unseen_s 0.6, reacquire_velocity zero: a left-over track unseen 0.2-0.6 s
      # takes a left-over measurement within a gate grown by 1.5 m/s x that time, at most 0.6)
      # stays off too: bench tracking (5 maps + 12 random + the bag, one run) switches per
      # part per 100 frames 5 Hz maps 3.95 -> 3.46, random 1.98 -> 1.90, 20 Hz unchanged, the
      # Neato person 100 % either way, but the 5 Hz random v RMSE 0.46 -> 0.48 m/s (docs/
      # design.md section 9).
    # Static/dynamic evidence from the beams (ellipsoid_perception/occupancy.py): a log-odds
    # grid in the fixed frame carved along each beam; a track on cells occupied without a
    # break for static_after_s (2 s, longer than a person's pause) is static: velocity 0
    # with a small covariance and the /ellipses column static = 1. Needs the sensor origin
    # (a scan's frame pose; for a cloud already in fixed_frame the base_frame pose).
    evidence:
      enabled: true
    # --- node only ---
    use_scan: true                # a LaserScan on scan_topic (converted in its own frame)
    scan_time_offset_s: 0.0       # [s] added to LaserScan stamps: when the scan was taken. A
                                  # driver that stamps at arrival is late: the Neato /scan needs
                                  # -0.2 (measured on the bag, docs/design.md §5)
    use_points: false
    # Frames (README "Frames"): clouds not in fixed_frame are placed with tf2 where tf2_ros is
    # importable (frame_source auto), else with odometry plus static sensor poses; any other
    # frame is rejected as unknown_frame. A laser 0.1 m ahead of base_link, without tf2:
    #   sensor_frames: [laser]
    #   sensor_poses: [0.1, 0.0, 0.0]     # x [m], y [m], yaw [rad] in base_frame
    base_frame: base_link
    frame_source: auto
