"""
``reindex`` makes a SIGKILLed recording readable by the readers we did not write.

A writer process is killed with SIGKILL after it flushed some chunks: its bag has no
``metadata.yaml`` and its MCAP no footer. Before reindexing, rosbags refuses the directory
and mcap's default reader yields no message (it raises at the torn tail): checked, so the
test shows what it repairs. After it, both read every flushed message, in order, QoS kept.
``ellipsoid-nav bags reindex BAG`` does the same from the command line.
"""
from __future__ import annotations

from pathlib import Path
import subprocess
import sys

from ellipsoid_nav.bag import BagWriter, make_qos_dict, open_bag
from ellipsoid_nav.bag import metadata as md
from ellipsoid_nav.bag.mcap_file import has_footer
from ellipsoid_nav.bag.reindex import reindex
from killed_writer import sigkilled_bag
from mcap.reader import make_reader
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader
from std_msgs.msg import Int32

T0 = 1_000_000_000   # [ns]


@pytest.fixture()
def killed_bag(tmp_path: Path) -> tuple[Path, int]:
    """Return a bag whose writer was SIGKILLed and how many /count messages it had flushed."""
    bag_dir = tmp_path / 'killed'
    return bag_dir, sigkilled_bag(bag_dir, 200, other_topic=True)


def _mcap_counts(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    with open(path, 'rb') as stream:
        for _, channel, _ in make_reader(stream).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_a_killed_bag_is_unreadable_by_rosbags_and_mcap_before_reindex(killed_bag):
    bag_dir, _ = killed_bag
    mcap_path = bag_dir / 'killed_0.mcap'
    assert not (bag_dir / md.METADATA_FILE).exists() and not has_footer(mcap_path)
    with pytest.raises(Exception):
        with Reader(bag_dir):
            pass
    try:
        seen = sum(_mcap_counts(mcap_path).values())
    except Exception:   # noqa: B902 - today mcap raises on the torn tail (RecordLengthLimit...)
        seen = 0
    assert seen == 0


def test_after_reindex_rosbags_and_mcap_read_every_flushed_message(killed_bag):
    bag_dir, flushed = killed_bag
    report = reindex(bag_dir)
    assert report.repaired == ['killed_0.mcap'] and report.files == ['killed_0.mcap']
    assert has_footer(bag_dir / 'killed_0.mcap')
    assert report.topics['/count'] >= flushed
    counts = _mcap_counts(bag_dir / 'killed_0.mcap')
    assert counts == report.topics
    with Reader(bag_dir) as reader:
        assert reader.message_count == report.message_count == sum(counts.values())
        values = [deserialize_message(raw, Int32).data for c, _, raw in reader.messages()
                  if c.topic == '/count']
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert values == list(range(len(values)))
    assert qos['/count'][0].reliability.name == 'BEST_EFFORT' and qos['/count'][0].depth == 5
    with open_bag(bag_dir) as bag:
        assert bag.message_count == report.message_count
    assert 'rebuilt from 1 file(s)' in report.summary()


def test_reindex_of_a_complete_bag_rebuilds_the_metadata_its_writer_wrote(tmp_path: Path):
    bag_dir = tmp_path / 'complete'
    with BagWriter(bag_dir) as writer:
        writer.add_topic('/a', 'std_msgs/msg/Int32', [make_qos_dict('reliable', depth=7)])
        for i in range(30):
            writer.write('/a', serialize_message(Int32(data=i)), T0 + 10 * i)
    written = md.read_metadata(bag_dir)
    (bag_dir / md.METADATA_FILE).unlink()
    report = reindex(bag_dir)
    assert report.repaired == []
    rebuilt = md.read_metadata(bag_dir)
    for key in ('message_count', 'starting_time', 'duration', 'files', 'relative_file_paths',
                'topics_with_message_count', 'storage_identifier', 'version'):
        assert rebuilt[key] == written[key], key


def test_a_directory_without_mcap_is_refused(tmp_path: Path):
    with pytest.raises(ValueError, match='no .mcap file'):
        reindex(tmp_path)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    """Run ``ellipsoid-nav`` as a user would (the console script, else ``-m``)."""
    script = Path(sys.executable).parent / 'ellipsoid-nav'
    program = ([str(script)] if script.exists()
               else [sys.executable, '-m', 'ellipsoid_tools.cli'])
    return subprocess.run(program + list(args), capture_output=True, text=True, timeout=120)


def test_the_cli_reindexes_a_killed_bag_for_rosbags(killed_bag):
    bag_dir, flushed = killed_bag
    result = run_cli('bags', 'reindex', str(bag_dir))
    assert result.returncode == 0, result.stderr
    assert 'metadata.yaml rebuilt from 1 file(s), rewrote killed_0.mcap (no footer)' \
        in result.stdout
    with Reader(bag_dir) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        total = reader.message_count
    assert total == sum(counts.values()) and counts['/count'] >= flushed
    assert f'{total} messages on 2 topics' in result.stdout
    assert sum(_mcap_counts(bag_dir / 'killed_0.mcap').values()) == total


@pytest.mark.parametrize('make', ['missing', 'empty', 'not mcap'])
def test_the_cli_refuses_what_it_cannot_reindex(tmp_path: Path, make: str):
    bag_dir = tmp_path / 'bag'
    if make != 'missing':
        bag_dir.mkdir()
    if make == 'not mcap':
        (bag_dir / 'bag_0.mcap').write_bytes(b'not an mcap file')
    result = run_cli('bags', 'reindex', str(bag_dir))
    assert result.returncode == 1 and result.stdout == ''
    reason = {'missing': 'is not a bag directory', 'empty': 'no .mcap file to reindex',
              'not mcap': 'not an MCAP file'}[make]
    assert result.stderr.startswith('ellipsoid-nav bags reindex: ') and reason in result.stderr
    assert 'Traceback' not in result.stderr
