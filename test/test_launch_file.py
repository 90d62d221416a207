"""
``launch/demo.launch.py`` is consistent with the package (``launch`` is not installable here).

The file is parsed with ``ast``, not run: every executable of this package it names must be a
console script of setup.py, every parameter file it names must exist in config/ (and load into
the node's config dataclasses), and every parameter name it passes must be a field of the node's
configs. The demo CLI (``ellipsoid_tools.process_graph``) must start the same executables with
the same files, perception's chosen by the input as the demo chooses it (the laser file for a
laser). The real-robot argument set (issue 14) is declared and reaches the nodes: no sim
node with ``sim:=false``, scan input, topic remaps, base type, rviz2 with the installed config.
"""
from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
from pathlib import Path

from ellipsoid_common import config_io
from ellipsoid_tools.demo_frames import perception_params_name
from ellipsoid_tools.process_graph import LIDAR_PERCEPTION_PARAMS_FILE, NODE_PARAMS_FILES
import pytest

ROOT = Path(__file__).resolve().parent.parent
LAUNCH_FILE = ROOT / 'launch' / 'demo.launch.py'
PACKAGE = 'ellipsoid_nav'
ROS_BUILTIN_PARAMS = {'use_sim_time'}
REAL_ROBOT_ARGUMENTS = {'sim', 'use_sim_time', 'use_scan', 'base_type', 'cloud_topic',
                        'scan_topic', 'odom_topic', 'cmd_vel_topic', 'cmd_force_topic', 'rviz',
                        'sensor_frames', 'sensor_poses', 'publish_cmd_vel'}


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


def _launch_nodes(package: str | None = 'ellipsoid_nav') -> list[dict]:
    """
    Every ``Node(...)`` of ``package`` in the launch file: executable, files, parameter names.

    A parameter item is a ``_params_file(...)`` call, a dict literal, a name bound to a dict
    literal, or ``*f(context)`` with ``f`` a function of the file returning dict literals.
    """
    tree = ast.parse(LAUNCH_FILE.read_text())
    nodes = []
    for call in ast.walk(tree):
        if not (isinstance(call, ast.Call) and _call_name(call) == 'Node'):
            continue
        kwargs = {kw.arg: kw.value for kw in call.keywords}
        named = kwargs['package']
        name = PACKAGE if getattr(named, 'id', '') == 'PACKAGE' else ast.literal_eval(named)
        if package is not None and name != package:
            continue
        entry = {'executable': ast.literal_eval(kwargs['executable']), 'files': [],
                 'params': set(), 'keywords': kwargs}
        for item in getattr(kwargs.get('parameters'), 'elts', []):
            if isinstance(item, ast.Call) and _call_name(item) == '_params_file':
                entry['files'] += _params_file_names(item.args[0])
            elif isinstance(item, ast.Dict):
                entry['params'].update(ast.literal_eval(k) for k in item.keys)
            elif isinstance(item, ast.Name):      # a dict bound to a name, e.g. sim_time
                entry['params'].update(_dict_keys_of(tree, item.id))
            elif isinstance(item, ast.Starred) and isinstance(item.value, ast.Call):
                entry['params'].update(_returned_dict_keys(tree, _call_name(item.value)))
            else:
                raise AssertionError(f'parameter item the test cannot read: {ast.dump(item)}')
        nodes.append(entry)
    return nodes


def _source_of(name: str) -> str:
    tree = ast.parse(LAUNCH_FILE.read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, 'id', '') == name
                                                for t in node.targets):
            return ast.unparse(node)
    raise AssertionError(f'{name} is not assigned at the top of the launch file')


def _params_file_names(argument: ast.expr) -> list[str]:
    """Return the files a ``_params_file(...)`` argument names (every file of a choice)."""
    if isinstance(argument, ast.Call) and _call_name(argument) == '_perception_params_file':
        return sorted(set(_perception_files().values()))
    return [ast.literal_eval(argument)]


def _perception_files() -> dict[str, str]:
    """Return the launch file's ``PERCEPTION_PARAMS_FILES`` (input -> perception file)."""
    namespace: dict = {}
    exec(compile(ast.parse(_source_of('PERCEPTION_PARAMS_FILES')), str(LAUNCH_FILE), 'exec'),
         namespace)
    return namespace['PERCEPTION_PARAMS_FILES']


def _returned_dict_keys(tree: ast.AST, function: str) -> set[str]:
    """Keys of the dict literals a launch-file function returns (e.g. ``[{'a': ...}]``)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name == function:
            keys = {ast.literal_eval(k) for ret in ast.walk(node) if isinstance(ret, ast.Return)
                    for d in ast.walk(ret) if isinstance(d, ast.Dict) for k in d.keys}
            assert keys, f'{function} returns no dict literal'
            return keys
    raise AssertionError(f'{function} is not a function of the launch file')


def _dict_keys_of(tree: ast.AST, name: str) -> set[str]:
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == name for t in node.targets) \
                and isinstance(node.value, ast.Dict):
            return {ast.literal_eval(k) for k in node.value.keys}
    raise AssertionError(f'{name} is not bound to a dict literal in the launch file')


def _config_classes(module_name: str) -> list[type]:
    """
    Config dataclasses a node module uses (those with described fields and validate()).

    Those of the ``ellipsoid_nav`` modules it imports count too (e.g. ``prediction_cloud``
    declares ``PredictionConfig`` on perception_node).
    """
    module = importlib.import_module(module_name)
    helpers = [value for value in vars(module).values() if inspect.ismodule(value)
               and value.__name__.startswith('ellipsoid_nav.')]
    classes = []
    for space in (module, *helpers):
        for value in vars(space).values():
            if isinstance(value, type) and dataclasses.is_dataclass(value) \
                    and callable(getattr(value, 'validate', None)) \
                    and config_io.descriptions(value) and value not in classes:
                classes.append(value)
    return classes


def _known_params(classes: list[type]) -> set[str]:
    known = set(ROS_BUILTIN_PARAMS)
    for cls in classes:
        known.update(config_io.flatten(cls()))
    return known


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
    """Every argument read (by name, through ``_as_bool`` or the remap table) is declared."""
    tree = ast.parse(LAUNCH_FILE.read_text())
    used, readers = set(), ('LaunchConfiguration', '_as_bool')
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and _call_name(call) in readers:
            if isinstance(call.args[0], ast.Constant):
                used.add(call.args[0].value)
    namespace: dict = {}
    exec(compile(ast.parse(_source_of('REMAPPED_TOPICS')), str(LAUNCH_FILE), 'exec'), namespace)
    used |= {argument for _, argument in namespace['REMAPPED_TOPICS']}
    declared = set(_declared_arguments())
    assert used <= declared, f'undeclared launch arguments: {used - declared}'
    assert declared <= used, f'declared but never used: {declared - used}'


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
    if node['executable'] == 'perception_node':
        assert node['files'] == sorted([NODE_PARAMS_FILES['perception_node'],
                                        LIDAR_PERCEPTION_PARAMS_FILE])
    else:
        assert node['files'] == [NODE_PARAMS_FILES[node['executable']]]


def test_perception_file_is_chosen_by_input_as_the_demo_chooses_it():
    assert _perception_files() == {'map': perception_params_name(lidar=False),
                                   'lidar': perception_params_name(lidar=True)}
    assert perception_params_name(lidar=False) == 'perception.yaml'
    assert perception_params_name(lidar=True) == 'perception_lidar.yaml'


class _Argument:
    """A stand-in for ``LaunchConfiguration``: ``perform(context)`` reads a dict."""

    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: dict) -> str:
        return context[self.name]


def _launch_functions(*names: str) -> dict:
    """Return the launch file's functions ``names``, run with :class:`_Argument`."""
    tree = ast.parse(LAUNCH_FILE.read_text())
    sources = [ast.unparse(n) for n in tree.body
               if isinstance(n, ast.FunctionDef) and n.name in names]
    namespace: dict = {'LaunchConfiguration': _Argument,
                       'PERCEPTION_PARAMS_FILES': _perception_files()}
    exec(compile(ast.parse('\n'.join(sources)), str(LAUNCH_FILE), 'exec'), namespace)
    return namespace


@pytest.mark.parametrize('sensing, use_scan, expected_file, expected_inputs', [
    ('map', '', 'perception.yaml', []),
    ('lidar', '', 'perception_lidar.yaml', []),      # the file reads /scan
    ('map', 'true', 'perception_lidar.yaml', [{'use_scan': True, 'use_points': False}]),
    ('lidar', 'false', 'perception.yaml', [{'use_scan': False, 'use_points': True}]),
])
def test_launch_picks_the_perception_file_and_inputs(sensing, use_scan, expected_file,
                                                     expected_inputs):
    functions = _launch_functions('_uses_laser', '_perception_params_file', '_input_params')
    context = {'sensing_mode': sensing, 'use_scan': use_scan}
    assert functions['_perception_params_file'](context) == expected_file
    assert functions['_input_params'](context) == expected_inputs


@pytest.mark.parametrize('node', LAUNCH_NODES, ids=lambda n: n['executable'])
def test_parameter_names_exist_in_node_configs(node):
    module_name = _console_scripts()[node['executable']].split(':')[0]
    classes = _config_classes(module_name)
    assert classes, f'{module_name} uses no config dataclass'
    known = _known_params(classes)
    unknown = node['params'] - known
    assert not unknown, f'unknown parameters: {unknown}'
    # Every name in the YAML file is a parameter of the node, too (no stale keys).
    for name in node['files']:
        path = ROOT / 'config' / name
        flat = config_io.load_ros_params_yaml(path, _node_name_in_yaml(path))
        assert set(flat) <= known, f'{name}: unknown keys {set(flat) - known}'


def _declared_arguments() -> dict[str, str]:
    """``name -> default`` of every ``DeclareLaunchArgument`` (the spec tuples of the file)."""
    tree = ast.parse(LAUNCH_FILE.read_text())
    function = next(n for n in ast.walk(tree)
                    if isinstance(n, ast.FunctionDef) and n.name == '_arguments')
    specs = {}
    for node in ast.walk(function):
        if isinstance(node, ast.Tuple) and len(node.elts) == 3 \
                and all(isinstance(e, ast.Constant) for e in node.elts[:2]):
            specs[node.elts[0].value] = node.elts[1].value
    namespace: dict = {}
    exec(compile(ast.parse(_source_of('REMAPPED_TOPICS')), str(LAUNCH_FILE), 'exec'), namespace)
    specs.update({argument: topic for topic, argument in namespace['REMAPPED_TOPICS']})
    return specs


def test_real_robot_arguments_are_declared_with_demo_defaults():
    declared = _declared_arguments()
    assert REAL_ROBOT_ARGUMENTS <= set(declared), REAL_ROBOT_ARGUMENTS - set(declared)
    # Defaults keep the demo as it was: sim on, the input of the parameter file (map sensing:
    # perception.yaml, the cloud), point mass, no rviz.
    assert (declared['sim'], declared['use_scan'], declared['base_type'], declared['rviz']) == \
        ('true', '', 'holonomic', 'false')
    assert declared['sensing_mode'] == 'map'
    assert declared['cloud_topic'] == '/obstacles/points'
    assert declared['cmd_force_topic'] == '/cmd_force'


def _condition_argument(node: dict) -> str | None:
    condition = node['keywords'].get('condition')
    if condition is None:
        return None
    inner = condition.args[0]
    assert _call_name(condition) == 'IfCondition' and _call_name(inner) == 'LaunchConfiguration'
    return ast.literal_eval(inner.args[0])


def test_sim_node_is_optional_and_the_others_always_run():
    conditions = {n['executable']: _condition_argument(n) for n in _launch_nodes()}
    assert conditions == {'sim_world_node': 'sim', 'perception_node': None,
                          'planner_node': None, 'bag_recorder': 'record'}


def test_every_node_but_the_recorder_gets_the_topic_remaps():
    for node in _launch_nodes():
        remaps = node['keywords'].get('remappings')
        if node['executable'] == 'bag_recorder':
            assert remaps is None      # it records topics by their names in its own list
        else:
            assert isinstance(remaps, ast.Name) and remaps.id == 'remappings'


def test_inputs_and_base_type_reach_the_nodes():
    params = {n['executable']: n['params'] for n in _launch_nodes()}
    assert {'use_scan', 'use_points', 'sensor_frames', 'sensor_poses'} <= \
        params['perception_node']
    assert 'base_type' in params['planner_node'] and 'base_type' in params['sim_world_node']
    assert 'publish_cmd_vel' in params['planner_node']


def test_remapped_topics_are_the_ones_the_nodes_use():
    namespace: dict = {}
    exec(compile(ast.parse(_source_of('REMAPPED_TOPICS')), str(LAUNCH_FILE), 'exec'), namespace)
    from ellipsoid_perception.config import PerceptionNodeConfig
    from ellipsoid_planner.config import PlannerNodeConfig
    perception, planner = PerceptionNodeConfig(), PlannerNodeConfig()
    used = {perception.points_topic, perception.scan_topic, perception.odom_topic,
            planner.odom_topic, planner.cmd_vel_topic, planner.cmd_force_topic}
    assert {topic for topic, _ in namespace['REMAPPED_TOPICS']} == used


def test_rviz_starts_only_when_asked_with_the_installed_config():
    rviz = [n for n in _launch_nodes(package=None) if n['executable'] == 'rviz2']
    assert len(rviz) == 1 and _condition_argument(rviz[0]) == 'rviz'
    arguments = ast.unparse(rviz[0]['keywords']['arguments'])
    assert "'-d'" in arguments and "_share('rviz', 'ellipsoid_nav.rviz')" in arguments
    assert (ROOT / 'rviz' / 'ellipsoid_nav.rviz').is_file()
