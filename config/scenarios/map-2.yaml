# Map-2 (paper Fig. "Map-2" and the motion-error figure): 214 points, one plus-shape (two
# crossing bars 2.4 x 0.2 m: Alg. 1 merges over-segmented arm pieces correctly only for
# width/length < ~0.095; 2.0 x 0.4 bars became one ellipse) moving with v = (5, 2) m/s and turning at pi/2 rad/s CCW about its
# crossing -> 2 ellipses. Built to test motion estimation; the paper gives no planning time.
# Fixed choices as in map-1.yaml: vehicle disc radius 0.2 m, 1 kg, |F| <= 20 N, |v| <= 20 m/s
# per axis; physics 200 Hz, sensor 20 Hz; planner dt 0.05 s, N = 20. Points over the AREA.
# The plus starts at (-5, -2) and crosses the origin at t = 1 s; the vehicle drives from
# (0, -5) to (0, 5) across its path (10 m).
# optimal_clusters: the paper gives none for Map-2; 2 (one per bar) is the truth.
name: map-2
description: one plus-shape translating and rotating (motion estimation)
start: [0.0, -5.0]
goal: [0.0, 5.0]
time_limit_s: 10.0
goal_tolerance_m: 0.3
vehicle_radius_m: 0.2
expected_ellipses: 2
optimal_clusters: 2
bounds: [-7.0, -6.0, 7.0, 6.0]
obstacles:
  - {id: 1, kind: plus, params: {length: 2.4, width: 0.2}, pose: [-5.0, -2.0, 0.0],
     velocity: [5.0, 2.0], omega: pi/2, n_points: 214}
