"""
The common floor of ellipsoid_nav: value types and config I/O every layer may import.

It imports nothing of the project: ``track`` (the ``Track`` row that perception outputs and
the planner predicts), ``config_io`` (dataclass configs <-> YAML / ROS parameter files).
"""
