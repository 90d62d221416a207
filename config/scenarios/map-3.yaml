# Map-3 (paper Fig. "Map-3", Table II): 248 points, two L-shaped obstacles between the start
# (left) and the goal (right), both moving with v = (-5, 0) m/s (towards the vehicle), no
# rotation -> 4 ellipses (one per leg).
# Fixed choices as in map-1.yaml: vehicle disc radius 0.2 m, 1 kg, |F| <= 20 N, |v| <= 20 m/s
# per axis; physics 200 Hz, sensor 20 Hz; planner dt 0.05 s, N = 20. Points over the AREA.
# L reference point = its outer corner. L 1 (corner (-0.5, -0.3), legs +x 1.2 m and +y 1.6 m)
# blocks y in [-0.3, 1.3]; L 2 (corner (3.5, 0.3), turned -90 deg: legs down 1.6 m and right
# 1.2 m) blocks y in [-1.3, 0.3]; both cross the straight start-goal line, so the vehicle weaves
# (below L 1, above L 2) while they come at it. Start-goal 10.5 m (paper: 1.24 s).
# L 2 sits 4 m behind L 1: with 2.5 m the weave needs ~1.9 m sideways in 0.5 s, more than
# 20 N allows (measured: the MPC then runs at full slack and collides).
name: map-3
description: two L-shapes moving left at 5 m/s between start and goal
start: [-5.0, 0.0]
goal: [5.5, 0.0]
time_limit_s: 10.0
goal_tolerance_m: 0.3
vehicle_radius_m: 0.2
expected_ellipses: 4
optimal_clusters: 4
bounds: [-7.0, -3.5, 7.0, 3.5]
obstacles:
  - {id: 1, kind: l_shape, params: {leg_x: 1.2, leg_y: 1.6, width: 0.4}, pose: [-0.5, -0.3, 0.0],
     velocity: [-5.0, 0.0], n_points: 124}
  - {id: 2, kind: l_shape, params: {leg_x: 1.6, leg_y: 1.2, width: 0.4},
     pose: [3.5, 0.3, -pi/2], velocity: [-5.0, 0.0], n_points: 124}
