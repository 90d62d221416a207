"""
The ROS side of the packaging: what `colcon build` installs is what `ros2 run` looks up.

Builds a copy of the package with colcon (colcon-core + colcon-ros + ament_package from PyPI)
into a temporary workspace, then checks the ament index marker, the installed package.xml,
the executables under lib/ellipsoid_nav/ and the shared config/launch files.
"""
from __future__ import annotations

import ast
import os
from pathlib import Path
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = ('sim_world_node', 'perception_node', 'planner_node', 'bag_recorder',
               'ellipsoid-nav')
SOURCE_PACKAGES = ('ellipsoid_perception', 'ellipsoid_planner', 'sim_world', 'ellipsoid_nav')
# Python import name -> the package.xml key that provides it on a Jazzy install.
IMPORT_TO_KEY = {
    'rclpy': 'rclpy', 'std_msgs': 'std_msgs', 'sensor_msgs': 'sensor_msgs',
    'geometry_msgs': 'geometry_msgs', 'nav_msgs': 'nav_msgs',
    'visualization_msgs': 'visualization_msgs', 'diagnostic_msgs': 'diagnostic_msgs',
    'rosgraph_msgs': 'rosgraph_msgs', 'rcl_interfaces': 'rcl_interfaces',
    'builtin_interfaces': 'builtin_interfaces', 'ament_index_python': 'ament_index_python',
    'launch': 'launch', 'launch_ros': 'launch_ros',
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'sklearn': 'python3-sklearn',
    'yaml': 'python3-yaml', 'matplotlib': 'python3-matplotlib', 'tqdm': 'python3-tqdm',
    'cvxpy': 'python3-cvxpy-pip', 'clarabel': 'python3-clarabel-pip',
    'casadi': 'python3-casadi-pip', 'filterpy': 'python3-filterpy-pip',
    'mcap': 'python3-mcap-pip',
}


def _package_xml_keys() -> set[str]:
    tree = ET.parse(ROOT / 'package.xml')
    return {element.text.strip() for tag in ('exec_depend', 'depend')
            for element in tree.getroot().iter(tag)}


def _top_level_imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split('.')[0])
    return names


def test_package_xml_is_format_3_and_declares_every_runtime_import():
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.attrib['format'] == '3'
    assert root.findtext('name') == 'ellipsoid_nav'
    assert root.find('export/build_type').text == 'ament_python'
    keys = _package_xml_keys()
    imported = set()
    for package in SOURCE_PACKAGES:
        for source in (ROOT / package).rglob('*.py'):
            imported |= _top_level_imports(source)
    for launch_file in (ROOT / 'launch').glob('*.launch.py'):
        imported |= _top_level_imports(launch_file)
    missing = sorted(IMPORT_TO_KEY[name] for name in imported
                     if name in IMPORT_TO_KEY and IMPORT_TO_KEY[name] not in keys)
    assert not missing, f'package.xml lacks exec_depend for: {missing}'


def test_setup_cfg_installs_scripts_where_ros2_run_looks():
    text = (ROOT / 'setup.cfg').read_text()
    assert 'script_dir=$base/lib/ellipsoid_nav' in text
    assert 'install_scripts=$base/lib/ellipsoid_nav' in text


def _copy_package(destination: Path) -> None:
    ignore = shutil.ignore_patterns('.venv', '.git', 'build', 'install', 'log', '__pycache__',
                                    '*.egg-info', '.pytest_cache', '.hypothesis', 'bags', 'docs')
    shutil.copytree(ROOT, destination, ignore=ignore)


def test_colcon_build_produces_the_layout_ros2_run_uses(tmp_path):
    colcon = Path(sys.executable).parent / 'colcon'
    if not colcon.exists():
        pytest.fail('colcon is not installed in the test environment (requirements-test.txt)')
    _copy_package(tmp_path / 'src' / 'ellipsoid_nav')
    env = dict(os.environ, COLCON_HOME=str(tmp_path / '.colcon'))
    result = subprocess.run(
        [str(colcon), 'build', '--base-paths', 'src'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    prefix = tmp_path / 'install' / 'ellipsoid_nav'
    assert (prefix / 'share/ament_index/resource_index/packages/ellipsoid_nav').is_file()
    assert (prefix / 'share/ellipsoid_nav/package.xml').is_file()
    for name in EXECUTABLES:
        executable = prefix / 'lib' / 'ellipsoid_nav' / name
        assert executable.is_file(), f'{executable} missing'
        assert os.access(executable, os.X_OK)
    for config in (ROOT / 'config').glob('*.yaml'):
        assert (prefix / 'share/ellipsoid_nav/config' / config.name).is_file()
    for scenario in (ROOT / 'config/scenarios').glob('*.yaml'):
        assert (prefix / 'share/ellipsoid_nav/config/scenarios' / scenario.name).is_file()
    for launch_file in (ROOT / 'launch').glob('*.launch.py'):
        assert (prefix / 'share/ellipsoid_nav/launch' / launch_file.name).is_file()
    # The ready views (issue 14): the launch file's rviz:=true and Foxglove users find them.
    for view in ('rviz/ellipsoid_nav.rviz', 'foxglove/ellipsoid_nav.json'):
        assert (prefix / 'share/ellipsoid_nav' / view).is_file(), f'{view} not installed'
