"""``bag_recorder`` as a real process: it records what we publish and closes the bag on signals.

Each test starts the recorder, publishes from this process over Fast DDS (waiting for the match,
never sleeping and hoping), watches the still-open MCAP grow (the reader tolerates the missing
footer), then sends SIGINT or SIGTERM and checks the finished bag: ``metadata.yaml``, the
messages in order, the offered QoS, and the latched message published before the recorder ran.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

from ellipsoid_nav import qos
from ellipsoid_nav.bag import BagFormatError, open_bag
from ellipsoid_nav.bag.metadata import read_metadata
from ellipsoid_common.config_io import from_ros_params_yaml
from ellipsoid_nav.recorder_node import DEMO_TOPICS, RecorderConfig, adapted_qos

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'bag_recorder.yaml'

N_MESSAGES = 20
STARTUP_TIMEOUT_S = 20.0


def wait_for(condition: Callable[[], bool], timeout_s: float, spin: Callable[[], None]) -> bool:
    """Spin until ``condition()`` holds or the timeout passes; return whether it held."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        spin()
    return condition()


def count_in_open_bag(bag_dir: Path, topic: str) -> int:
    """Count messages of ``topic`` in a bag still being written (no footer, maybe no file)."""
    if not any(bag_dir.glob('*.mcap')):
        return 0
    try:
        with open_bag(bag_dir) as bag:
            return bag.topics[topic].message_count if topic in bag.topics else 0
    except (BagFormatError, OSError):
        return 0


@pytest.fixture
def ros_node():
    """A publisher node in a private context, with an executor to spin it."""
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('recorder_test_publisher', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def start_recorder(bag_dir: Path, topics: list[str]) -> subprocess.Popen:
    topic_list = '[' + ', '.join(f"'{t}'" for t in topics) + ']'
    script = Path(sys.executable).parent / 'bag_recorder'  # the console script, if installed
    program = [str(script)] if script.exists() else [sys.executable, '-m',
                                                      'ellipsoid_nav.recorder_node']
    command = program + ['--ros-args',
               '-p', f'bag_path:={bag_dir}', '-p', f'topics:={topic_list}',
               '-p', 'flush_period_s:=0.2', '-p', 'discovery_period_s:=0.2']
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=dict(os.environ))


def stop(process: subprocess.Popen, sig: int) -> tuple[int, str]:
    process.send_signal(sig)
    try:
        output, _ = process.communicate(timeout=15.0)
    except subprocess.TimeoutExpired:
        process.kill()
        output, _ = process.communicate()
        pytest.fail(f'recorder ignored signal {sig}:\n{output}')
    return process.returncode, output


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_recorder_records_and_closes_on_signal(tmp_path: Path, ros_node, sig: int) -> None:
    node, executor = ros_node
    spin = lambda: executor.spin_once(timeout_sec=0.05)  # noqa: E731
    # Latched goal published before the recorder exists: only transient local gets it.
    goal_pub = node.create_publisher(PoseStamped, '/chatter_goal', qos.latched())
    goal = PoseStamped()
    goal.header.frame_id = 'odom'
    goal.pose.position.x = 4.5
    goal_pub.publish(goal)
    chatter_pub = node.create_publisher(String, '/chatter_a', qos.reliable(depth=50))
    bag_dir = tmp_path / 'recorded'
    recorder = start_recorder(bag_dir, ['/chatter_a', '/chatter_goal', '/never_published'])
    try:
        matched = wait_for(lambda: chatter_pub.get_subscription_count() >= 1
                           and goal_pub.get_subscription_count() >= 1, STARTUP_TIMEOUT_S, spin)
        assert matched, 'recorder never subscribed to both topics'
        for i in range(N_MESSAGES):
            chatter_pub.publish(String(data=f'hello {i}'))
            spin()
        # The recorder flushes every 0.2 s, so the open file shows the messages arriving.
        assert wait_for(lambda: count_in_open_bag(bag_dir, '/chatter_a') >= N_MESSAGES,
                        15.0, lambda: time.sleep(0.1)), 'messages never reached the bag'
    finally:
        returncode, output = stop(recorder, sig)
    assert returncode == 0, output
    information = read_metadata(bag_dir)
    assert information is not None, output
    assert information['version'] == 9 and information['storage_identifier'] == 'mcap'
    assert information['message_count'] == N_MESSAGES + 1
    by_name = {t['topic_metadata']['name']: t for t in information['topics_with_message_count']}
    assert set(by_name) == {'/chatter_a', '/chatter_goal'}
    goal_qos = by_name['/chatter_goal']['topic_metadata']['offered_qos_profiles']
    assert goal_qos[0]['durability'] == 'transient_local'
    assert goal_qos[0]['reliability'] == 'reliable'
    # DDS does not report history/depth of remote publishers (rosbag2's bags show the same).
    chatter_qos = by_name['/chatter_a']['topic_metadata']['offered_qos_profiles']
    assert chatter_qos[0]['reliability'] == 'reliable'
    assert chatter_qos[0]['durability'] == 'volatile'
    assert by_name['/chatter_a']['message_count'] == N_MESSAGES

    with open_bag(bag_dir) as bag:
        assert not bag.truncated
        chatter = [(t, m.data) for topic, t, m in bag.deserialized(['/chatter_a'])]
        goals = [m for _, _, m in bag.deserialized(['/chatter_goal'])]
        assert bag.topics['/chatter_a'].type_name == 'std_msgs/msg/String'
    assert [data for _, data in chatter] == [f'hello {i}' for i in range(N_MESSAGES)]
    log_times = [t for t, _ in chatter]
    assert log_times == sorted(log_times)
    # System (wall) clock receive times: within this test's lifetime.
    assert abs(log_times[-1] - time.time_ns()) < 120e9
    assert len(goals) == 1 and goals[0].pose.position.x == 4.5
    assert goals[0].header.frame_id == 'odom'


def test_config_file_holds_the_defaults_and_bad_values_are_refused() -> None:
    config = from_ros_params_yaml(RecorderConfig, CONFIG, 'bag_recorder')
    assert config == RecorderConfig()
    assert config.topics == DEMO_TOPICS
    for bad in ({'flush_period_s': 0.0}, {'topics': ['relative']}, {'log_time_source': 'gps'},
                {'queue_depth': 0}):
        with pytest.raises(ValueError):
            RecorderConfig(**bad).validate()


def test_subscription_qos_adapts_to_all_publishers() -> None:
    latched, sensor, reliable = qos.latched(), qos.sensor_data(), qos.reliable()
    assert adapted_qos([latched], 7).durability.name == 'TRANSIENT_LOCAL'
    assert adapted_qos([latched], 7).reliability.name == 'RELIABLE'
    assert adapted_qos([latched, reliable], 7).durability.name == 'VOLATILE'
    assert adapted_qos([sensor], 7).reliability.name == 'BEST_EFFORT'
    assert adapted_qos([sensor, reliable], 7).reliability.name == 'BEST_EFFORT'
    assert adapted_qos([reliable], 7).depth == 7
