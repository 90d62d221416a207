"""
The bag library on its own: write -> close -> reopen -> same messages, same stamps.

Also: the schema text rosbag2 would write, failure paths of the writer, bags whose writer was
killed (a real SIGKILLed process, and files cut at arbitrary bytes), a full disk (a stream that
fails with ENOSPC as the kernel does), and several files merged.
No ROS graph: messages are serialized with ``rclpy.serialization`` only.
"""
from __future__ import annotations

import errno
from pathlib import Path
import shutil

from ellipsoid_nav.bag import (BagFormatError, BagWriter, make_qos_dict, message_definition,
                               open_bag, type_description_hash)
from ellipsoid_nav.bag.metadata import read_metadata
from ellipsoid_nav.bag.reindex import reindex
from ellipsoid_nav.bag.writer import BagDiskFullError, RESERVE_FILE
from ellipsoid_tools import cli
from full_disk import WriterOnAFullDisk
from geometry_msgs.msg import PoseStamped, WrenchStamped
from killed_writer import sigkilled_bag
from nav_msgs.msg import Odometry
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Float64MultiArray, Int32, String

T0 = 1_700_000_000_000_000_000  # [ns]


def make_cloud(i: int) -> PointCloud2:
    cloud = PointCloud2()
    cloud.header.frame_id = 'odom'
    cloud.header.stamp.sec = 100 + i
    cloud.height, cloud.width, cloud.point_step = 1, 2, 12
    cloud.row_step = 24
    cloud.fields = [PointField(name=n, offset=4 * k, datatype=PointField.FLOAT32, count=1)
                    for k, n in enumerate('xyz')]
    cloud.data = bytes((i + k) % 256 for k in range(24))
    return cloud


def make_odom(i: int) -> Odometry:
    odom = Odometry()
    odom.header.frame_id = 'odom'
    odom.child_frame_id = 'base_link'
    odom.header.stamp.nanosec = 1000 * i
    odom.pose.pose.position.x = 0.5 * i
    odom.twist.twist.linear.y = -1.25
    return odom


def written_messages() -> list[tuple[str, object, int]]:
    """(topic, message, log_time_ns), deliberately not in log-time order."""
    out = []
    for i in range(5):
        out.append(('/obstacles/points', make_cloud(i), T0 + 50_000_000 * i))
        out.append(('/odom', make_odom(i), T0 + 50_000_000 * i + 10_000_000))
    out.append(('/ellipses', Float64MultiArray(data=[1.0, 2.0, 3.5]), T0 + 5_000_000))
    wrench = WrenchStamped()
    wrench.wrench.force.x = 3.0
    out.append(('/cmd_force', wrench, T0 + 7_000_000))
    goal = PoseStamped()
    goal.pose.position.x = 9.0
    out.append(('/goal_pose', goal, T0 - 1_000_000))  # earliest, written last
    return out


@pytest.fixture
def bag_dir(tmp_path: Path) -> Path:
    path = tmp_path / 'roundtrip'
    with BagWriter(path, flush_every_s=None) as writer:
        writer.add_topic('/obstacles/points', 'sensor_msgs/msg/PointCloud2',
                         [make_qos_dict('best_effort', depth=5)])
        writer.add_topic('/goal_pose', 'geometry_msgs/PoseStamped',
                         [make_qos_dict('reliable', 'transient_local', depth=1)])
        writer.add_topic('/cmd_force', 'geometry_msgs/msg/WrenchStamped')
        for topic, msg, log_time in written_messages():
            if topic == '/cmd_force':
                writer.write(topic, serialize_message(msg), log_time, publish_time_ns=42)
            else:
                writer.write_message(topic, msg, log_time)
    return path


def test_roundtrip_messages_and_stamps(bag_dir: Path) -> None:
    expected = sorted(written_messages(), key=lambda item: item[2])
    with open_bag(bag_dir) as bag:
        got = list(bag.deserialized())
        raw = list(bag.messages(['/cmd_force']))
    assert [(t, stamp) for t, stamp, _ in got] == [(t, stamp) for t, _, stamp in expected]
    for (_, _, msg), (_, want, _) in zip(got, expected):
        assert msg == want
    assert raw[0].publish_time_ns == 42
    assert raw[0].type_name == 'geometry_msgs/msg/WrenchStamped'
    wrench = next(msg for topic, msg, _ in expected if topic == '/cmd_force')
    # Compare decoded: CDR alignment padding bytes are not zeroed by the serializer.
    assert deserialize_message(raw[0].data, WrenchStamped) == wrench


def test_topics_qos_hashes_and_metadata(bag_dir: Path) -> None:
    with open_bag(bag_dir) as bag:
        topics = bag.topics
        assert bag.message_count == 13
        assert bag.time_range_ns() == (T0 - 1_000_000, T0 + 210_000_000)
    assert {name: t.message_count for name, t in topics.items()} == {
        '/obstacles/points': 5, '/goal_pose': 1, '/odom': 5, '/ellipses': 1, '/cmd_force': 1}
    assert topics['/goal_pose'].type_name == 'geometry_msgs/msg/PoseStamped'
    assert topics['/goal_pose'].qos[0]['durability'] == 'transient_local'
    assert topics['/obstacles/points'].qos[0]['reliability'] == 'best_effort'
    assert topics['/odom'].type_description_hash.startswith('RIHS01_')
    assert topics['/odom'].type_description_hash == type_description_hash('nav_msgs/msg/Odometry')
    information = read_metadata(bag_dir)
    assert information['starting_time']['nanoseconds_since_epoch'] == T0 - 1_000_000
    assert information['duration']['nanoseconds'] == 211_000_000
    assert information['files'][0]['message_count'] == 13
    assert (bag_dir / 'roundtrip_0.mcap').is_file()


def test_bare_mcap_reads_like_the_directory(bag_dir: Path) -> None:
    with open_bag(bag_dir) as whole, open_bag(bag_dir / 'roundtrip_0.mcap') as bare:
        assert list(bare.messages()) == list(whole.messages())
        assert bare.topics['/goal_pose'].qos == whole.topics['/goal_pose'].qos
        assert bare.metadata is None


def test_schema_is_the_full_rosbag2_definition() -> None:
    text = message_definition('sensor_msgs/msg/PointCloud2')
    blocks = text.split('\n' + '=' * 80 + '\n')
    assert blocks[0].startswith('# This message holds a collection of N-dimensional points')
    names = [block.splitlines()[0] for block in blocks[1:]]
    # rosbag2: depth first, dependencies of each level sorted, each type once.
    assert names == ['MSG: sensor_msgs/PointField', 'MSG: std_msgs/Header',
                     'MSG: builtin_interfaces/Time']
    marker_text = message_definition('visualization_msgs/msg/MarkerArray')
    headers = [line for line in marker_text.splitlines() if line.startswith('MSG: ')]
    assert len(headers) == len(set(headers)) and 'MSG: std_msgs/Header' in headers


def test_writer_failure_paths(tmp_path: Path) -> None:
    (tmp_path / 'taken').mkdir()
    (tmp_path / 'taken' / 'file').write_text('x')
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / 'taken')
    writer = BagWriter(tmp_path / 'fresh')
    with pytest.raises(KeyError):
        writer.write('/nowhere', serialize_message(Int32(data=1)), T0)
    with pytest.raises(ValueError):
        writer.add_topic('relative', 'std_msgs/msg/Int32')
    with pytest.raises(ValueError):
        writer.add_topic('/bad_type', 'not a type')
    writer.add_topic('/i', 'std_msgs/msg/Int32')
    with pytest.raises(ValueError):
        writer.add_topic('/i', 'std_msgs/msg/String')
    with pytest.raises(ValueError):
        writer.write('/i', serialize_message(Int32(data=1)), -5)
    writer.close()
    writer.close()  # idempotent
    with pytest.raises(ValueError):
        writer.write('/i', serialize_message(Int32(data=1)), T0)
    with open_bag(tmp_path / 'fresh') as bag:
        assert bag.topics['/i'].message_count == 0 and bag.message_count == 0
        assert bag.time_range_ns() is None
    with pytest.raises(FileNotFoundError):
        open_bag(tmp_path / 'missing')
    with pytest.raises(BagFormatError):
        open_bag(tmp_path / 'taken')


def write_counting_bag(path: Path, count: int, flush_every: int) -> None:
    with BagWriter(path, flush_every_s=None) as writer:
        writer.add_topic('/count', 'std_msgs/msg/Int32')
        for i in range(count):
            writer.write('/count', serialize_message(Int32(data=i)), T0 + i)
            if (i + 1) % flush_every == 0:
                writer.flush()


def read_counts(path: Path) -> list[int]:
    with open_bag(path) as bag:
        return [msg.data for _, _, msg in bag.deserialized()]


def test_file_cut_anywhere_keeps_a_prefix_of_complete_chunks(tmp_path: Path) -> None:
    write_counting_bag(tmp_path / 'full', 100, flush_every=10)
    data = (tmp_path / 'full' / 'full_0.mcap').read_bytes()
    previous = -1
    for fraction in (0.2, 0.45, 0.7, 0.95):
        cut = tmp_path / f'cut_{fraction}'
        cut.mkdir()
        (cut / 'cut_0.mcap').write_bytes(data[:int(len(data) * fraction)])
        counts = read_counts(cut)
        assert counts == list(range(len(counts)))  # a clean prefix, no torn message
        assert len(counts) % 10 == 0 and len(counts) >= previous
        previous = len(counts)
    assert previous >= 80


def test_sigkilled_writer_leaves_readable_messages(tmp_path: Path) -> None:
    bag_dir = tmp_path / 'killed'
    flushed = sigkilled_bag(bag_dir, 300)
    assert not (bag_dir / 'metadata.yaml').exists()
    counts = read_counts(bag_dir)
    assert len(counts) >= flushed
    assert counts == list(range(len(counts)))


def test_files_of_a_directory_are_merged_by_log_time(tmp_path: Path) -> None:
    for name, offset in (('a', 0), ('b', 1)):
        with BagWriter(tmp_path / name) as writer:
            for i in range(5):
                writer.write_message(f'/{name}', Int32(data=10 * i + offset), T0 + 10 * i + offset)
    merged = tmp_path / 'merged'
    merged.mkdir()
    shutil.copy(tmp_path / 'a' / 'a_0.mcap', merged / 'merged_0.mcap')
    shutil.copy(tmp_path / 'b' / 'b_0.mcap', merged / 'merged_1.mcap')
    with open_bag(merged) as bag:
        values = [msg.data for _, _, msg in bag.deserialized()]
        assert set(bag.topics) == {'/a', '/b'}
    assert values == sorted(values) and len(values) == 10


def test_bags_info_command(bag_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(['bags', 'info', str(bag_dir)]) == 0
    out = capsys.readouterr().out
    assert 'Files:             roundtrip_0.mcap' in out
    assert 'Storage id:        mcap' in out and 'ROS Distro:        jazzy' in out
    assert 'Duration:          0.211000000s' in out
    assert 'Messages:          13' in out
    assert 'Topic: /odom | Type: nav_msgs/msg/Odometry | Count: 5 | Serialization Format: cdr' \
        in out
    assert cli.main(['bags', 'info', str(bag_dir / 'missing')]) == 1


def payload(i: int) -> bytes:
    """Return a 500-character std_msgs/String that carries its index."""
    return serialize_message(String(data=f'{i:06d}' + 'x' * 494))


def test_a_full_disk_stops_the_writer_which_closes_what_the_file_holds(tmp_path: Path) -> None:
    bag = tmp_path / 'full'
    writer = WriterOnAFullDisk(bag, room=40_000, chunk_size=4096, flush_every_s=None,
                               compression='none', reserve_bytes=8192)
    writer.add_topic('/s', 'std_msgs/msg/String')
    assert (bag / RESERVE_FILE).stat().st_size == 8192
    written = 0
    with pytest.raises(BagDiskFullError) as failure:
        for written in range(1000):
            writer.write('/s', payload(written), T0 + written)
    assert failure.value.errno == errno.ENOSPC and writer.disk_full is not None
    assert 40 < written < 100
    with pytest.raises(BagDiskFullError, match='can only be closed'):
        writer.write('/s', payload(written), T0 + written)     # no write into a torn file
    with pytest.raises(BagDiskFullError, match='without metadata.yaml'):
        writer.close()
    assert writer.closed and not (bag / 'metadata.yaml').exists()
    assert not (bag / RESERVE_FILE).exists()                    # its room is for the metadata
    assert writer.mcap_path.stat().st_size <= 40_000
    writer.close()                                              # closed: nothing more to do
    report = reindex(bag, repair=False)
    assert 0 < report.message_count < written
    with open_bag(bag) as reread:
        values = [m.data for _, _, m in reread.deserialized()]
    assert values == [f'{i:06d}' + 'x' * 494 for i in range(report.message_count)]


def test_a_disk_that_fills_while_closing_still_leaves_a_bag_to_reindex(tmp_path: Path) -> None:
    bag = tmp_path / 'closing'
    with pytest.raises(BagDiskFullError, match='without metadata.yaml'):
        with WriterOnAFullDisk(bag, room=300) as writer:
            writer.add_topic('/s', 'std_msgs/msg/String')
            for i in range(3):                                  # all still in memory
                writer.write('/s', payload(i), T0 + i)
    # 300 bytes reached the disk, but the only complete record is the header: cut back to it
    assert writer.closed and 0 < writer.mcap_path.stat().st_size < 300
    assert reindex(bag, repair=False).message_count == 0
    assert read_metadata(bag)['message_count'] == 0


def test_the_reserve_is_freed_when_a_bag_closes(tmp_path: Path) -> None:
    with BagWriter(tmp_path / 'reserved', reserve_bytes=4096) as writer:
        writer.add_topic('/i', 'std_msgs/msg/Int32')
        writer.write('/i', serialize_message(Int32(data=1)), T0)
        assert (tmp_path / 'reserved' / RESERVE_FILE).exists()
    assert sorted(p.name for p in (tmp_path / 'reserved').iterdir()) == [
        'metadata.yaml', 'reserved_0.mcap']
