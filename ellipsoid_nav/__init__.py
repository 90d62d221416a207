"""
The ROS layer of ellipsoid_nav: message adapters, QoS, parameters, the four nodes, bags.

Layers look only down (docs/design.md, "Layers"): ``ellipsoid_common`` (the floor) <- the
ROS-free cores (``ellipsoid_perception``, ``ellipsoid_planner``, ``sim_world``) <- this package
<- ``ellipsoid_tools`` (demo, replay, benchmarks, the ``ellipsoid-nav`` CLI). Nothing here
imports a tool.
"""
