"""
The common floor of ellipsoid_nav: value types and config I/O every layer may import.

It imports nothing of the project: ``track`` (the ``Track`` row that perception outputs and
the planner predicts), ``ellipse`` (the one ``Ellipse``, its axis convention and quadratic
form), ``sampling`` (the one strided subsample), ``config_io`` (dataclass configs <-> YAML /
ROS parameter files, and the rule check of every field).
"""
