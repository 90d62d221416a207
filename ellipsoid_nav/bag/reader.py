"""
Open a rosbag2 bag (a directory, a bare ``.mcap`` or a ``.db3``) and read it in log-time order.

- A bag directory with ``metadata.yaml`` is read through the files it lists; without one (a
  killed recording) through the ``*.mcap`` / ``*.db3`` files it holds.
- Topics come from ``metadata.yaml`` when present, else from the storage files.
- Messages from several files are merged by log time.
- Only CDR is decoded: a bag with any other serialization format is refused at open, naming
  the format (rosbag2's ``wrong_rmw_test`` is such a bag).
- :meth:`Bag.deserialized` turns messages into ROS message objects with rclpy; topics whose
  types are not installed are skipped (once-logged), never fatal, and still listed.
"""
from __future__ import annotations

import heapq
import importlib
import logging
from pathlib import Path
from types import TracebackType
from typing import Any, Iterable, Iterator, Protocol

from ellipsoid_nav.bag import metadata as md
from ellipsoid_nav.bag import schemas
from ellipsoid_nav.bag.mcap_file import McapFile
from ellipsoid_nav.bag.sqlite_reader import SqliteFile
from ellipsoid_nav.bag.values import BagFormatError, BagMessage, TopicInfo

_LOG = logging.getLogger(__name__)
_SUFFIX_STORAGE = {'.mcap': 'mcap', '.db3': 'sqlite3'}


class _StorageFile(Protocol):
    path: Path
    truncated: bool

    def topics(self) -> list[md.TopicRecord]: ...

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]: ...

    def close(self) -> None: ...


def message_class(type_name: str) -> type | None:
    """Return the Python class of ``pkg/msg/Type``, or ``None`` if it is not installed."""
    try:
        package, namespace, name = schemas.split_type_name(type_name)
        module = importlib.import_module(f'{package}.{namespace}')
    except (ValueError, ImportError):
        return None
    cls = getattr(module, name, None)
    return cls if isinstance(cls, type) else None


def _open_storage(path: Path, storage_identifier: str) -> _StorageFile:
    if storage_identifier == 'mcap':
        return McapFile(path)
    if storage_identifier == 'sqlite3':
        return SqliteFile(path)
    raise BagFormatError(f'{path}: storage {storage_identifier!r} is not supported '
                         '(mcap and sqlite3 are)')


class Bag:
    """
    An open bag. Use :func:`open_bag`; close it or use it as a context manager.

    :ivar path: what was opened (directory or file).
    :ivar storage_identifier: ``mcap`` or ``sqlite3``.
    :ivar metadata: the parsed ``rosbag2_bagfile_information`` mapping, or ``None``.
    :ivar topics: topic name -> :class:`TopicInfo` (type, QoS, count), for every topic stored.
    :ivar truncated: some storage file had no summary and ended mid-record (killed writer).
    """

    def __init__(self, path: Path, storage_identifier: str, files: list[Path],
                 metadata: dict[str, Any] | None) -> None:
        self.path = path
        self.storage_identifier = storage_identifier
        self.metadata = metadata
        self._files: list[_StorageFile] = []
        try:
            for file_path in files:
                self._files.append(_open_storage(file_path, storage_identifier))
            self.topics = self._collect_topics()
        except BaseException:
            self.close()
            raise
        self.truncated = any(f.truncated for f in self._files)
        self._missing_types: set[str] = set()

    def _collect_topics(self) -> dict[str, TopicInfo]:
        stored: dict[str, md.TopicRecord] = {}
        for storage in self._files:
            for record in storage.topics():
                if record.name in stored:
                    stored[record.name].message_count += record.message_count
                else:
                    stored[record.name] = record
        listed = md.topic_records(self.metadata) if self.metadata else []
        for record in listed:
            if record.serialization_format != md.SERIALIZATION_CDR:
                raise BagFormatError(
                    f'{self.path}: topic {record.name} uses serialization format '
                    f'{record.serialization_format!r}; only {md.SERIALIZATION_CDR!r} is '
                    'supported')
        topics: dict[str, TopicInfo] = {}
        for record in listed + [r for r in stored.values()
                                if r.name not in {m.name for m in listed}]:
            # Counts from the storage files are the truth (metadata may be stale or absent).
            count = stored[record.name].message_count if record.name in stored else 0
            topics[record.name] = TopicInfo(
                name=record.name, type_name=record.type_name, message_count=count,
                serialization_format=record.serialization_format,
                offered_qos_profiles=record.offered_qos_profiles,
                type_description_hash=record.type_description_hash)
        return topics

    @property
    def files(self) -> list[Path]:
        """Return the storage files, in bag order."""
        return [f.path for f in self._files]

    @property
    def message_count(self) -> int:
        """Total number of stored messages."""
        return sum(t.message_count for t in self.topics.values())

    def time_range_ns(self) -> tuple[int, int] | None:
        """
        Return ``(first, last)`` log time [ns], or ``None`` for an empty bag.

        Reads the metadata when it is there, else scans the messages once.
        """
        if self.metadata and not self.truncated and self.metadata.get('message_count'):
            start = int(self.metadata['starting_time']['nanoseconds_since_epoch'])
            return start, start + int(self.metadata['duration']['nanoseconds'])
        first = last = None
        for message in self.messages():
            first = message.log_time_ns if first is None else first
            last = message.log_time_ns
        return None if first is None else (first, last)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Yield the stored messages of ``topics`` (default: all) in log-time order."""
        selected = None if topics is None else list(topics)
        streams = [storage.messages(selected) for storage in self._files]
        if len(streams) == 1:
            yield from streams[0]
            return
        yield from heapq.merge(*streams, key=lambda m: m.log_time_ns)

    def deserialized(self, topics: Iterable[str] | None = None
                     ) -> Iterator[tuple[str, int, Any]]:
        """
        Yield ``(topic, log_time_ns, ros_message)`` in log-time order.

        Topics whose message type is not installed here are skipped with one warning each.
        """
        from rclpy.serialization import deserialize_message

        classes: dict[str, type | None] = {}
        for message in self.messages(topics):
            if message.type_name not in classes:
                classes[message.type_name] = message_class(message.type_name)
                if classes[message.type_name] is None:
                    self._missing_types.add(message.type_name)
                    _LOG.warning('%s: message type %s is not installed; skipping its topics',
                                 self.path, message.type_name)
            cls = classes[message.type_name]
            if cls is not None:
                yield message.topic, message.log_time_ns, deserialize_message(message.data, cls)

    @property
    def missing_types(self) -> set[str]:
        """Types met by :meth:`deserialized` that are not installed."""
        return set(self._missing_types)

    def close(self) -> None:
        """Close every storage file."""
        for storage in self._files:
            storage.close()

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()


def _resolve_directory(bag_dir: Path) -> tuple[str, list[Path], dict[str, Any] | None]:
    try:
        information = md.read_metadata(bag_dir)
    except ValueError as error:
        raise BagFormatError(str(error)) from error
    if information is not None:
        if information.get('compression_format') or information.get('compression_mode'):
            raise BagFormatError(
                f'{bag_dir}: compressed bags ({information.get("compression_format")!r}, mode '
                f'{information.get("compression_mode")!r}) are not supported')
        storage = str(information.get('storage_identifier', ''))
        files = [bag_dir / p for p in information.get('relative_file_paths') or []]
        # metadata.yaml of very old bags may list paths with the directory prefixed.
        files = [f if f.exists() else bag_dir / f.name for f in files]
        missing = [str(f) for f in files if not f.exists()]
        if missing:
            raise FileNotFoundError(f'{bag_dir}: metadata.yaml lists missing files {missing}')
        return storage, files, information
    for suffix, storage in _SUFFIX_STORAGE.items():
        found = sorted(bag_dir.glob(f'*{suffix}'))
        if found:
            return storage, found, None
    raise BagFormatError(f'{bag_dir}: no metadata.yaml, .mcap or .db3 file')


def open_bag(path: str | Path) -> Bag:
    """
    Open a bag directory, a bare ``.mcap`` or a bare ``.db3``.

    :raises FileNotFoundError: when the path does not exist.
    :raises BagFormatError: for storage, compression or serialization we cannot read.
    """
    path = Path(path)
    if path.is_dir():
        storage, files, information = _resolve_directory(path)
        return Bag(path, storage, files, information)
    if path.is_file():
        storage = _SUFFIX_STORAGE.get(path.suffix)
        if storage is None:
            raise BagFormatError(f'{path}: not a bag (expected a directory, .mcap or .db3)')
        return Bag(path, storage, [path], None)
    raise FileNotFoundError(f'no bag at {path}')
