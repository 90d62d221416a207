"""
Our bags, read back by two readers we did not write (DESIGN §6).

- ``mcap`` + ``mcap-ros2-support`` decode every message from the schema text alone (so the
  ``ros2msg`` definitions must be complete), as Foxglove does.
- ``rosbags`` opens the bag directory through ``metadata.yaml`` (v9, QoS as a YAML list) and
  decodes with its own Jazzy typestore.
Both must see the same topics, counts, log times and field values as we wrote.
"""
from __future__ import annotations

import array
from pathlib import Path
from typing import Any

from ellipsoid_nav.bag import BagWriter, make_qos_dict, type_description_hash
from geometry_msgs.msg import PoseStamped, WrenchStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray
import yaml

T0 = 1_760_000_000_000_000_000  # [ns]
TOPICS = {
    '/obstacles/points': ('sensor_msgs/msg/PointCloud2', make_qos_dict('best_effort', depth=5)),
    '/odom': ('nav_msgs/msg/Odometry', make_qos_dict('reliable', depth=10)),
    '/ellipses': ('std_msgs/msg/Float64MultiArray', make_qos_dict('reliable', depth=5)),
    '/ellipses/markers': ('visualization_msgs/msg/MarkerArray', make_qos_dict('reliable')),
    '/cmd_force': ('geometry_msgs/msg/WrenchStamped', make_qos_dict('reliable')),
    '/goal_pose': ('geometry_msgs/msg/PoseStamped',
                   make_qos_dict('reliable', 'transient_local', depth=1)),
}


def sample_messages() -> list[tuple[str, Any, int]]:
    """Return a few messages of each demo type with non-default values in nested fields."""
    out: list[tuple[str, Any, int]] = []
    for i in range(4):
        t = T0 + 50_000_000 * i
        cloud = PointCloud2(height=1, width=3, point_step=12, row_step=36, is_dense=True)
        cloud.header.frame_id = 'odom'
        cloud.header.stamp.sec, cloud.header.stamp.nanosec = 1000 + i, 5
        cloud.fields = [PointField(name=n, offset=4 * k, datatype=PointField.FLOAT32, count=1)
                        for k, n in enumerate('xyz')]
        cloud.data = np.arange(9, dtype=np.float32).tobytes()
        out.append(('/obstacles/points', cloud, t))
        odom = Odometry(child_frame_id='base_link')
        odom.header.frame_id = 'odom'
        odom.pose.pose.position.x, odom.pose.pose.orientation.w = 0.25 * i, 1.0
        odom.pose.covariance[0] = 0.01 * (i + 1)
        odom.twist.twist.linear.x = -2.0
        out.append(('/odom', odom, t + 1_000_000))
        table = Float64MultiArray(data=[float(i), 1.5, -3.25, 1e-9])
        table.layout.dim = [MultiArrayDimension(label='ellipses', size=1, stride=4),
                            MultiArrayDimension(label='id,cx,cy,r1', size=4, stride=4)]
        out.append(('/ellipses', table, t + 2_000_000))
        markers = MarkerArray(markers=[Marker(action=Marker.DELETEALL),
                                       Marker(ns='ellipses', id=i, type=Marker.CYLINDER,
                                              text=f'id {i}')])
        markers.markers[1].scale.x = 2.5
        markers.markers[1].color.a = 0.75
        out.append(('/ellipses/markers', markers, t + 3_000_000))
        wrench = WrenchStamped()
        wrench.header.frame_id = 'odom'
        wrench.wrench.force.x, wrench.wrench.force.y = 20.0, -7.5 * i
        out.append(('/cmd_force', wrench, t + 4_000_000))
    goal = PoseStamped()
    goal.header.frame_id = 'odom'
    goal.pose.position.x, goal.pose.position.y = 12.0, -3.0
    out.append(('/goal_pose', goal, T0 - 10))
    return out


def plain(value: Any, template: Any) -> Any:
    """Normalize a decoded message of any library to Python values, guided by the rclpy one."""
    if hasattr(template, 'get_fields_and_field_types'):
        return {name: plain(getattr(value, name), getattr(template, name))
                for name in template.get_fields_and_field_types()}
    if isinstance(template, (list, tuple, array.array, bytes, np.ndarray)):
        items = list(value.tolist() if isinstance(value, np.ndarray) else value)
        templates = list(template)
        if templates and hasattr(templates[0], 'get_fields_and_field_types'):
            return [plain(v, templates[0]) for v in items]
        return [float(v) if isinstance(v, float) else v for v in items]
    if isinstance(value, np.generic):
        return value.item()
    return value


@pytest.fixture(scope='module')
def bag_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp('compat') / 'demo_run'
    with BagWriter(path, chunk_size=4096) as writer:
        for topic, (type_name, qos) in TOPICS.items():
            writer.add_topic(topic, type_name, [qos])
        for topic, msg, log_time in sample_messages():
            writer.write_message(topic, msg, log_time)
    return path


def expected_by_topic() -> dict[str, list[tuple[int, Any]]]:
    grouped: dict[str, list[tuple[int, Any]]] = {}
    for topic, msg, log_time in sample_messages():
        grouped.setdefault(topic, []).append((log_time, msg))
    return grouped


def test_mcap_ros2_decodes_every_message(bag_dir: Path) -> None:
    expected = expected_by_topic()
    decoded: dict[str, list[tuple[int, Any]]] = {}
    with open(bag_dir / 'demo_run_0.mcap', 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        for schema, channel, message, ros_msg in reader.iter_decoded_messages():
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            decoded.setdefault(channel.topic, []).append((message.log_time, ros_msg))
    assert {t: len(v) for t, v in decoded.items()} == {t: len(v) for t, v in expected.items()}
    for topic, items in expected.items():
        for (want_time, want), (got_time, got) in zip(items, decoded[topic]):
            assert got_time == want_time
            assert plain(got, want) == plain(want, want), topic
    assert summary.statistics.message_count == len(sample_messages())
    assert summary.chunk_indexes and all(ci.message_index_offsets for ci in summary.chunk_indexes)
    for channel in summary.channels.values():
        type_name = summary.schemas[channel.schema_id].name
        assert channel.metadata['topic_type_hash'] == type_description_hash(type_name)
        offered = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        assert offered == [TOPICS[channel.topic][1]]


def test_rosbags_reads_the_bag_directory(bag_dir: Path) -> None:
    expected = expected_by_topic()
    typestore = get_typestore(Stores.ROS2_JAZZY)
    decoded: dict[str, list[tuple[int, Any]]] = {}
    with Reader(bag_dir) as reader:
        assert reader.message_count == len(sample_messages())
        connections = {c.topic: c for c in reader.connections}
        assert {t: c.msgtype for t, c in connections.items()} == \
            {t: type_name for t, (type_name, _) in TOPICS.items()}
        for connection, timestamp, raw in reader.messages():
            decoded.setdefault(connection.topic, []).append(
                (timestamp, typestore.deserialize_cdr(raw, connection.msgtype)))
    for topic, items in expected.items():
        assert connections[topic].msgcount == len(items)
        assert len(decoded[topic]) == len(items)
        for (want_time, want), (got_time, got) in zip(items, decoded[topic]):
            assert got_time == want_time
            assert plain(got, want) == plain(want, want), topic
    goal_qos = connections['/goal_pose'].ext.offered_qos_profiles[0]
    assert goal_qos.durability.name == 'TRANSIENT_LOCAL'
    assert goal_qos.reliability.name == 'RELIABLE'
    points_qos = connections['/obstacles/points'].ext.offered_qos_profiles[0]
    assert points_qos.reliability.name == 'BEST_EFFORT' and points_qos.depth == 5
    assert connections['/odom'].digest == type_description_hash('nav_msgs/msg/Odometry')


def test_metadata_has_every_design_field(bag_dir: Path) -> None:
    document = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())
    info = document['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    messages = sample_messages()
    first = min(t for _, _, t in messages)
    last = max(t for _, _, t in messages)
    assert info['starting_time'] == {'nanoseconds_since_epoch': first}
    assert info['duration'] == {'nanoseconds': last - first}
    assert info['message_count'] == len(messages)
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert info['relative_file_paths'] == ['demo_run_0.mcap']
    assert info['files'] == [{'path': 'demo_run_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': first},
                              'duration': {'nanoseconds': last - first},
                              'message_count': len(messages)}]
    assert 'custom_data' in info
    assert info['ros_distro'] == 'jazzy'
    counts = {t: len(v) for t, v in expected_by_topic().items()}
    assert len(info['topics_with_message_count']) == len(TOPICS)
    for entry in info['topics_with_message_count']:
        meta = entry['topic_metadata']
        assert set(meta) == {'name', 'type', 'serialization_format', 'offered_qos_profiles',
                             'type_description_hash'}
        assert meta['type'] == TOPICS[meta['name']][0]
        assert meta['serialization_format'] == 'cdr'
        assert meta['offered_qos_profiles'] == [TOPICS[meta['name']][1]]
        assert meta['type_description_hash'] == type_description_hash(meta['type'])
        assert entry['message_count'] == counts[meta['name']]
