"""
Our reader on bags other tools wrote: rosbag2's own MCAP test bags and a real Humble bag.

Data: ``../shared/realdata`` next to the repository (override with ``ELLIPSOID_NAV_REALDATA``);
the tests skip when it is not there. Files are opened read-only.
"""
from __future__ import annotations

import os
from pathlib import Path

from ellipsoid_nav.bag import BagFormatError, open_bag
from nav_msgs.msg import Odometry
import pytest
from sensor_msgs.msg import LaserScan, PointCloud2

REALDATA = Path(os.environ.get('ELLIPSOID_NAV_REALDATA',
                               Path(__file__).resolve().parents[2] / 'shared' / 'realdata'))
ROSBAG2_MCAP = REALDATA / 'rosbag2_test_mcap'
NEATO = REALDATA / 'neato_person_follower'

needs_data = pytest.mark.skipif(not REALDATA.is_dir(), reason=f'no real data at {REALDATA}')


@needs_data
def test_rosbag2_cdr_test_bag_directory() -> None:
    with open_bag(ROSBAG2_MCAP / 'cdr_test') as bag:
        assert bag.storage_identifier == 'mcap' and bag.metadata['version'] == 7
        assert {n: (t.type_name, t.message_count) for n, t in bag.topics.items()} == {
            '/test_topic': ('test_msgs/msg/BasicTypes', 3),
            '/array_topic': ('test_msgs/msg/Arrays', 4)}
        # v7 stored QoS as a string of rmw integers; we report v9 policy names.
        qos = bag.topics['/array_topic'].qos[0]
        assert qos['reliability'] == 'reliable' and qos['durability'] == 'transient_local'
        assert qos['depth'] == 4
        messages = list(bag.messages())
        # test_msgs is not installed here: listed and readable raw, skipped when decoding.
        assert list(bag.deserialized()) == []
        assert bag.missing_types == {'test_msgs/msg/BasicTypes', 'test_msgs/msg/Arrays'}
    assert len(messages) == 7
    times = [m.log_time_ns for m in messages]
    assert times == sorted(times)
    assert times[0] == 1586406456763032325 and times[-1] == 1586406456914169506
    assert all(m.data[:4] == b'\x00\x01\x00\x00' for m in messages)  # CDR little endian


@needs_data
def test_rosbag2_bare_mcap_only_topics() -> None:
    with open_bag(ROSBAG2_MCAP / 'only_topics' / 'only_topics.mcap') as bag:
        assert bag.metadata is None
        assert bag.topics['/parameter_events'].message_count == 7
        assert bag.topics['/rosout'].message_count == 0  # channel without messages, listed
        assert bag.topics['/rosout'].type_description_hash.startswith('RIHS01_')
        decoded = list(bag.deserialized())
    assert len(decoded) == 7
    assert all(topic == '/parameter_events' for topic, _, _ in decoded)
    assert all(type(msg).__name__ == 'ParameterEvent' for _, _, msg in decoded)
    assert all(msg.node for _, _, msg in decoded)


@needs_data
def test_wrong_serialization_format_is_rejected_by_name() -> None:
    with pytest.raises(BagFormatError, match="serialization format 'wrong_format'"):
        open_bag(ROSBAG2_MCAP / 'wrong_rmw_test')
    with pytest.raises(BagFormatError, match='wrong_format'):
        open_bag(ROSBAG2_MCAP / 'wrong_rmw_test' / 'wrong_rmw_test_0.mcap')


@needs_data
def test_neato_humble_sqlite_bag() -> None:
    with open_bag(NEATO) as bag:
        assert bag.storage_identifier == 'sqlite3'
        topics = bag.topics
        assert topics['/projected_stable_scan'].type_name == 'sensor_msgs/msg/PointCloud2'
        assert topics['/projected_stable_scan'].message_count == 138
        # neato2_interfaces is not installed: still listed, with its count.
        assert topics['/bump'].type_name == 'neato2_interfaces/msg/Bump'
        assert topics['/bump'].message_count == 149
        assert bag.message_count == 1587
        wanted = ['/projected_stable_scan', '/scan', '/odom']
        decoded = list(bag.deserialized(wanted))
        all_times = [m.log_time_ns for m in bag.messages()]
    assert all_times == sorted(all_times) and len(all_times) == 1587
    times = [t for _, t, _ in decoded]
    assert times == sorted(times)
    by_topic: dict[str, list] = {name: [] for name in wanted}
    for topic, _, msg in decoded:
        by_topic[topic].append(msg)
    clouds, scans, odoms = by_topic['/projected_stable_scan'], by_topic['/scan'], by_topic['/odom']
    assert len(clouds) == 138 and all(isinstance(c, PointCloud2) for c in clouds)
    assert len(scans) == 138 and all(isinstance(s, LaserScan) for s in scans)
    assert len(odoms) == 149 and all(isinstance(o, Odometry) for o in odoms)
    cloud = clouds[0]
    assert cloud.header.frame_id == 'odom'
    assert {'x', 'y'} <= {f.name for f in cloud.fields}
    assert len(cloud.data) >= cloud.row_step * cloud.height > 0
    assert len(scans[0].ranges) > 0 and scans[0].angle_increment != 0.0
    assert odoms[0].header.frame_id == 'odom'
