# Copyright 2026 ellipsoid_nav maintainers. Apache-2.0.
"""Docstring style (pep257) over the package and its tests, as ament_pep257 (ros2/examples)."""
from pathlib import Path

from ament_pep257.main import main
import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ['ellipsoid_common', 'ellipsoid_perception', 'ellipsoid_planner', 'sim_world',
           'ellipsoid_nav', 'ellipsoid_tools', 'launch', 'test']


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=[str(ROOT / name) for name in SOURCES])
    assert rc == 0, 'Found code style errors / warnings'
