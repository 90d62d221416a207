"""
MPC on the paper's point mass with soft avoidance of moving, rotating ellipses (§V).

ROS-free core in ``mpc`` (CasADi + IPOPT, built once, warm-started) and ``supervisor`` (the
safety rules); ROS shell: ``ellipsoid_nav.planner_node``.
"""
