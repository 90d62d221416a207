"""
Fault injection on a real ``bag_recorder`` process (issue 12): bags survive the recorder's death.

- SIGKILLed while recording: ``ellipsoid-nav bags reindex BAG`` rebuilds ``metadata.yaml`` from
  the .mcap files, so rosbags' reader and mcap's default reader read every flushed message.
- A full disk (ENOSPC): the recorder closes what it has, writes ``metadata.yaml``, logs one
  clear error (no traceback) and exits non-zero; the bag opens with our reader at once and,
  moved to a disk with room, with rosbags after ``bags reindex`` (a footer needs room). The disk
  is a 320 kB tmpfs mounted in a private user + mount namespace (``unshare``), so no privilege
  or real disk is needed.
"""
from __future__ import annotations

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys

from ellipsoid_nav import qos
from ellipsoid_nav.bag import open_bag
from ellipsoid_tools.process_graph import node_command, start_node, stop_processes
from fault_graph import Peer, start_graph, STARTUP_TIMEOUT_S, wait_for
from killed_writer import count_in_open_bag
from mcap.reader import make_reader
import pytest
from rosbags.rosbag2 import Reader
from std_msgs.msg import String, UInt8MultiArray

N_MESSAGES = 50
FULL_DISK = '320k'          # tmpfs size: a few chunks of the blobs below
BLOB_BYTES = 20_000         # random (incompressible) payload per message [bytes]


def mcap_count(bag_dir: Path) -> int:
    """Count the messages mcap's default reader yields from every .mcap file of the bag."""
    total = 0
    for path in sorted(bag_dir.glob('*.mcap')):
        with open(path, 'rb') as stream:
            total += sum(1 for _ in make_reader(stream).iter_messages())
    return total


@pytest.fixture
def peer():
    """Yield the test's publisher node."""
    node = Peer('recorder_fault_peer')
    try:
        yield node
    finally:
        node.close()


def test_sigkilled_recording_is_read_after_bags_reindex(tmp_path, peer):
    graph = start_graph(tmp_path / 'logs', use_sim_time=False)
    bag_dir = tmp_path / 'killed'
    pub = peer.node.create_publisher(String, '/fault_chatter', qos.reliable(N_MESSAGES))
    try:
        recorder = graph.start('bag_recorder', parameters={
            'bag_path': str(bag_dir), 'topics': ['/fault_chatter'], 'flush_period_s': 0.2},
            use_sim_time=False)
        assert wait_for(lambda: pub.get_subscription_count() > 0, STARTUP_TIMEOUT_S,
                        [recorder]), recorder.log_tail()
        for i in range(N_MESSAGES):
            pub.publish(String(data=f'message {i}'))
        assert wait_for(lambda: count_in_open_bag(bag_dir, '/fault_chatter') >= N_MESSAGES,
                        15.0, [recorder]), 'the messages never reached the bag'
        recorder.process.send_signal(signal.SIGKILL)
        recorder.process.wait(timeout=10)
    finally:
        graph.stop()
    assert not (bag_dir / 'metadata.yaml').exists()
    reindex(bag_dir)
    assert (bag_dir / 'metadata.yaml').exists()
    with Reader(bag_dir) as reader:
        assert reader.message_count >= N_MESSAGES
        assert sum(1 for _ in reader.messages()) == reader.message_count
    assert mcap_count(bag_dir) >= N_MESSAGES


WRAPPER = """
mount -t tmpfs -o size={size} tmpfs "$1" || exit 90
disk=$1; out=$2; shift 2
"$@"
status=$?
cp -a "$disk/bag" "$out" 2>/dev/null
exit $status
"""


def reindex(bag_dir: Path) -> None:
    """Run ``ellipsoid-nav bags reindex BAG`` and assert that it succeeded."""
    tool = Path(sys.executable).parent / 'ellipsoid-nav'
    done = subprocess.run([str(tool), 'bags', 'reindex', str(bag_dir)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def namespaces_work() -> bool:
    """Tell whether an unprivileged user + mount namespace with a tmpfs can be made here."""
    if shutil.which('unshare') is None:
        return False
    probe = subprocess.run(['unshare', '--user', '--map-root-user', '--mount', 'sh', '-c',
                            'mount -t tmpfs -o size=64k tmpfs /mnt'], capture_output=True)
    return probe.returncode == 0


def test_full_disk_closes_the_bag_with_one_clear_error(tmp_path, peer):
    if not namespaces_work():
        pytest.skip('no unprivileged user + mount namespaces (unshare) on this machine')
    disk, out = tmp_path / 'disk', tmp_path / 'out'
    disk.mkdir()
    out.mkdir()
    recorder_argv = node_command('bag_recorder', use_sim_time=False, parameters={
        'bag_path': str(disk / 'bag'), 'topics': ['/fault_blob'], 'flush_period_s': 0.2})
    argv = (['unshare', '--user', '--map-root-user', '--mount', 'bash', '-c',
             WRAPPER.format(size=FULL_DISK), 'full_disk', str(disk), str(out)]
            + recorder_argv)
    graph = start_graph(tmp_path / 'logs', use_sim_time=False)
    proc = start_node('bag_recorder_full_disk', argv, graph.env, tmp_path / 'logs')
    pub = peer.node.create_publisher(UInt8MultiArray, '/fault_blob', qos.reliable(10))
    try:
        assert wait_for(lambda: pub.get_subscription_count() > 0, STARTUP_TIMEOUT_S, [proc]), \
            proc.log_tail()

        def publish() -> None:
            pub.publish(UInt8MultiArray(data=os.urandom(BLOB_BYTES)))

        wait_for(lambda: not proc.running, 20.0, every=publish, period_s=0.02)
        running = proc.running
    finally:
        stop_processes([proc], grace_s=3.0)
    log = proc.log_tail(60)
    assert not running, f'the recorder never stopped on a full disk:\n{log}'
    assert proc.returncode is not None and proc.returncode > 0, \
        f'exit code {proc.returncode}:\n{log}'
    assert 'Traceback' not in log, log
    errors = [line for line in log.splitlines() if '[ERROR]' in line or '[FATAL]' in line]
    assert any('space' in line.lower() or 'ENOSPC' in line for line in errors), log
    bag = out / 'bag'
    assert (bag / 'metadata.yaml').exists(), f'no metadata.yaml in {sorted(bag.glob("*"))}'
    with open_bag(bag) as reader:
        assert reader.message_count >= 1
    reindex(bag)
    with Reader(bag) as reader:
        assert reader.message_count >= 1
