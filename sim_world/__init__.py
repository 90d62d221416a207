"""A simulated 2D world: the paper's five maps, a random scenario generator, point-mass vehicle.

ROS-free core (scenarios, rigid polygon obstacles, map/lidar sensing, vehicle, episode outcome);
``node.py`` is the ROS shell.
"""
