"""
``bag_recorder`` as a real process: it records what we publish and closes the bag on signals.

Each test starts the recorder, publishes from this process over Fast DDS (waiting for the match,
never sleeping and hoping), watches the still-open MCAP grow (the reader tolerates the missing
footer), then sends SIGINT or SIGTERM and checks the finished bag: ``metadata.yaml``, the
messages in order, the offered QoS, and the latched message published before the recorder ran.

On a full disk (a real 2 MiB tmpfs, or a 2 MiB RLIMIT_FSIZE where mounting is not allowed) the
recorder stops by itself: one error line, ``metadata.yaml`` with what the file holds, exit 1.
"""
from __future__ import annotations

import base64
from dataclasses import dataclass
import errno
import os
from pathlib import Path
import re
import resource
import signal
import subprocess
import sys
import time
from typing import Callable

from ellipsoid_common.config_io import from_ros_params_yaml
from ellipsoid_nav import qos
from ellipsoid_nav.bag import open_bag
from ellipsoid_nav.bag.metadata import read_metadata
from ellipsoid_nav.bag.recording import DEMO_TOPICS, RecorderConfig
from ellipsoid_nav.recorder_node import adapted_qos
from geometry_msgs.msg import PoseStamped
from killed_writer import count_in_open_bag
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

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


@pytest.fixture
def ros_node():
    """Yield a publisher node in a private context, with an executor to spin it."""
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


def start_recorder(bag_dir: Path, topics: list[str],
                   preexec_fn: Callable[[], None] | None = None) -> subprocess.Popen:
    """Start ``bag_recorder`` recording ``topics`` into ``bag_dir`` (flushing every 0.2 s)."""
    topic_list = '[' + ', '.join(f"'{t}'" for t in topics) + ']'
    script = Path(sys.executable).parent / 'bag_recorder'  # the console script, if installed
    program = ([str(script)] if script.exists()
               else [sys.executable, '-m', 'ellipsoid_nav.recorder_node'])
    command = program + ['--ros-args',
                         '-p', f'bag_path:={bag_dir}', '-p', f'topics:={topic_list}',
                         '-p', 'flush_period_s:=0.2', '-p', 'discovery_period_s:=0.2']
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=dict(os.environ), preexec_fn=preexec_fn)


def stop(process: subprocess.Popen, sig: int) -> tuple[int, str]:
    """Send ``sig`` and return the exit code and the output (fail if it is ignored)."""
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

    def spin() -> None:
        executor.spin_once(timeout_sec=0.05)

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


# ----------------------------------------------------------------------------- full disk
DISK_BYTES = 2 * 1024 * 1024
BIG_MESSAGE_BYTES = 40_000      # random text: zstd cannot shrink it much


@dataclass
class FullDisk:
    """Where a bag fills its disk: the directory, how the child is limited, the errno."""

    bag_dir: Path
    how: str                                   # 'tmpfs' or 'RLIMIT_FSIZE'
    error: int                                 # ENOSPC or EFBIG
    preexec_fn: Callable[[], None] | None = None


def limit_file_size() -> None:
    """In the recorder's process: files stop at DISK_BYTES (EFBIG, SIGXFSZ ignored)."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (DISK_BYTES, DISK_BYTES))


def rlimit_works() -> bool:
    """Tell whether RLIMIT_FSIZE can be lowered here (a child process tries)."""
    child = subprocess.run([sys.executable, '-c', 'import resource; resource.setrlimit('
                            f'resource.RLIMIT_FSIZE, ({DISK_BYTES}, {DISK_BYTES}))'],
                           capture_output=True, timeout=30)
    return child.returncode == 0


@pytest.fixture(params=['tmpfs', 'RLIMIT_FSIZE'])
def full_disk(request, tmp_path: Path):
    """
    Yield a bag directory on a 2 MiB disk: a real tmpfs (ENOSPC) or a file-size limit (EFBIG).

    The tmpfs case needs ``mount`` (root, or CAP_SYS_ADMIN); without it the file-size limit
    stands in, so the recorder always meets a real full-disk error from the kernel. Skipped
    only if neither works.
    """
    disk = tmp_path / 'disk'
    disk.mkdir()
    mounted = False
    if request.param == 'tmpfs':
        result = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={DISK_BYTES}', 'tmpfs',
                                 str(disk)], capture_output=True, text=True)
        mounted = result.returncode == 0
    try:
        if mounted:
            yield FullDisk(disk / 'bag', 'tmpfs', errno.ENOSPC)
        elif rlimit_works():
            yield FullDisk(disk / 'bag', 'RLIMIT_FSIZE', errno.EFBIG, limit_file_size)
        else:
            pytest.skip('cannot make a full disk here: mount -t tmpfs is not permitted and '
                        'RLIMIT_FSIZE cannot be set')
    finally:
        if mounted:
            subprocess.run(['umount', str(disk)], check=False)


def big_message(i: int) -> String:
    """Return message ``i``: its index, then random text."""
    text = base64.b64encode(os.urandom(BIG_MESSAGE_BYTES * 3 // 4)).decode()
    return String(data=f'{i:06d} {text}')


def test_recorder_on_a_full_disk_closes_the_bag_and_exits_non_zero(
        full_disk: FullDisk, ros_node) -> None:
    node, executor = ros_node
    pub = node.create_publisher(String, '/big', qos.reliable(depth=50))
    recorder = start_recorder(full_disk.bag_dir, ['/big'], full_disk.preexec_fn)
    sent: list[str] = []
    try:
        assert wait_for(lambda: pub.get_subscription_count() >= 1, STARTUP_TIMEOUT_S,
                        lambda: executor.spin_once(timeout_sec=0.05)), 'recorder never matched'
        deadline = time.monotonic() + 60.0     # 2 MiB fill after ~70 messages
        while recorder.poll() is None and time.monotonic() < deadline and len(sent) < 2000:
            message = big_message(len(sent))
            pub.publish(message)
            sent.append(message.data)
            executor.spin_once(timeout_sec=0.01)
        assert recorder.poll() is not None, \
            f'recorder still running after {len(sent)} messages ({full_disk.how})'
        output = recorder.communicate(timeout=15.0)[0]
    finally:
        if recorder.poll() is None:
            output = stop(recorder, signal.SIGINT)[1]
    assert recorder.returncode == 1, output
    assert 'Traceback' not in output, output
    assert output.count('disk full') == 1, output
    found = re.search(r'\[ERROR\].*disk full: recording stopped after (\d+) messages, bag at '
                      + re.escape(str(full_disk.bag_dir)) + ' closed', output)
    assert found, output
    assert os.strerror(full_disk.error) in output, output
    count = int(found.group(1))
    information = read_metadata(full_disk.bag_dir)
    assert information is not None and information['message_count'] == count, output
    assert 0 < count < len(sent)
    with open_bag(full_disk.bag_dir) as bag:
        recorded = [m.data for _, _, m in bag.deserialized(['/big'])]
    assert recorded == sent[:count]                   # what the file holds: a prefix, in order
    assert not list(full_disk.bag_dir.glob('.metadata_reserve'))
