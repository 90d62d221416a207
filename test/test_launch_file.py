"""
``launch/demo.launch.py`` is consistent with the package (``launch`` is not installable here).

The file is parsed with ``ast``, not run: every executable it names must be a console script of
setup.py, every parameter file it names must exist in config/ (and load into the node's config
dataclasses), and every parameter name it passes must be a field of the node's configs. The
demo CLI (``ellipsoid_tools.process_graph``) must start the same executables with the same files.
"""
from __future__ import annotations

import ast
import dataclasses
import importlib
from pathlib import Path

from ellipsoid_common import config_io
from ellipsoid_tools.process_graph import NODE_PARAMS_FILES
import pytest

ROOT = Path(__file__).resolve().parent.parent
LAUNCH_FILE = ROOT / 'launch' / 'demo.launch.py'
ROS_BUILTIN_PARAMS = {'use_sim_time'}


def _console_scripts() -> dict[str, str]:
    """``name -> module:function`` from setup.py's ``console_scripts`` (parsed, not run)."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    entries = [ast.literal_eval(e) for e in value.elts]
                    return {e.split('=')[0].strip(): e.split('=')[1].strip() for e in entries}
    raise AssertionError('setup.py declares no console_scripts')


def _call_name(call: ast.Call) -> str:
    func = call.func
    return func.id if isinstance(func, ast.Name) else getattr(func, 'attr', '')


def _launch_nodes() -> list[dict]:
    """Every ``Node(...)`` of the launch file: executable, params files, parameter names."""
    tree = ast.parse(LAUNCH_FILE.read_text())
    nodes = []
    for call in ast.walk(tree):
        if not (isinstance(call, ast.Call) and _call_name(call) == 'Node'):
            continue
        kwargs = {kw.arg: kw.value for kw in call.keywords}
        entry = {'executable': ast.literal_eval(kwargs['executable']), 'files': [],
                 'params': set()}
        for item in getattr(kwargs.get('parameters'), 'elts', []):
            if isinstance(item, ast.Call) and _call_name(item) == '_params_file':
                entry['files'].append(ast.literal_eval(item.args[0]))
            elif isinstance(item, ast.Dict):
                entry['params'].update(ast.literal_eval(k) for k in item.keys)
            elif isinstance(item, ast.Name):      # a dict bound to a name, e.g. sim_time
                entry['params'].update(_dict_keys_of(tree, item.id))
        nodes.append(entry)
    return nodes


def _dict_keys_of(tree: ast.AST, name: str) -> set[str]:
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == name for t in node.targets) \
                and isinstance(node.value, ast.Dict):
            return {ast.literal_eval(k) for k in node.value.keys}
    raise AssertionError(f'{name} is not bound to a dict literal in the launch file')


def _config_classes(module_name: str) -> list[type]:
    """Config dataclasses a node module uses (those with described fields and validate())."""
    module = importlib.import_module(module_name)
    classes = []
    for value in vars(module).values():
        if isinstance(value, type) and dataclasses.is_dataclass(value) \
                and callable(getattr(value, 'validate', None)) \
                and config_io.descriptions(value):
            classes.append(value)
    return classes


def _node_name_in_yaml(path: Path) -> str:
    import yaml
    document = yaml.safe_load(path.read_text()) or {}
    names = [k for k, v in document.items() if isinstance(v, dict) and 'ros__parameters' in v]
    assert names, f'{path} has no <node>: ros__parameters: section'
    return names[0]


LAUNCH_NODES = _launch_nodes()


def test_launch_file_parses_and_names_four_nodes():
    executables = sorted(n['executable'] for n in LAUNCH_NODES)
    assert executables == sorted(NODE_PARAMS_FILES)


def test_launch_arguments_are_declared():
    tree = ast.parse(LAUNCH_FILE.read_text())
    declared, used = set(), set()
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and _call_name(call) == 'DeclareLaunchArgument':
            declared.add(ast.literal_eval(call.args[0]))
        if isinstance(call, ast.Call) and _call_name(call) == 'LaunchConfiguration':
            used.add(ast.literal_eval(call.args[0]))
    assert used <= declared, f'undeclared launch arguments: {used - declared}'


def test_launch_file_is_installed_by_setup():
    text = (ROOT / 'setup.py').read_text()
    assert "glob('launch/*.launch.py')" in text
    assert "glob('config/*.yaml')" in text


@pytest.mark.parametrize('node', LAUNCH_NODES, ids=lambda n: n['executable'])
def test_executable_is_a_console_script(node):
    scripts = _console_scripts()
    assert node['executable'] in scripts
    module_name = scripts[node['executable']].split(':')[0]
    assert importlib.util.find_spec(module_name) is not None, module_name


@pytest.mark.parametrize('node', LAUNCH_NODES, ids=lambda n: n['executable'])
def test_params_files_exist_and_match_the_demo(node):
    assert node['files'], f'{node["executable"]} gets no parameter file'
    for name in node['files']:
        assert (ROOT / 'config' / name).is_file(), f'config/{name} missing'
    assert node['files'] == [NODE_PARAMS_FILES[node['executable']]]


@pytest.mark.parametrize('node', LAUNCH_NODES, ids=lambda n: n['executable'])
def test_parameter_names_exist_in_node_configs(node):
    module_name = _console_scripts()[node['executable']].split(':')[0]
    classes = _config_classes(module_name)
    assert classes, f'{module_name} uses no config dataclass'
    known = set(ROS_BUILTIN_PARAMS)
    for cls in classes:
        known.update(config_io.flatten(cls()))
    assert node['params'] <= known, f'unknown parameters: {node["params"] - known}'
    # Every name in the YAML file is a parameter of the node, too (no stale keys).
    for name in node['files']:
        path = ROOT / 'config' / name
        flat = config_io.load_ros_params_yaml(path, _node_name_in_yaml(path))
        assert set(flat) <= known, f'{name}: unknown keys {set(flat) - known}'
