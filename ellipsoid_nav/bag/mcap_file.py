"""
Read one rosbag2 MCAP file, complete or cut short by a crash.

A file closed properly ends with a summary and footer: we read it with ``mcap``'s seeking reader
(indexes, log-time order without loading everything). A file whose recorder was killed has no
footer: we stream through it record by record, keep every message of every complete chunk,
stop quietly at the torn tail and sort by log time.
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Iterable, Iterator

from ellipsoid_nav.bag import metadata as md
from ellipsoid_nav.bag.values import BagFormatError, BagMessage
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

_LOG = logging.getLogger(__name__)
MCAP_MAGIC = b'\x89MCAP0\r\n'


def has_footer(path: Path) -> bool:
    """Return True when the file ends with the MCAP magic (it was closed properly)."""
    size = path.stat().st_size
    if size < 2 * len(MCAP_MAGIC):
        return False
    with open(path, 'rb') as stream:
        stream.seek(-len(MCAP_MAGIC), 2)
        return stream.read() == MCAP_MAGIC


class McapFile:
    """
    One ``.mcap`` of a bag: its topics and its messages in log-time order.

    :param path: the ``.mcap`` file.
    :raises BagFormatError: for a file that is not MCAP, not the ``ros2`` profile, or holds a
        channel whose message encoding is not ``cdr``.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.truncated = False
        self._stream = open(self.path, 'rb')
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._counts: dict[int, int] = {}
        self._scanned: list[Message] | None = None
        self._reader: SeekingReader | None = None
        try:
            self._check_header()
            if has_footer(self.path):
                self._load_summary()
            else:
                self._scan()
        except BaseException:
            self._stream.close()
            raise
        self._check_encodings()

    def _check_header(self) -> None:
        self._stream.seek(0)
        try:
            header = next(StreamReader(self._stream, skip_magic=False).records)
        except Exception as error:  # noqa: BLE001 - any parse failure means "not MCAP"
            raise BagFormatError(f'{self.path}: not an MCAP file ({error})') from error
        profile = getattr(header, 'profile', None)
        if profile != 'ros2':
            raise BagFormatError(f'{self.path}: MCAP profile {profile!r}, expected ros2')

    def _load_summary(self) -> None:
        self._stream.seek(0)
        reader = SeekingReader(self._stream)
        try:
            summary = reader.get_summary()
        except Exception as error:  # noqa: BLE001 - a damaged summary: fall back to a scan
            _LOG.warning('%s: unreadable summary (%s); scanning the file', self.path, error)
            summary = None
        if summary is None or summary.statistics is None:
            self._scan()
            return
        self._reader = reader
        self._schemas = dict(summary.schemas)
        self._channels = dict(summary.channels)
        self._counts = {cid: summary.statistics.channel_message_counts.get(cid, 0)
                        for cid in self._channels}

    def _scan(self) -> None:
        """Read records front to back; a torn tail (killed writer) ends the scan, not the read."""
        self._stream.seek(0)
        messages: list[Message] = []
        try:
            for record in StreamReader(self._stream, skip_magic=False).records:
                if isinstance(record, Schema):
                    self._schemas[record.id] = record
                elif isinstance(record, Channel):
                    self._channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
        except Exception as error:  # noqa: BLE001 - EOF inside a record, garbage after a crash
            self.truncated = True
            _LOG.info('%s: stopped at a truncated tail (%s: %s)', self.path,
                      type(error).__name__, error)
        messages = [m for m in messages if m.channel_id in self._channels]
        messages.sort(key=lambda m: m.log_time)
        self._scanned = messages
        self._counts = dict.fromkeys(self._channels, 0)
        for message in messages:
            self._counts[message.channel_id] += 1

    def _check_encodings(self) -> None:
        for channel in self._channels.values():
            if channel.message_encoding != md.SERIALIZATION_CDR:
                raise BagFormatError(
                    f'{self.path}: topic {channel.topic} uses serialization format '
                    f'{channel.message_encoding!r}; only {md.SERIALIZATION_CDR!r} is supported')

    def type_name(self, channel: Channel) -> str:
        """Return the ``pkg/msg/Type`` of a channel (its schema's name)."""
        schema = self._schemas.get(channel.schema_id)
        return schema.name if schema is not None else ''

    def topics(self) -> list[md.TopicRecord]:
        """Return one record per channel: type, QoS and hash from channel metadata, count."""
        records: dict[str, md.TopicRecord] = {}
        for cid, channel in sorted(self._channels.items()):
            try:
                qos = md.normalize_qos(channel.metadata.get('offered_qos_profiles'))
            except ValueError:
                qos = []
            if channel.topic in records:  # same topic on two channels: add the counts
                records[channel.topic].message_count += self._counts.get(cid, 0)
                continue
            records[channel.topic] = md.TopicRecord(
                name=channel.topic, type_name=self.type_name(channel), offered_qos_profiles=qos,
                type_description_hash=channel.metadata.get('topic_type_hash', ''),
                serialization_format=channel.message_encoding,
                message_count=self._counts.get(cid, 0))
        return list(records.values())

    @property
    def schemas(self) -> dict[int, Schema]:
        """Return the file's schema records by id (a copy)."""
        return dict(self._schemas)

    @property
    def channels(self) -> dict[int, Channel]:
        """Return the file's channel records by id (a copy)."""
        return dict(self._channels)

    def records(self) -> Iterator[Message]:
        """Yield the raw MCAP message records in log-time order (to rewrite or index a file)."""
        if self._scanned is not None:
            yield from self._scanned
            return
        assert self._reader is not None
        for _, _, message in self._reader.iter_messages(log_time_order=True):
            yield message

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Yield messages in log-time order (file order among equal times)."""
        wanted = None if topics is None else set(topics)
        if self._scanned is not None:
            for message in self._scanned:
                channel = self._channels[message.channel_id]
                if wanted is None or channel.topic in wanted:
                    yield self._bag_message(channel, message)
            return
        assert self._reader is not None
        selected = None if wanted is None else sorted(wanted)
        for _, channel, message in self._reader.iter_messages(topics=selected,
                                                              log_time_order=True):
            yield self._bag_message(channel, message)

    def _bag_message(self, channel: Channel, message: Message) -> BagMessage:
        return BagMessage(topic=channel.topic, type_name=self.type_name(channel),
                          log_time_ns=message.log_time, data=bytes(message.data),
                          publish_time_ns=message.publish_time)

    def close(self) -> None:
        """Close the file."""
        self._stream.close()
