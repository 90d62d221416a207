# Copyright 2026 ellipsoid_nav maintainers. Apache-2.0.
"""flake8 over the package and its tests, configured exactly as ament_flake8 (ros2/examples)."""
from pathlib import Path

from ament_flake8.main import main_with_errors
import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ['ellipsoid_common', 'ellipsoid_perception', 'ellipsoid_planner', 'sim_world',
           'ellipsoid_nav', 'ellipsoid_tools', 'launch', 'test', 'setup.py']


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=[str(ROOT / name) for name in SOURCES])
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
