"""Shared ROS-side library of ellipsoid_nav: message adapters, bags, CLI and tools.

The algorithm packages (``ellipsoid_perception``, ``ellipsoid_planner``, ``sim_world``) stay
free of rclpy; this package holds what talks to ROS and what ties the parts together.
"""
