"""
``Recording``, the ROS-free part of ``bag_recorder``: queue, rejected messages, full disk.

No ROS at all: messages are hand-made CDR bytes, and the full disk is a stream that fails with
ENOSPC as the kernel does (as in ``test_bag_writer_reader.py``).
"""
from __future__ import annotations

from collections import namedtuple
import errno
from functools import partial
import os
from pathlib import Path
import struct

from ellipsoid_nav.bag import open_bag
from ellipsoid_nav.bag import recording as recording_module
from ellipsoid_nav.bag.metadata import read_metadata
from ellipsoid_nav.bag.recording import LogLine, RecorderConfig, Recording
from full_disk import WriterOnAFullDisk
import pytest

T0 = 1_700_000_000_000_000_000  # [ns]
STRING = 'std_msgs/msg/String'
ENOSPC_TEXT = os.strerror(errno.ENOSPC)


def cdr_string(text: str) -> bytes:
    """Return a std_msgs/String as CDR (little-endian header, length with the NUL, text)."""
    raw = text.encode()
    return b'\x00\x01\x00\x00' + struct.pack('<I', len(raw) + 1) + raw + b'\x00'


def small_config() -> RecorderConfig:
    """Return a config with small chunks and no timed flush, so the disk fills early."""
    return RecorderConfig(chunk_size_bytes=4096, flush_period_s=3600.0)


def test_queued_messages_are_written_and_counted_on_close(tmp_path: Path) -> None:
    recording = Recording(tmp_path / 'bag', RecorderConfig())
    recording.add_topic('/s', STRING, [])
    for i in range(3):
        recording.queue('/s', cdr_string(f'm{i}'), T0 + i)
    assert recording.pending == 3
    assert recording.write_pending() == [] and recording.pending == 0
    recording.queue('/s', cdr_string('last'), T0 + 3)          # written by close
    assert recording.flush() == []
    assert recording.close() == [('info', f'closed {tmp_path / "bag"}: 4 messages on 1 topics')]
    assert recording.close() == [] and recording.flush() == []  # closed: nothing more to do
    assert not recording.stopped and recording.rejected == 0
    assert read_metadata(tmp_path / 'bag')['message_count'] == 4
    with open_bag(tmp_path / 'bag') as bag:
        assert [m.log_time_ns for m in bag.messages()] == [T0, T0 + 1, T0 + 2, T0 + 3]


def test_rejected_messages_are_counted_and_reported_through_the_callback(
        tmp_path: Path) -> None:
    warnings: list[str] = []
    recording = Recording(tmp_path / 'bag', RecorderConfig(), warnings.append)
    recording.add_topic('/s', STRING, [])
    recording.queue('/unknown', cdr_string('a'), T0)            # KeyError
    recording.queue('/s', cdr_string('b'), -1)                  # ValueError: negative time
    recording.queue('/s', b'\x00', T0)                          # ValueError: no CDR header
    recording.queue('/s', cdr_string('kept'), T0 + 1)
    assert recording.write_pending() == []
    assert recording.rejected == 3 and len(warnings) == 3
    assert warnings[0].startswith('dropped a message on /unknown: ')
    assert warnings[2].endswith('(3 dropped so far)')
    assert recording.close()[0][0] == 'info'
    assert read_metadata(tmp_path / 'bag')['message_count'] == 1


def fill_the_disk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                  ) -> tuple[Recording, int, list[LogLine]]:
    """Record into a 40 kB disk until it is full; return the recording, messages queued, log."""
    monkeypatch.setattr(recording_module, 'BagWriter', partial(WriterOnAFullDisk, room=40_000))
    recording = Recording(tmp_path / 'full', small_config())
    recording.add_topic('/s', STRING, [])
    for queued in range(1, 1000):
        recording.queue('/s', cdr_string(f'{queued:06d}' + 'x' * 494), T0 + queued)
        lines = recording.write_pending()
        if lines:
            return recording, queued, lines
    raise AssertionError('the disk never filled')


def test_a_full_disk_stops_the_recording_and_closes_the_bag(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    recording, queued, lines = fill_the_disk(tmp_path, monkeypatch)
    assert recording.stopped and recording.disk_full.errno == errno.ENOSPC
    [(level, text)] = lines
    assert level == 'error'
    assert text.startswith('disk full: recording stopped after ')
    assert text.endswith(f'bag at {tmp_path / "full"} closed ({ENOSPC_TEXT}; '
                         'metadata.yaml written)')
    count = read_metadata(tmp_path / 'full')['message_count']
    assert 0 < count < queued and f'after {count} messages' in text
    first = recording.disk_full
    recording.queue('/s', cdr_string('late'), T0)               # stopped: not queued
    assert recording.pending == 0
    assert recording.write_pending() == [] and recording.flush() == []
    assert recording.close() == [] and recording.disk_full is first


def test_without_room_for_a_copy_only_the_metadata_is_written(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    usage = namedtuple('usage', 'total used free')
    monkeypatch.setattr(recording_module.shutil, 'disk_usage', lambda path: usage(0, 0, 0))
    recording, _, [(level, text)] = fill_the_disk(tmp_path, monkeypatch)
    assert level == 'error' and 'the .mcap has no summary: ellipsoid_nav reads it' in text
    assert f'run "ellipsoid-nav bags reindex {tmp_path / "full"}" once there is room' in text
    assert read_metadata(tmp_path / 'full')['message_count'] > 0
