"""
The one parameter rule on the running nodes (issue 12), in process over DDS.

perception_node and planner_node run in a private context with a peer node that calls their
``set_parameters`` services, exactly as ``ros2 param set`` does (the values arrive as rclpy
builds them from the message: double arrays as ``array('d')``). A refused value comes back with
the reason and leaves the parameter and the node's config as they were; a valid list is accepted
and, on the planner, rebuilds the MPC.
"""
from __future__ import annotations

import math
import os
import threading
import time

from ellipsoid_nav.perception_node import PerceptionNode
from ellipsoid_nav.planner_node import PlannerNode
import pytest
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

TIMEOUT = 15.0   # [s] per condition; discovery takes 1-3 s
NAMESPACE = f'/config_rules_{os.getpid()}'
PERCEPTION_TOPICS = {name: NAMESPACE + topic for name, topic in [
    ('points_topic', '/points'), ('scan_topic', '/scan'), ('odom_topic', '/odom'),
    ('ellipses_topic', '/ellipses'), ('markers_topic', '/markers')]}
PLANNER_TOPICS = {name: NAMESPACE + topic for name, topic in [
    ('odom_topic', '/odom'), ('ellipses_topic', '/ellipses'), ('goal_topic', '/goal_pose'),
    ('cmd_force_topic', '/cmd_force'), ('path_topic', '/planner/path'),
    ('cmd_vel_topic', '/cmd_vel')]}
# The parameters issue 12 found accepting NaN at run time (and each one's default).
NAN_REFUSED = {
    'perception': ['mvee.min_semi_axis', 'tracker.measurement_noise_pos', 'odom_max_dt',
                   'refinement.merge_threshold', 'tracker.match_gate', 'clustering.tol',
                   'clustering.covariance_prior_scale', 'clustering.dbscan_eps',
                   'clustering.weight_concentration_prior'],
    'planner': ['dt', 'psi', 'ellipses_timeout', 'odom_timeout', 'tol', 'max_extrapolation'],
}


def _overrides(topics: dict[str, str]) -> list[Parameter]:
    return [Parameter(name, Parameter.Type.STRING, topic) for name, topic in topics.items()]


@pytest.fixture(scope='module')
def ros():
    """Yield the two nodes under test, a peer and a running executor; tear down."""
    context = rclpy.Context()
    rclpy.init(context=context)
    nodes, executor, spinner = [], None, None
    try:
        nodes.append(PerceptionNode(context=context, namespace=NAMESPACE,
                                    parameter_overrides=_overrides(PERCEPTION_TOPICS)))
        nodes.append(PlannerNode(context=context, namespace=NAMESPACE,
                                 parameter_overrides=_overrides(PLANNER_TOPICS)))
        nodes.append(rclpy.create_node('config_rules_peer', context=context))
        executor = SingleThreadedExecutor(context=context)
        for node in nodes:
            executor.add_node(node)
        spinner = threading.Thread(target=executor.spin, daemon=True)
        spinner.start()
        yield dict(zip(('perception', 'planner', 'peer'), nodes))
    finally:
        if executor is not None:
            executor.shutdown()
        if spinner is not None:
            spinner.join(timeout=5.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def wait_for(condition, timeout: float = TIMEOUT) -> bool:
    """Poll ``condition()`` every 20 ms (the executor spins elsewhere); False on timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


def set_over_service(ros, node_key: str, parameter: Parameter):
    """Call ``<node>/set_parameters`` from the peer, as ``ros2 param set`` does; the result."""
    node, peer = ros[node_key], ros['peer']
    client = peer.create_client(SetParameters, f'{NAMESPACE}/{node.get_name()}/set_parameters')
    try:
        assert client.wait_for_service(timeout_sec=TIMEOUT), 'no set_parameters service'
        future = client.call_async(SetParameters.Request(
            parameters=[parameter.to_parameter_msg()]))
        assert wait_for(future.done), 'set_parameters did not answer'
        (result,) = future.result().results
        return result
    finally:
        peer.destroy_client(client)


def _config_value(node, name: str):
    """Return a dotted parameter's value in the node's typed configs."""
    for config in [getattr(node, a) for a in ('config', 'settings', 'node_config')
                   if hasattr(node, a)]:
        head, *rest = name.split('.')
        if hasattr(config, head):
            value = getattr(config, head)
            for part in rest:
                value = getattr(value, part)
            return value
    raise AssertionError(f'{name} is in no config of {node.get_name()}')


@pytest.mark.parametrize('node_key, name', [
    (key, name) for key, names in NAN_REFUSED.items() for name in names])
def test_nan_is_refused_with_the_reason_and_the_old_value_kept(ros, node_key, name):
    node = ros[node_key]
    old = node.get_parameter(name).value
    result = set_over_service(ros, node_key, Parameter(name, Parameter.Type.DOUBLE, math.nan))
    assert not result.successful
    assert f'{name} = nan refused: must be finite' in result.reason, result.reason
    assert node.get_parameter(name).value == old
    assert _config_value(node, name) == old


@pytest.mark.parametrize('name, value', [
    ('tracker.max_missed_frames', -1), ('clustering.hierarchical_linkage', 'bogus'),
    ('mvee.min_semi_axis', -0.05), ('clustering.method', '')])
def test_out_of_range_and_unknown_values_are_refused(ros, name, value):
    node = ros['perception']
    old = node.get_parameter(name).value
    result = set_over_service(ros, 'perception', Parameter(name, value=value))
    assert not result.successful and f'{name} = {value!r} refused' in result.reason
    assert node.get_parameter(name).value == old and _config_value(node, name) == old


def test_a_valid_change_is_accepted_and_applied(ros):
    node = ros['perception']
    result = set_over_service(ros, 'perception', Parameter('odom_max_dt', value=0.25))
    assert result.successful, result.reason
    assert node.settings.odom_max_dt == 0.25


def test_q_diag_list_is_accepted_at_run_time_and_rebuilds_the_planner(ros):
    planner = ros['planner']
    assert wait_for(lambda: planner._planner is not None), 'the MPC was never built'
    result = set_over_service(ros, 'planner', Parameter('q_diag', value=[2.0, 2.0, 1.0, 1.0]))
    assert result.successful, result.reason
    assert list(planner.get_parameter('q_diag').value) == [2.0, 2.0, 1.0, 1.0]
    assert wait_for(lambda: planner._planner.config.q_diag == [2.0, 2.0, 1.0, 1.0]), \
        'the MPC was not rebuilt with the new Q'
    assert planner.config.q_diag == [2.0, 2.0, 1.0, 1.0]


@pytest.mark.parametrize('value, reason', [
    ([2.0, -1.0, 1.0, 1.0], 'q_diag = [2.0, -1.0, 1.0, 1.0] refused: must be exactly 4 items'),
    ([1.0, 1.0, 1.0], 'q_diag = [1.0, 1.0, 1.0] refused: must be exactly 4 items'),
    ([1.0, math.nan, 1.0, 1.0], 'each finite and >= 0.0')])
def test_bad_q_diag_lists_are_refused(ros, value, reason):
    planner = ros['planner']
    old = list(planner.get_parameter('q_diag').value)
    result = set_over_service(ros, 'planner', Parameter('q_diag', value=value))
    assert not result.successful and reason in result.reason, result.reason
    assert list(planner.get_parameter('q_diag').value) == old
    assert planner.config.q_diag == old


def test_start_up_values_are_refused_with_the_reason():
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(ValueError, match=r'odom_max_dt = nan refused: must be finite'):
            PerceptionNode(context=context, namespace=NAMESPACE, parameter_overrides=[
                Parameter('odom_max_dt', Parameter.Type.DOUBLE, math.nan)]
                + _overrides(PERCEPTION_TOPICS))
    finally:
        rclpy.try_shutdown(context=context)
