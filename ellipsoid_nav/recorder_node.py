"""
``bag_recorder``: record topics into a rosbag2 MCAP bag, like ``ros2 bag record`` (DESIGN §6).

- Topics are discovered, not assumed: a timer looks for each wanted topic in the graph and
  subscribes once a publisher is there, with the type the graph reports.
- Subscriptions are raw (serialized CDR bytes go straight into the bag, no decode/encode) and
  their QoS is adapted to the publishers' offers the way rosbag2 does: reliable only if every
  publisher is reliable, transient local only if every publisher is (so latched ``/goal_pose``
  and ``/sim/outcome`` are recorded even when published before we subscribed).
- The publishers' offered QoS goes into ``offered_qos_profiles`` so ``ros2 bag play`` offers
  the same.
- ``log_time`` is the receive time. By default it is the system (wall) clock, as rosbag2 does,
  so log times increase even when the graph runs on ``/clock``; ``log_time_source: node`` uses
  the node clock instead (sim time with ``use_sim_time``, like ``ros2 bag record
  --use-sim-time``). ``publish_time`` equals ``log_time`` (rclpy gives no send timestamp).
- Callbacks only queue; a timer writes the queue into the bag, which flushes its chunk every
  ``flush_period_s`` so a killed recorder leaves readable data. SIGINT and SIGTERM (rclpy's
  signal handlers shut the context down) end the spin; ``destroy_node`` closes the bag and
  writes ``metadata.yaml``.
- A full disk (a write, flush or close failing with ENOSPC, EFBIG or EDQUOT) stops the
  recording: the bag is closed with what the file holds (the writer cuts a torn tail off),
  ``metadata.yaml`` is written from the file (:func:`ellipsoid_nav.bag.reindex.reindex`, into
  space the writer reserved; the ``.mcap`` is completed too when there is room for a copy), one
  error says so and the process exits with code 1.
"""
from __future__ import annotations

import dataclasses
from datetime import datetime
from functools import partial
import os
from pathlib import Path
import shutil
import sys
import time

from ellipsoid_common.config_io import describe, validate_fields
from ellipsoid_nav.bag import BagFormatError, BagWriter, message_class, qos_profile_to_dict
from ellipsoid_nav.bag.reindex import reindex
from ellipsoid_nav.bag.writer import BagDiskFullError
from ellipsoid_nav.ros_params import declare_config
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DEMO_TOPICS = [
    '/obstacles/points', '/scan', '/odom', '/ellipses', '/ellipses/markers', '/goal_pose',
    '/cmd_force', '/planner/path', '/sim/ground_truth', '/sim/obstacle_states', '/sim/outcome',
    '/clock', '/diagnostics',
]
LOG_TIME_SOURCES = ('system', 'node')
# Disk space held back while recording, freed for metadata.yaml when the disk fills [bytes]
# (the demo's 13 topics need ~10 KiB).
METADATA_RESERVE_BYTES = 64 * 1024


@dataclasses.dataclass
class RecorderConfig:
    """Parameters of ``bag_recorder``."""

    bag_path: str = describe('', 'output bag directory (must not exist or be empty); empty = '
                                 'rosbag2_YYYY_MM_DD-HH_MM_SS in the working directory')
    topics: list[str] = describe(DEMO_TOPICS, 'topics to record; each is subscribed once a '
                                              'publisher appears', nonempty=True, prefix='/')
    flush_period_s: float = describe(1.0, 'write buffered data to disk at least this often, so '
                                          'a killed recorder loses at most this much [s]',
                                          above=0.0)
    discovery_period_s: float = describe(0.5, 'how often to look for wanted topics [s]', above=0.0)
    write_period_s: float = describe(0.05, 'how often queued messages go into the bag [s]',
                                     above=0.0)
    queue_depth: int = describe(100, 'keep-last depth of each recording subscription [messages]',
                                low=1)
    chunk_size_bytes: int = describe(262144, 'MCAP chunk size before compression [bytes]', low=1)
    log_time_source: str = describe('system', "receive-time clock: 'system' (wall, rosbag2's "
                                              "default) or 'node' (node clock, sim time if "
                                              'use_sim_time)', choices=LOG_TIME_SOURCES)

    def validate(self) -> None:
        """Raise ``ValueError`` naming every field outside its rule."""
        validate_fields(self)


def default_bag_path(now: datetime | None = None) -> Path:
    """Return rosbag2's default bag name, ``rosbag2_YYYY_MM_DD-HH_MM_SS``."""
    return Path((now or datetime.now()).strftime('rosbag2_%Y_%m_%d-%H_%M_%S'))


def adapted_qos(offers: list[QoSProfile], depth: int) -> QoSProfile:
    """Return the subscription QoS that matches every offer (rosbag2's adapt_request_to_offers)."""
    reliable = bool(offers) and all(
        o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    transient = bool(offers) and all(
        o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


class BagRecorder(Node):
    """Record the configured topics into one MCAP bag until shut down."""

    def __init__(self) -> None:
        super().__init__('bag_recorder')
        self.config = declare_config(self, RecorderConfig)
        self.bag_path = Path(self.config.bag_path) if self.config.bag_path \
            else default_bag_path()
        self._writer = BagWriter(self.bag_path, chunk_size=self.config.chunk_size_bytes,
                                 flush_every_s=self.config.flush_period_s,
                                 reserve_bytes=METADATA_RESERVE_BYTES)
        self._pending: list[tuple[str, bytes, int]] = []
        self._recorded: dict[str, object] = {}
        self._unusable: set[str] = set()
        self.rejected = 0
        self.disk_full: BagDiskFullError | None = None   # set: recording stopped, exit 1
        self.create_timer(self.config.discovery_period_s, self._discover)
        self.create_timer(self.config.write_period_s, self._write_pending)
        self.create_timer(self.config.flush_period_s, self._flush)
        self.get_logger().info(
            f'recording {len(self.config.topics)} topics into {self.bag_path} '
            f'(log time: {self.config.log_time_source} clock)')

    def _receive_time_ns(self) -> int:
        if self.config.log_time_source == 'node':
            return self.get_clock().now().nanoseconds
        return time.time_ns()

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.disk_full is None:
            self._pending.append((topic, data, self._receive_time_ns()))

    @property
    def stopped(self) -> bool:
        """Tell whether recording stopped on a full disk (the bag is closed then)."""
        return self.disk_full is not None

    def _stop_on_full_disk(self, error: BagDiskFullError) -> None:
        """Keep the first full-disk error, drop the queue and close the bag (logs the error)."""
        if self.disk_full is None:
            self.disk_full = error
            self._pending.clear()
        self.close_bag()

    def _discover(self) -> None:
        """Subscribe to each wanted topic that now has a publisher."""
        try:
            self._subscribe_new_topics()
        except BagDiskFullError as error:    # registering a channel writes to the file
            self._stop_on_full_disk(error)

    def _subscribe_new_topics(self) -> None:
        if self.stopped:
            return
        graph = dict(self.get_topic_names_and_types())
        for topic in self.config.topics:
            if topic in self._recorded or topic in self._unusable or topic not in graph:
                continue
            types = graph[topic]
            if len(types) > 1:
                self.get_logger().warning(f'{topic} has several types {types}; using {types[0]}',
                                          throttle_duration_sec=10.0)
            type_name = types[0]
            cls = message_class(type_name)
            if cls is None:
                self._unusable.add(topic)
                self.get_logger().warning(f'not recording {topic}: type {type_name} is not '
                                          'installed here')
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # only subscribers so far: wait, so the QoS can match the publisher
            offers = [p.qos_profile for p in publishers]
            self._writer.add_topic(topic, type_name, [qos_profile_to_dict(q) for q in offers])
            self._recorded[topic] = self.create_subscription(
                cls, topic, partial(self._on_message, topic),
                adapted_qos(offers, self.config.queue_depth), raw=True)
            self.get_logger().info(f'recording {topic} [{type_name}]')

    def _write_pending(self) -> None:
        """Move queued messages into the bag (the writer flushes every flush_period_s)."""
        try:
            self._write_queue()
        except BagDiskFullError as error:
            self._stop_on_full_disk(error)

    def _write_queue(self) -> None:
        pending, self._pending = self._pending, []
        for topic, data, log_time_ns in pending:
            try:
                self._writer.write(topic, data, log_time_ns)
            except (KeyError, ValueError) as error:
                self.rejected += 1
                self.get_logger().warning(f'dropped a message on {topic}: {error} '
                                          f'({self.rejected} dropped so far)',
                                          throttle_duration_sec=5.0)

    def _flush(self) -> None:
        if self._writer.closed:
            return
        try:
            self._writer.flush()
        except BagDiskFullError as error:
            self._stop_on_full_disk(error)

    def close_bag(self) -> None:
        """Write what is queued, finish the MCAP and write ``metadata.yaml`` (idempotent)."""
        if self._writer.closed:
            return
        if self.disk_full is None:
            try:
                self._write_queue()
            except BagDiskFullError as error:
                self.disk_full = error
        count = self._writer.message_count
        try:
            self._writer.close()
        except BagDiskFullError as error:
            self.disk_full = self.disk_full or error
        # After a signal the context is gone: log without the /rosout publisher.
        logger = rclpy.logging.get_logger(self.get_name())
        if self.disk_full is None:
            logger.info(f'closed {self.bag_path}: {count} messages on '
                        f'{len(self._recorded)} topics')
        else:
            logger.error(self._close_full_bag())

    def _close_full_bag(self) -> str:
        """Write ``metadata.yaml`` of a bag closed on a full disk; return the one error line."""
        cause = os.strerror(self.disk_full.errno)    # e.g. 'No space left on device'
        try:
            count, note = self._metadata_from_file()
        except (BagFormatError, OSError) as error:
            return (f'disk full: recording stopped after {self._writer.message_count} '
                    f'messages, bag at {self.bag_path} closed without metadata.yaml ({cause}; '
                    f'{error}; run "ellipsoid-nav bags reindex {self.bag_path}" once there '
                    'is room)')
        return (f'disk full: recording stopped after {count} messages, bag at '
                f'{self.bag_path} closed ({cause}; {note})')

    def _metadata_from_file(self) -> tuple[int, str]:
        """
        Rebuild ``metadata.yaml`` from the file; complete the ``.mcap`` too if there is room.

        Completing rewrites the file into a copy (which may not fit: then only the metadata).
        Returns the messages the bag holds and a note on the ``.mcap``.
        """
        size = sum(path.stat().st_size for path in self.bag_path.glob('*.mcap'))
        if shutil.disk_usage(self.bag_path).free > 2 * size + METADATA_RESERVE_BYTES:
            try:
                return reindex(self.bag_path).message_count, 'metadata.yaml written'
            except OSError:
                pass             # no room for the copy after all (EFBIG, quota)
        report = reindex(self.bag_path, repair=False)
        return report.message_count, (
            'metadata.yaml written; the .mcap has no summary: ellipsoid_nav reads it, '
            f'for other readers run "ellipsoid-nav bags reindex {self.bag_path}" once there '
            'is room')

    def destroy_node(self) -> None:
        """Close the bag first, so a shutdown by signal still leaves a complete bag."""
        self.close_bag()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """
    Run the recorder until SIGINT/SIGTERM or a full disk; the bag is closed in ``finally``.

    Returns 1 (no traceback) when the parameters are invalid, the bag directory is taken or
    cannot be written, or the disk filled up (the bag is closed with what it holds).
    """
    rclpy.init(args=args)
    node = None
    exit_code = 0
    try:
        node = BagRecorder()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.stopped:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (FileExistsError, ValueError, OSError) as error:
        rclpy.logging.get_logger('bag_recorder').fatal(f'cannot record: {error}')
        exit_code = 1
    finally:
        if node is not None:
            node.destroy_node()
            exit_code = 1 if node.stopped else exit_code
        rclpy.try_shutdown()
    return exit_code


if __name__ == '__main__':
    sys.exit(main())
