"""
Read one rosbag2 ``sqlite3`` storage file (``.db3``), the Foxy..Iron default.

Tables: ``topics(id, name, type, serialization_format, offered_qos_profiles
[, type_description_hash])`` and ``messages(id, topic_id, timestamp, data)``; ``timestamp`` is
the receive time [ns]. The file is opened read-only and immutable, so bags on read-only media
(and shared real data) are never touched.
"""
from __future__ import annotations

from pathlib import Path
import sqlite3
from typing import Iterable, Iterator
from urllib.parse import quote

from ellipsoid_nav.bag import metadata as md
from ellipsoid_nav.bag.values import BagFormatError, BagMessage


class SqliteFile:
    """
    One ``.db3`` of a bag: its topics and its messages in log-time order.

    :raises BagFormatError: for a file that is not a rosbag2 database, or a topic whose
        serialization format is not ``cdr``.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.truncated = False
        uri = f'file:{quote(str(self.path.resolve()))}?mode=ro&immutable=1'
        self._db = sqlite3.connect(uri, uri=True)
        try:
            self._topics = self._read_topics()
        except sqlite3.DatabaseError as error:
            self._db.close()
            raise BagFormatError(f'{self.path}: not a rosbag2 sqlite3 bag ({error})') from error
        for record in self._topics.values():
            if record.serialization_format != md.SERIALIZATION_CDR:
                self._db.close()
                raise BagFormatError(
                    f'{self.path}: topic {record.name} uses serialization format '
                    f'{record.serialization_format!r}; only {md.SERIALIZATION_CDR!r} is '
                    'supported')

    def _read_topics(self) -> dict[int, md.TopicRecord]:
        columns = {row[1] for row in self._db.execute('PRAGMA table_info(topics)')}
        wanted = ['id', 'name', 'type', 'serialization_format']
        wanted += [c for c in ('offered_qos_profiles', 'type_description_hash') if c in columns]
        rows = self._db.execute(f'SELECT {", ".join(wanted)} FROM topics ORDER BY id')
        counts = dict(self._db.execute(
            'SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id'))
        topics = {}
        for row in rows:
            values = dict(zip(wanted, row))
            try:
                qos = md.normalize_qos(values.get('offered_qos_profiles'))
            except ValueError:
                qos = []
            topics[values['id']] = md.TopicRecord(
                name=values['name'], type_name=values['type'], offered_qos_profiles=qos,
                type_description_hash=values.get('type_description_hash') or '',
                serialization_format=values['serialization_format'],
                message_count=int(counts.get(values['id'], 0)))
        return topics

    def topics(self) -> list[md.TopicRecord]:
        """Return one record per topic with its message count."""
        return list(self._topics.values())

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Yield messages ordered by timestamp, then by insertion order."""
        wanted = None if topics is None else set(topics)
        ids = [tid for tid, record in self._topics.items()
               if wanted is None or record.name in wanted]
        if not ids:
            return
        marks = ', '.join('?' for _ in ids)
        query = (f'SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) '
                 'ORDER BY timestamp, id')
        for topic_id, timestamp, data in self._db.execute(query, ids):
            record = self._topics[topic_id]
            yield BagMessage(topic=record.name, type_name=record.type_name,
                             log_time_ns=int(timestamp), data=bytes(data),
                             publish_time_ns=int(timestamp))

    def close(self) -> None:
        """Close the database."""
        self._db.close()
