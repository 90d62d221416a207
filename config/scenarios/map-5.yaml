# Map-5 (paper Fig. "Map-5", Table II): 2418 points, four static walls enclosing four
# plus-shapes that each turn at pi/2 rad/s CCW about their centre -> 12 ellipses
# (4 walls + 4 x 2 bars).
# Fixed choices as in map-1.yaml: vehicle disc radius 0.2 m, 1 kg, |F| <= 20 N, |v| <= 20 m/s
# per axis; physics 200 Hz, sensor 20 Hz; planner dt 0.05 s, N = 20. Points over the AREA.
# Room: inner x in [-12, 12], y in [-3, 3]; long walls 24.8 x 0.4 m, end walls 5.6 x 0.4 m
# (0.2 m short of the long walls, narrower than the vehicle, so the room is closed but each
# wall is its own cluster). Pluses (bars 2.4 x 0.2 m, thin enough for Alg. 1, see map-2.yaml)
# at x = -6, -2, 2, 6, alternately 0.75 m above and below the centre line, so the vehicle
# weaves past every one of them: the wide side of each plus leaves 2.55 m (upright) to the
# wall, the narrow side 1.05 / 1.10 m (upright / 45 deg). Start-goal 20 m (paper: 3.9 s).
name: map-5
description: closed room of four static walls with four rotating plus-shapes
start: [-10.0, 0.0]
goal: [10.0, 0.0]
time_limit_s: 20.0
goal_tolerance_m: 0.3
vehicle_radius_m: 0.2
expected_ellipses: 12
optimal_clusters: 12
bounds: [-13.0, -4.0, 13.0, 4.0]
obstacles:
  - {id: 1, kind: box, params: {length: 24.8, width: 0.4}, pose: [0.0, 3.2, 0.0], n_points: 650}
  - {id: 2, kind: box, params: {length: 24.8, width: 0.4}, pose: [0.0, -3.2, 0.0], n_points: 650}
  - {id: 3, kind: box, params: {length: 5.6, width: 0.4}, pose: [-12.2, 0.0, pi/2],
     n_points: 180}
  - {id: 4, kind: box, params: {length: 5.6, width: 0.4}, pose: [12.2, 0.0, pi/2],
     n_points: 180}
  - {id: 5, kind: plus, params: {length: 2.4, width: 0.2}, pose: [-6.0, 0.75, 0.0], omega: pi/2,
     n_points: 190}
  - {id: 6, kind: plus, params: {length: 2.4, width: 0.2}, pose: [-2.0, -0.75, 0.0], omega: pi/2,
     n_points: 190}
  - {id: 7, kind: plus, params: {length: 2.4, width: 0.2}, pose: [2.0, 0.75, 0.0], omega: pi/2,
     n_points: 189}
  - {id: 8, kind: plus, params: {length: 2.4, width: 0.2}, pose: [6.0, -0.75, 0.0], omega: pi/2,
     n_points: 189}
