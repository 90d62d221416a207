# Map-1 (paper Fig. "Map-1", Table II): 520 points, six static obstacles -> 6 ellipses.
#
# Team-wide fixed choices (DESIGN §7; the paper gives none of them):
#   vehicle: point mass 1 kg, disc radius 0.2 m, |F| <= 20 N and |v| <= 20 m/s per axis;
#   physics 200 Hz (exact zero-order-hold integration), sensor/perception 20 Hz;
#   planner dt = 0.05 s, horizon N = 20 (1 s look-ahead).
# Points: sampled over each shape's AREA (Halton, deterministic), so a cluster of points fills its
# obstacle and one ellipse per convex shape is the natural fit. Units m, s, rad.
# Layout: start bottom-left, goal top-right (8.6 m apart; the paper reaches it in 0.96 s); the
# straight line passes through obstacles 4 and 6, so the vehicle has to steer; every gap between
# neighbouring obstacles is >= 0.9 m (vehicle diameter 0.4 m).
name: map-1
description: six static convex obstacles (boxes, bars, a hexagon, a triangle)
start: [-3.5, -2.5]
goal: [3.5, 2.5]
time_limit_s: 10.0
goal_tolerance_m: 0.3
vehicle_radius_m: 0.2
expected_ellipses: 6
optimal_clusters: 6
bounds: [-4.5, -3.5, 4.5, 3.5]
obstacles:
  - {id: 1, kind: box, params: {length: 1.2, width: 0.8}, pose: [-2.0, -0.4, 0.3], n_points: 87}
  - {id: 2, kind: box, params: {length: 2.0, width: 0.4}, pose: [-1.6, 2.0, -0.5], n_points: 87}
  - {id: 3, kind: box, params: {length: 1.0, width: 1.0}, pose: [0.3, -1.7, pi/4], n_points: 87}
  - {id: 4, kind: regular, params: {sides: 6, radius: 0.6}, pose: [0.4, 0.5, 0.0], n_points: 87}
  - {id: 5, kind: box, params: {length: 1.8, width: 0.4}, pose: [2.5, -0.7, 1.2], n_points: 86}
  - {id: 6, kind: regular, params: {sides: 3, radius: 0.7}, pose: [2.0, 1.8, 0.2], n_points: 86}
