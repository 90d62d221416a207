# Map-4 (paper Fig. "Map-4", Table II): 908 points, static walls above and below and one
# plus-shape between them turning at pi/2 rad/s CCW about its centre -> 4 ellipses
# (2 walls + 2 bars).
# Fixed choices as in map-1.yaml: vehicle disc radius 0.2 m, 1 kg, |F| <= 20 N, |v| <= 20 m/s
# per axis; physics 200 Hz, sensor 20 Hz; planner dt 0.05 s, N = 20. Points over the AREA.
# Corridor: wall inner faces at y = +-3.0 (walls 13 x 0.4 m centred at y = +-3.2, x in
# [-6.5, 6.5]); the plus (bars 2.4 x 0.2 m, thin enough for Alg. 1, see map-2.yaml) sits at the
# origin on the start-goal line, so the goal is reached only by passing it. Gap between a bar
# tip and a wall: 1.8 m when the plus is upright, 1.85 m at 45 deg (vehicle diameter 0.4 m). Going round the walls instead is > 20 m. Start-goal 9 m (paper:
# 1.32 s).
name: map-4
description: corridor of two static walls with a rotating plus-shape in the middle
start: [-4.5, 0.0]
goal: [4.5, 0.0]
time_limit_s: 10.0
goal_tolerance_m: 0.3
vehicle_radius_m: 0.2
expected_ellipses: 4
optimal_clusters: 4
bounds: [-7.0, -4.0, 7.0, 4.0]
obstacles:
  - {id: 1, kind: box, params: {length: 13.0, width: 0.4}, pose: [0.0, 3.2, 0.0], n_points: 350}
  - {id: 2, kind: box, params: {length: 13.0, width: 0.4}, pose: [0.0, -3.2, 0.0], n_points: 350}
  - {id: 3, kind: plus, params: {length: 2.4, width: 0.2}, pose: [0.0, 0.0, 0.0], omega: pi/2,
     n_points: 208}
