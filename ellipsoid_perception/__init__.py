"""
Obstacle identification as ellipses and their motion (Kaymaz & Ure, ICRA 2023, §IV).

ROS-free core, one job per module:

- ``config``: every perception parameter (Table I plus ours), ``reference()``;
- ``geometry``: the three ellipse forms, the OBB of two ellipses;
- ``clustering``: the clusterer the config names, ``make_clusterer(config)``;
  ``clusterer_base``: what every clusterer shares; ``vbgmm``: the VB-GMM updates;
  ``vbgmm_init``: its cold start; ``vbgmm_restarts``: warm, cold and background restarts;
  ``vbgmm_sklearn``: the scikit-learn reference backend; ``baselines``: the paper's six
  baseline clusterers;
- ``hull``: convex-hull vertices; ``khachiyan``: the plain and the batched Khachiyan loop;
  ``mvee``: one covering ellipse per cluster;
- ``refinement``: Alg. 1 with the union SDP;
- ``tracking``: matching and the Kalman filter; ``registration``: a track's motion from its
  points (a laser); ``classic_tracker``: the classic reference tracker of ``bench tracking``;
- ``pipeline``: the one entry point, points in, tracks out;
- ``poses``: planar poses by time; ``frontend``: the per-frame front end shared by the node,
  replay and the closed loop;
- ``prediction``: the points filling the tracks' predicted ellipses (the Nav2 costmap input).

The ROS shell is ``ellipsoid_nav.perception_node``.
"""
