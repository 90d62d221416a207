"""
The ready views (issue 14): ``rviz/ellipsoid_nav.rviz`` and ``foxglove/ellipsoid_nav.json``.

Both files parse (YAML / JSON), show the fixed frame ``odom``, and name only topics that the
package's nodes publish (their ``create_publisher`` calls, resolved through the node configs'
topic defaults); setup.py installs both (test_packaging checks the colcon install tree).
"""
from __future__ import annotations

import ast
import json
from pathlib import Path

from ellipsoid_common import config_io
from ellipsoid_perception.config import PerceptionNodeConfig
from ellipsoid_perception.prediction import PredictionConfig
from ellipsoid_planner.config import PlannerNodeConfig
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
RVIZ = ROOT / 'rviz' / 'ellipsoid_nav.rviz'
FOXGLOVE = ROOT / 'foxglove' / 'ellipsoid_nav.json'
TOPIC_CONFIGS = (PerceptionNodeConfig, PredictionConfig, PlannerNodeConfig)
# What each view must show (the brief of issue 14).
MUST_SHOW = {'/obstacles/points', '/ellipses/markers', '/planner/path',
             '/ellipses/predicted_points', '/odom'}


def _topic_defaults() -> dict[str, str]:
    """``field name -> default`` of the ``*_topic`` fields of the node configs."""
    defaults = {}
    for cls in TOPIC_CONFIGS:
        for name, value in config_io.flatten(cls()).items():
            if name.endswith('_topic'):
                defaults[name] = value
    return defaults


def published_topics() -> set[str]:
    """Every topic an ``ellipsoid_nav`` node or adapter creates a publisher for."""
    defaults = _topic_defaults()
    topics = set()
    for source in (ROOT / 'ellipsoid_nav').glob('*.py'):
        for call in ast.walk(ast.parse(source.read_text(encoding='utf-8'))):
            if not (isinstance(call, ast.Call) and getattr(call.func, 'attr', '')
                    == 'create_publisher'):
                continue
            topic = call.args[1]
            if isinstance(topic, ast.Constant):
                topics.add(topic.value)
            elif isinstance(topic, ast.Attribute) and topic.attr in defaults:
                topics.add(defaults[topic.attr])
            else:
                raise AssertionError(f'{source.name}: publisher topic the test cannot resolve: '
                                     f'{ast.unparse(topic)}')
    return topics


def _rviz_topics(document: dict) -> set[str]:
    topics = set()

    def visit(node: object) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                if key == 'Topic' and isinstance(value, dict) and 'Value' in value:
                    topics.add(value['Value'])
                visit(value)
        elif isinstance(node, list):
            for item in node:
                visit(item)

    visit(document['Visualization Manager']['Displays'])
    return topics


def _foxglove_topics(layout: dict) -> set[str]:
    topics = set()
    for config in layout['configById'].values():
        topics |= set(config.get('topics', {}))
        topics |= {path['value'].split('.')[0] for path in config.get('paths', [])}
        if 'topicToRender' in config:
            topics.add(config['topicToRender'])
    return topics


def test_the_nodes_publish_what_the_views_need():
    assert MUST_SHOW | {'/diagnostics', '/cmd_force'} <= published_topics()


def test_rviz_config_parses_shows_odom_and_only_published_topics():
    document = yaml.safe_load(RVIZ.read_text())
    manager = document['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == 'odom'
    topics = _rviz_topics(document)
    assert MUST_SHOW <= topics
    assert topics <= published_topics(), topics - published_topics()
    classes = {display['Class'] for display in manager['Displays']}
    assert {'rviz_default_plugins/PointCloud2', 'rviz_default_plugins/MarkerArray',
            'rviz_default_plugins/Path', 'rviz_default_plugins/Odometry'} <= classes


def test_foxglove_layout_parses_and_has_the_three_panels():
    layout = json.loads(FOXGLOVE.read_text())
    kinds = {panel_id.split('!')[0] for panel_id in layout['configById']}
    assert {'3D', 'Plot', 'DiagnosticSummary'} <= kinds
    three_d = next(c for k, c in layout['configById'].items() if k.startswith('3D!'))
    assert three_d['followTf'] == 'odom'
    assert MUST_SHOW <= set(three_d['topics'])
    plot = next(c for k, c in layout['configById'].items() if k.startswith('Plot!'))
    assert {p['value'] for p in plot['paths']} == {'/cmd_force.wrench.force.x',
                                                   '/cmd_force.wrench.force.y'}
    topics = _foxglove_topics(layout)
    assert topics <= published_topics(), topics - published_topics()
    # Every panel of configById is placed in the layout tree, and nothing else is.
    assert _leaves(layout['layout']) == set(layout['configById'])


def _leaves(tree: object) -> set[str]:
    if isinstance(tree, str):
        return {tree}
    return _leaves(tree['first']) | _leaves(tree['second'])


@pytest.mark.parametrize('folder, pattern', [('rviz', 'rviz/*.rviz'),
                                             ('foxglove', 'foxglove/*.json')])
def test_setup_installs_the_views(folder, pattern):
    text = (ROOT / 'setup.py').read_text()
    assert f"('share/' + PACKAGE_NAME + '/{folder}', glob('{pattern}'))" in text
