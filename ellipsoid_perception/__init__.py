"""
Obstacle identification as ellipses and their motion (Kaymaz & Ure, ICRA 2023, §IV).

ROS-free core: ``geometry`` (the three ellipse forms), ``clustering`` (VB-GMM and baselines),
``mvee`` (Khachiyan), ``refinement`` (Alg. 1 with the union SDP), ``tracking`` (matching and
Kalman filter), ``pipeline`` (the one entry point). The ROS shell is
``ellipsoid_nav.perception_node``.
"""
