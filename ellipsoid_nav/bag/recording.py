"""
One recording of ``bag_recorder`` without ROS: its parameters, queue and full-disk handling.

- ``log_time`` is the receive time. By default it is the system (wall) clock, as rosbag2 does,
  so log times increase even when the graph runs on ``/clock``; ``log_time_source: node`` uses
  the node clock instead (sim time with ``use_sim_time``, like ``ros2 bag record
  --use-sim-time``). ``publish_time`` equals ``log_time`` (rclpy gives no send timestamp).
- Callbacks only queue (:meth:`Recording.queue`); a timer writes the queue into the bag
  (:meth:`Recording.write_pending`), which flushes its chunk every ``flush_period_s`` so a
  killed recorder leaves readable data. :meth:`Recording.close` writes ``metadata.yaml``.
- A full disk (a write, flush or close failing with ENOSPC, EFBIG or EDQUOT) stops the
  recording: the bag is closed with what the file holds (the writer cuts a torn tail off),
  ``metadata.yaml`` is written from the file (:func:`ellipsoid_nav.bag.reindex.reindex`, into
  space the writer reserved; the ``.mcap`` is completed too when there is room for a copy), one
  error says so and the process exits with code 1.

Methods that may close the bag return the log lines as ``(level, text)`` pairs, so the node
only logs them.
"""
from __future__ import annotations

import dataclasses
from datetime import datetime
import os
from pathlib import Path
import shutil
from typing import Callable

from ellipsoid_common.config_io import describe, validate_fields
from ellipsoid_nav.bag.reindex import reindex
from ellipsoid_nav.bag.values import BagFormatError
from ellipsoid_nav.bag.writer import BagDiskFullError, BagWriter

DEMO_TOPICS = [
    '/obstacles/points', '/scan', '/odom', '/ellipses', '/ellipses/markers', '/goal_pose',
    '/cmd_force', '/cmd_vel', '/planner/path', '/sim/ground_truth', '/sim/obstacle_states',
    '/sim/outcome', '/clock', '/diagnostics',
]
LOG_TIME_SOURCES = ('system', 'node')
# Disk space held back while recording, freed for metadata.yaml when the disk fills [bytes]
# (the demo's 14 topics need ~10 KiB).
METADATA_RESERVE_BYTES = 64 * 1024

LogLine = tuple[str, str]   # (level: 'info' or 'error', text)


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


def _ignore(text: str) -> None:
    """Drop a warning (the default when nobody logs rejected messages)."""


class Recording:
    """
    Own the bag of one recording: queue received messages, write them, close on a full disk.

    :param bag_path: the bag directory to create (must not exist or be empty).
    :param config: chunk size and flush period come from it.
    :param on_rejected: called with a warning for each message the writer rejects (unknown
        topic, bad log time); the node logs it, throttled.
    """

    def __init__(self, bag_path: Path, config: RecorderConfig,
                 on_rejected: Callable[[str], None] = _ignore) -> None:
        self.bag_path = bag_path
        self._writer = BagWriter(bag_path, chunk_size=config.chunk_size_bytes,
                                 flush_every_s=config.flush_period_s,
                                 reserve_bytes=METADATA_RESERVE_BYTES)
        self._on_rejected = on_rejected
        self._pending: list[tuple[str, bytes, int]] = []
        self.topic_count = 0
        self.rejected = 0
        self.disk_full: BagDiskFullError | None = None   # set: recording stopped, exit 1

    @property
    def stopped(self) -> bool:
        """Tell whether recording stopped on a full disk (the bag is closed then)."""
        return self.disk_full is not None

    @property
    def pending(self) -> int:
        """Return how many received messages wait for the next write."""
        return len(self._pending)

    def add_topic(self, topic: str, type_name: str, offered_qos: list[dict]) -> None:
        """Register a topic (writes its channel: may raise :class:`BagDiskFullError`)."""
        self._writer.add_topic(topic, type_name, offered_qos)
        self.topic_count += 1

    def queue(self, topic: str, data: bytes, receive_time_ns: int) -> None:
        """Queue one serialized message with its receive time [ns]; nothing once stopped."""
        if self.disk_full is None:
            self._pending.append((topic, data, receive_time_ns))

    def stop_on_full_disk(self, error: BagDiskFullError) -> list[LogLine]:
        """Keep the first full-disk error, drop the queue and close the bag (logs the error)."""
        if self.disk_full is None:
            self.disk_full = error
            self._pending.clear()
        return self.close()

    def write_pending(self) -> list[LogLine]:
        """Move queued messages into the bag (the writer flushes every flush_period_s)."""
        try:
            self._write_queue()
        except BagDiskFullError as error:
            return self.stop_on_full_disk(error)
        return []

    def _write_queue(self) -> None:
        pending, self._pending = self._pending, []
        for topic, data, log_time_ns in pending:
            try:
                self._writer.write(topic, data, log_time_ns)
            except (KeyError, ValueError) as error:
                self.rejected += 1
                self._on_rejected(f'dropped a message on {topic}: {error} '
                                  f'({self.rejected} dropped so far)')

    def flush(self) -> list[LogLine]:
        """Write the open chunk to disk (nothing once closed)."""
        if self._writer.closed:
            return []
        try:
            self._writer.flush()
        except BagDiskFullError as error:
            return self.stop_on_full_disk(error)
        return []

    def close(self) -> list[LogLine]:
        """Write what is queued, finish the MCAP and write ``metadata.yaml`` (idempotent)."""
        if self._writer.closed:
            return []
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
        if self.disk_full is None:
            return [('info', f'closed {self.bag_path}: {count} messages on '
                             f'{self.topic_count} topics')]
        return [('error', self._close_full_bag())]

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
