"""
The tools of ellipsoid_nav: demo, replay, benchmarks, the in-process closed loop, the CLI.

The top layer (docs/design.md, "Layers"): it may import every layer below and none imports it.
"""
