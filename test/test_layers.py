"""
The layers look only down (docs/design.md §1), function-level imports included.

``ellipsoid_common`` (the floor) <- the ROS-free cores (``ellipsoid_perception``,
``ellipsoid_planner``, ``sim_world``) <- the ROS layer ``ellipsoid_nav`` <- ``ellipsoid_tools``.
A core imports the floor and itself only: no rclpy, no ROS message package, no other core, no
tool. Every ``import`` statement counts, wherever it stands, so a function-level import cannot
hide an upward arrow or a cycle.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYER = {'ellipsoid_common': 0, 'ellipsoid_perception': 1, 'ellipsoid_planner': 1,
         'sim_world': 1, 'ellipsoid_nav': 2, 'ellipsoid_tools': 3}
ROS_PACKAGES = ('rclpy', 'builtin_interfaces', 'std_msgs', 'sensor_msgs', 'nav_msgs',
                'geometry_msgs', 'visualization_msgs', 'diagnostic_msgs', 'rosgraph_msgs',
                'tf2_ros', 'tf2_msgs')


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for package in LAYER for p in (ROOT / package).rglob('*.py')}


def _imports(path: Path, name: str) -> set[str]:
    """Return every module named by an import statement anywhere in the file."""
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                parent = package.split('.')[:len(package.split('.')) - node.level + 1]
                base = '.'.join(parent + ([base] if base else []))
            found.add(base)
            found.update(f'{base}.{alias.name}' for alias in node.names)
    return found


MODULES = _modules()
IMPORTS = {name: _imports(path, name) for name, path in MODULES.items()}


def _project_targets(name: str) -> set[str]:
    """Return the project modules ``name`` imports (longest known prefix of each import)."""
    targets = set()
    for target in IMPORTS[name]:
        while target and target not in MODULES:
            target = target.rpartition('.')[0]
        if target and target != name:
            targets.add(target)
    return targets


@pytest.mark.parametrize('name', sorted(MODULES))
def test_a_module_imports_only_its_own_layer_or_below(name):
    package = name.split('.')[0]
    for target in _project_targets(name):
        other = target.split('.')[0]
        assert LAYER[other] < LAYER[package] or other == package, (
            f'{name} imports {target}: {other} is not below {package}')


@pytest.mark.parametrize('name', sorted(n for n in MODULES if LAYER[n.split('.')[0]] <= 1))
def test_the_floor_and_the_cores_are_ros_free(name):
    ros = sorted(t for t in IMPORTS[name] if t.split('.')[0] in ROS_PACKAGES)
    assert not ros, f'{name} imports {ros}: ROS belongs in ellipsoid_nav'


def test_no_import_cycle_between_modules():
    graph = {name: {t for t in _project_targets(name) if MODULES[t].name != '__init__.py'}
             for name in MODULES}
    state: dict[str, int] = {}   # 1 = on the current path, 2 = done

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = path[path.index(nxt):] + [nxt] if nxt in path else [node, nxt]
                pytest.fail('import cycle: ' + ' -> '.join(cycle))
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])


def test_the_four_executables_live_in_the_ros_layer():
    setup = (ROOT / 'setup.py').read_text(encoding='utf-8')
    for executable in ('sim_world_node', 'perception_node', 'planner_node', 'bag_recorder'):
        line = next(x for x in setup.splitlines() if f"'{executable} =" in x)
        assert '= ellipsoid_nav.' in line, line
