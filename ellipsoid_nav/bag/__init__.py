"""
rosbag2-compatible bags (DESIGN §6): MCAP writer, and a reader for MCAP and sqlite3 bags.

Writing::

    with BagWriter(Path('bags/run')) as bag:
        bag.add_topic('/odom', 'nav_msgs/msg/Odometry', [make_qos_dict('reliable')])
        bag.write('/odom', serialize_message(odom), log_time_ns)

Reading::

    with open_bag('bags/run') as bag:          # directory, bare .mcap, or Humble .db3
        for topic, log_time_ns, msg in bag.deserialized(['/odom']):
            ...

Only the convenience paths (``write_message``, ``deserialized``) import rclpy.
"""
from ellipsoid_nav.bag.metadata import (INFINITE_DURATION, make_qos_dict, normalize_qos,
                                        qos_profile_to_dict)
from ellipsoid_nav.bag.reader import Bag, message_class, open_bag
from ellipsoid_nav.bag.schemas import (DefinitionNotFoundError, message_definition,
                                       type_description_hash)
from ellipsoid_nav.bag.values import BagFormatError, BagMessage, TopicInfo
from ellipsoid_nav.bag.writer import BagWriter

__all__ = [
    'Bag', 'BagFormatError', 'BagMessage', 'BagWriter', 'DefinitionNotFoundError',
    'INFINITE_DURATION', 'TopicInfo', 'make_qos_dict', 'message_class', 'message_definition',
    'normalize_qos', 'open_bag', 'qos_profile_to_dict', 'type_description_hash',
]
