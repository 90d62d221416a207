"""
Write rosbag2 bags (MCAP storage, metadata v9) that ``ros2 bag``, Foxglove and rosbags open.

A bag is a directory ``<name>/`` holding ``<name>_0.mcap`` and, once closed, ``metadata.yaml``
(DESIGN §6). Messages arrive already CDR-serialized (what a raw subscription or
``rclpy.serialization.serialize_message`` gives), so the writer itself is plain Python.

Crash safety: MCAP chunks are written when they fill up (``chunk_size``) and at least every
``flush_every_s`` seconds of writing (and on :meth:`BagWriter.flush`), so a recording killed with
SIGKILL leaves a file without summary or footer whose flushed chunks the reader still reads.

Full disk: a write, flush or close that fails with ``ENOSPC``, ``EFBIG`` or ``EDQUOT`` raises
:class:`BagDiskFullError` and leaves the writer in its disk-full state. Its MCAP writer then
holds a torn record, so the file is not finished: :meth:`BagWriter.close` closes the stream, cuts
the file back to the end of its last complete record, frees the ``reserve_bytes`` kept for the
metadata and raises :class:`BagDiskFullError` again, without ``metadata.yaml``. The caller
writes it from what the file holds (``ellipsoid_nav.bag.reindex.reindex(bag, repair=False)``,
which the reserved space makes room for).
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
import errno
import logging
import os
from pathlib import Path
import shutil
import time
from types import TracebackType
from typing import Any, BinaryIO, Iterator

from ellipsoid_nav.bag import metadata as md
from ellipsoid_nav.bag import schemas
from mcap.writer import CompressionType, LIBRARY_IDENTIFIER, Writer

_LOG = logging.getLogger(__name__)
PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
LIBRARY = f'ellipsoid_nav bag writer; {LIBRARY_IDENTIFIER}'
# errors that mean "no more room for this file": disk full, file too large, quota exceeded
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EFBIG, errno.EDQUOT})
RESERVE_FILE = '.metadata_reserve'   # in the bag directory while writing, if reserve_bytes
_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE, '': CompressionType.NONE}


class BagDiskFullError(OSError):
    """Writing the bag failed for lack of room (``errno`` is ENOSPC, EFBIG or EDQUOT)."""


@dataclass
class _Channel:
    record: md.TopicRecord
    channel_id: int
    sequence: int = 0


class BagWriter:
    """
    Write one rosbag2 MCAP bag; use as a context manager or call :meth:`close`.

    :param bag_dir: the bag directory to create; it must not exist or be empty.
    :param chunk_size: MCAP chunk size [bytes] before a chunk is compressed and written.
    :param flush_every_s: write the open chunk at least this often while writing [s];
        ``0`` flushes after every message, ``None`` only when a chunk is full.
    :param compression: chunk compression, ``zstd`` (the mcap default), ``lz4`` or ``none``.
    :param ros_distro: written to ``metadata.yaml``.
    :param custom_data: string map stored as ``custom_data`` in ``metadata.yaml``.
    :param overwrite: replace an existing non-empty ``bag_dir``.
    :param reserve_bytes: keep this much disk space in a placeholder file while writing, freed
        on close, so ``metadata.yaml`` can still be written when the disk fills up [bytes].
    """

    def __init__(self, bag_dir: str | Path, chunk_size: int = 256 * 1024,
                 flush_every_s: float | None = 1.0, compression: str = 'zstd',
                 ros_distro: str = 'jazzy', custom_data: dict[str, str] | None = None,
                 overwrite: bool = False, reserve_bytes: int = 0) -> None:
        if chunk_size <= 0:
            raise ValueError(f'chunk_size must be > 0 bytes, got {chunk_size}')
        if flush_every_s is not None and flush_every_s < 0:
            raise ValueError(f'flush_every_s must be >= 0 or None, got {flush_every_s}')
        if compression not in _COMPRESSION:
            raise ValueError(f'compression must be one of {sorted(_COMPRESSION)}')
        if reserve_bytes < 0:
            raise ValueError(f'reserve_bytes must be >= 0, got {reserve_bytes}')
        self.bag_dir = Path(bag_dir)
        self._prepare_directory(overwrite)
        self.file_name = f'{self.bag_dir.name}_0.mcap'
        self.mcap_path = self.bag_dir / self.file_name
        self._flush_every_s = flush_every_s
        self._ros_distro = ros_distro
        self._custom_data = dict(custom_data or {})
        self.disk_full: OSError | None = None   # the write that failed for lack of room
        self._good_bytes = 0                    # file offset after the last complete record
        self._reserve = self.bag_dir / RESERVE_FILE if reserve_bytes else None
        if self._reserve is not None:
            self._reserve.write_bytes(bytes(reserve_bytes))
        self._stream: BinaryIO | None = self._open_stream(self.mcap_path)
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=_COMPRESSION[compression])
        try:
            with self._room_checked():
                self._writer.start(profile=PROFILE, library=LIBRARY)
        except BagDiskFullError:
            self._close_torn()
            raise
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self._count = 0
        self._last_flush = time.monotonic()
        self.closed = False

    def _open_stream(self, path: Path) -> BinaryIO:
        """Open the MCAP file for writing (a buffered binary stream)."""
        return open(path, 'wb')

    @contextmanager
    def _room_checked(self) -> Iterator[None]:
        """
        Turn a full-disk ``OSError`` of the block into :class:`BagDiskFullError`.

        The first one puts the writer in its disk-full state; after a block that succeeded the
        file offset is a record boundary, remembered to cut a torn tail back to.
        """
        try:
            yield
        except BagDiskFullError:
            raise
        except OSError as error:
            if error.errno not in DISK_FULL_ERRNOS:
                raise
            self.disk_full = self.disk_full or error
            raise BagDiskFullError(error.errno, f'{self.mcap_path}: {error.strerror}') \
                from error
        assert self._stream is not None
        self._good_bytes = self._stream.tell()

    def _prepare_directory(self, overwrite: bool) -> None:
        if self.bag_dir.exists():
            if not self.bag_dir.is_dir():
                raise FileExistsError(f'{self.bag_dir} exists and is not a directory')
            if any(self.bag_dir.iterdir()):
                if not overwrite:
                    raise FileExistsError(f'bag directory {self.bag_dir} exists and is not '
                                          'empty (pass overwrite=True to replace it)')
                shutil.rmtree(self.bag_dir)
        self.bag_dir.mkdir(parents=True, exist_ok=True)

    # -- topics ---------------------------------------------------------------------------
    def _schema_id(self, type_name: str) -> int:
        if type_name not in self._schema_ids:
            try:
                encoding, text = SCHEMA_ENCODING, schemas.message_definition(type_name)
            except schemas.DefinitionNotFoundError as error:
                # rosbag2 does the same: an 'unknown' schema, the messages are still stored.
                _LOG.warning('no message definition for %s (%s); schema left empty',
                             type_name, error)
                encoding, text = 'unknown', ''
            with self._room_checked():
                self._schema_ids[type_name] = self._writer.register_schema(
                    name=type_name, encoding=encoding, data=text.encode('utf-8'))
        return self._schema_ids[type_name]

    def add_topic(self, name: str, type_name: str,
                  qos_profiles: list[dict[str, Any]] | None = None,
                  type_description_hash: str | None = None) -> None:
        """
        Register a topic before writing to it.

        :param name: topic name, e.g. ``/odom``.
        :param type_name: ``pkg/msg/Type`` (``pkg/Type`` is accepted and expanded).
        :param qos_profiles: the publishers' offered QoS maps (see :func:`md.make_qos_dict`);
            ``None`` stores an empty list (players then use their default QoS).
        :param type_description_hash: ``RIHS01_…``; ``None`` looks it up in the installed
            interface package.
        :raises ValueError: if the topic exists with another type or the name is bad.
        :raises BagDiskFullError: when the disk is full (the bag can only be closed then).
        """
        self._check_open()
        if not name.startswith('/'):
            raise ValueError(f'topic name must be absolute, got {name!r}')
        type_name = schemas.normalize_type_name(type_name)
        if name in self._channels:
            existing = self._channels[name].record.type_name
            if existing != type_name:
                raise ValueError(f'topic {name} already added with type {existing}')
            return
        if type_description_hash is None:
            type_description_hash = schemas.type_description_hash(type_name)
        profiles = md.normalize_qos(qos_profiles)
        schema_id = self._schema_id(type_name)
        with self._room_checked():
            channel_id = self._writer.register_channel(
                topic=name, message_encoding=MESSAGE_ENCODING, schema_id=schema_id,
                metadata={'offered_qos_profiles': md.dump_qos_string(profiles),
                          'topic_type_hash': type_description_hash})
        record = md.TopicRecord(name=name, type_name=type_name, offered_qos_profiles=profiles,
                                type_description_hash=type_description_hash)
        self._channels[name] = _Channel(record=record, channel_id=channel_id)

    @property
    def topics(self) -> dict[str, str]:
        """Return the registered topics: name -> ``pkg/msg/Type``."""
        return {name: c.record.type_name for name, c in self._channels.items()}

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return self._count

    # -- messages -------------------------------------------------------------------------
    def write(self, topic: str, serialized: bytes | bytearray | memoryview, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """
        Append one serialized (CDR) message.

        :param topic: a topic added with :meth:`add_topic`.
        :param serialized: CDR bytes with the 4-byte encapsulation header.
        :param log_time_ns: receive time [ns since the epoch]; readers order by it.
        :param publish_time_ns: send time [ns]; defaults to ``log_time_ns``.
        :raises KeyError: for a topic that was not added.
        :raises ValueError: for a negative time or data shorter than a CDR header.
        :raises BagDiskFullError: when the disk is full (the bag can only be closed then).
        """
        self._check_open()
        channel = self._channels.get(topic)
        if channel is None:
            raise KeyError(f'topic {topic} was not added to the bag (call add_topic first)')
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        if log_time_ns < 0 or publish_time_ns < 0:
            raise ValueError(f'times must be >= 0 ns, got {log_time_ns}, {publish_time_ns}')
        data = bytes(serialized)
        if len(data) < 4:
            raise ValueError(f'{topic}: {len(data)} bytes is not a CDR message')
        channel.sequence += 1
        with self._room_checked():
            self._writer.add_message(channel_id=channel.channel_id, log_time=log_time_ns,
                                     data=data, publish_time=publish_time_ns,
                                     sequence=channel.sequence & 0xFFFFFFFF)
        channel.record.message_count += 1
        self._count += 1
        self._first_ns = log_time_ns if self._first_ns is None else min(self._first_ns,
                                                                        log_time_ns)
        self._last_ns = log_time_ns if self._last_ns is None else max(self._last_ns, log_time_ns)
        if self._flush_every_s is not None and \
                time.monotonic() - self._last_flush >= self._flush_every_s:
            self.flush()

    def write_message(self, topic: str, msg: Any, log_time_ns: int,
                      publish_time_ns: int | None = None) -> None:
        """Serialize a ROS message with rclpy and write it (adds the topic on first use)."""
        from rclpy.serialization import serialize_message

        if topic not in self._channels:
            module = type(msg).__module__.split('.')[0]
            self.add_topic(topic, f'{module}/msg/{type(msg).__name__}')
        self.write(topic, serialize_message(msg), log_time_ns, publish_time_ns)

    def flush(self) -> None:
        """
        Write the open chunk and its message index to disk (no summary yet).

        :raises BagDiskFullError: when the disk is full (the bag can only be closed then).
        """
        self._check_open()
        with self._room_checked():
            self._writer.flush()
        self._last_flush = time.monotonic()

    # -- closing --------------------------------------------------------------------------
    def _information(self) -> dict[str, Any]:
        first = self._first_ns if self._first_ns is not None else 0
        last = self._last_ns if self._last_ns is not None else first
        files = [md.FileRecord(path=self.file_name, starting_time_ns=first,
                               duration_ns=last - first, message_count=self._count)]
        return md.build_metadata([c.record for c in self._channels.values()], files,
                                 ros_distro=self._ros_distro, custom_data=self._custom_data)

    def close(self) -> Path:
        """
        Finish the MCAP (summary, statistics, indexes) and write ``metadata.yaml``.

        Safe to call twice. Returns the bag directory.

        :raises BagDiskFullError: when the disk is (or became, while finishing) full: the file
            is then closed as it is, cut back to its last complete record, without summary and
            without ``metadata.yaml`` (write it with ``reindex(bag_dir, repair=False)``).
        """
        if self.closed:
            return self.bag_dir
        information = self._information()
        if self.disk_full is None:
            try:
                with self._room_checked():
                    self._writer.add_metadata('rosbag2', {
                        'serialized_metadata': md.dump_serialized_metadata(information)})
                    self._writer.finish()
                    assert self._stream is not None
                    self._stream.flush()
            except BagDiskFullError:
                pass
            except BaseException:
                self._close_stream()
                raise
        if self.disk_full is not None:
            self._close_torn()
            raise BagDiskFullError(self.disk_full.errno,
                                   f'{self.mcap_path}: {self.disk_full.strerror}; closed '
                                   f'without summary and without {md.METADATA_FILE}')
        self._close_stream()
        md.write_metadata(self.bag_dir, information)
        return self.bag_dir

    def _close_stream(self) -> None:
        """Close the file and free the reserved space; the writer is closed after this."""
        try:
            if self._stream is not None:
                self._stream.close()
        finally:
            self._stream = None
            self.closed = True
            if self._reserve is not None:
                self._reserve.unlink(missing_ok=True)

    def _close_torn(self) -> None:
        """Close after a full disk: drop what cannot be written, cut the torn tail off."""
        try:
            self._close_stream()
        except OSError as error:     # the buffered rest has no room either
            _LOG.debug('%s: closing a full file: %s', self.mcap_path, error)
        if self.mcap_path.stat().st_size > self._good_bytes:
            os.truncate(self.mcap_path, self._good_bytes)

    def _check_open(self) -> None:
        if self.closed:
            raise ValueError(f'bag {self.bag_dir} is closed')
        if self.disk_full is not None:
            raise BagDiskFullError(self.disk_full.errno, f'{self.mcap_path}: '
                                   f'{self.disk_full.strerror}; the bag can only be closed')

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        try:
            self.close()
        except BagDiskFullError:
            if exc is None:      # else the error in flight (often this one) tells it
                raise
