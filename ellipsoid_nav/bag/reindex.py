"""
Rebuild a bag that its recorder could not close, like ``ros2 bag reindex``.

A recorder killed with SIGKILL (or stopped by a full disk) leaves ``<name>_0.mcap`` without its
summary and footer, and no ``metadata.yaml``. rosbags then refuses the directory and ``mcap``'s
default reader finds no message, although every flushed chunk is intact. :func:`reindex`

1. rewrites each ``.mcap`` that has no footer into a complete one (same schemas, channels with
   their QoS metadata, every message the torn file still holds, in log-time order, with summary,
   statistics and indexes), through a temporary file renamed over the original, so a second
   failure leaves the old file as it was;
2. writes ``metadata.yaml`` (version 9) from what the files hold: topics with their types, QoS
   and type hashes, message counts per topic and per file, start and duration.

A bag that is already complete gets the same ``metadata.yaml`` its writer wrote (message counts,
times and topics), so reindexing is safe to run on any bag.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path

from ellipsoid_nav.bag import metadata as md
from ellipsoid_nav.bag.mcap_file import has_footer, McapFile
from ellipsoid_nav.bag.values import BagFormatError
from ellipsoid_nav.bag.writer import LIBRARY, PROFILE
from mcap.writer import CompressionType, Writer

_CHUNK_SIZE = 256 * 1024   # [bytes], as BagWriter writes


@dataclass
class ReindexReport:
    """What :func:`reindex` found and did."""

    bag_dir: Path
    files: list[str] = field(default_factory=list)         # the .mcap files, in bag order
    repaired: list[str] = field(default_factory=list)      # rewritten: they had no footer
    message_count: int = 0
    topics: dict[str, int] = field(default_factory=dict)   # topic -> messages

    def summary(self) -> str:
        """Return one line for a person: files, repairs, messages, topics."""
        repaired = f', rewrote {", ".join(self.repaired)} (no footer)' if self.repaired else ''
        return (f'{self.bag_dir}: metadata.yaml rebuilt from {len(self.files)} file(s){repaired}; '
                f'{self.message_count} messages on {len(self.topics)} topics')


def reindex(bag_dir: str | Path, repair: bool = True) -> ReindexReport:
    """
    Rebuild ``metadata.yaml`` of an MCAP bag directory and, with ``repair``, complete its files.

    :param bag_dir: the bag directory holding one or more ``.mcap`` files.
    :param repair: rewrite files that have no footer (else only the metadata is rebuilt).
    :raises BagFormatError: when the directory holds no ``.mcap`` file or one is not MCAP.
    """
    bag_dir = Path(bag_dir)
    paths = sorted(bag_dir.glob('*.mcap'), key=_file_index)
    if not paths:
        raise BagFormatError(f'{bag_dir}: no .mcap file to reindex')
    report = ReindexReport(bag_dir=bag_dir)
    topics: dict[str, md.TopicRecord] = {}
    files = []
    for path in paths:
        if repair and not has_footer(path):
            rewrite_complete(path)
            report.repaired.append(path.name)
        record = _index_file(path, topics)
        files.append(record)
        report.files.append(path.name)
    information = md.build_metadata(topics.values(), files)
    md.write_metadata(bag_dir, information)
    report.message_count = information['message_count']
    report.topics = {name: t.message_count for name, t in topics.items()}
    return report


def _file_index(path: Path) -> tuple[int, str]:
    """Order ``name_0.mcap, name_1.mcap, ..., name_10.mcap`` by their split number."""
    stem, _, number = path.stem.rpartition('_')
    return (int(number), stem) if number.isdigit() else (-1, path.stem)


def _index_file(path: Path, topics: dict[str, md.TopicRecord]) -> md.FileRecord:
    """Add one file's topics and counts to ``topics``; return its file record."""
    mcap = McapFile(path)
    try:
        times = [message.log_time for message in mcap.records()]
        for record in mcap.topics():
            known = topics.get(record.name)
            if known is None:
                topics[record.name] = record
            else:
                known.message_count += record.message_count
    finally:
        mcap.close()
    first = min(times, default=0)
    return md.FileRecord(path=path.name, starting_time_ns=first,
                         duration_ns=max(times, default=first) - first,
                         message_count=len(times))


def rewrite_complete(path: Path) -> None:
    """
    Rewrite a torn ``.mcap`` as a complete file with summary and footer, in place.

    Written to ``<file>.reindex.tmp`` and renamed over the original only once complete and on
    disk, so an interrupted rewrite loses nothing.
    """
    source = McapFile(path)
    temporary = path.with_name(path.name + '.reindex.tmp')
    try:
        with open(temporary, 'wb') as stream:
            writer = Writer(stream, chunk_size=_CHUNK_SIZE, compression=CompressionType.ZSTD)
            writer.start(profile=PROFILE, library=LIBRARY)
            schema_ids = {old: writer.register_schema(name=s.name, encoding=s.encoding,
                                                      data=s.data)
                          for old, s in source.schemas.items()}
            channel_ids = {old: writer.register_channel(
                topic=c.topic, message_encoding=c.message_encoding,
                schema_id=schema_ids.get(c.schema_id, 0), metadata=dict(c.metadata))
                for old, c in source.channels.items()}
            for message in source.records():
                writer.add_message(channel_id=channel_ids[message.channel_id],
                                   log_time=message.log_time, data=message.data,
                                   publish_time=message.publish_time,
                                   sequence=message.sequence)
            writer.finish()
            stream.flush()
            os.fsync(stream.fileno())
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    finally:
        source.close()
    os.replace(temporary, path)
