"""Bag test helpers: a real SIGKILLed writer process, counting a bag still being written."""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys

from ellipsoid_nav.bag import BagFormatError, open_bag

# The child writes /count (0, 1, 2, ... best effort, depth 5) and, with a second argument, /other
# every 10th message; it flushes every 25 messages and prints how many it has flushed.
WRITER = """
import sys, time
from pathlib import Path
from rclpy.serialization import serialize_message
from std_msgs.msg import Int32
from ellipsoid_nav.bag import BagWriter, make_qos_dict
writer = BagWriter(Path(sys.argv[1]), flush_every_s=None)
writer.add_topic('/count', 'std_msgs/msg/Int32', [make_qos_dict('best_effort', depth=5)])
other = len(sys.argv) > 2
if other:
    writer.add_topic('/other', 'std_msgs/msg/Int32')
i = 0
while True:
    writer.write('/count', serialize_message(Int32(data=i)), 1_000_000_000 + 1000 * i)
    if other and i % 10 == 0:
        writer.write('/other', serialize_message(Int32(data=-i)), 1_000_000_000 + 1000 * i + 1)
    i += 1
    if i % 25 == 0:
        writer.flush()
        print(i, flush=True)
    time.sleep(0.0005)
"""


def sigkilled_bag(bag_dir: Path, min_flushed: int, other_topic: bool = False) -> int:
    """Record into ``bag_dir`` until ``min_flushed`` messages are flushed, then SIGKILL it."""
    command = [sys.executable, '-c', WRITER, str(bag_dir)] + (['other'] if other_topic else [])
    child = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    flushed = 0
    try:
        while flushed < min_flushed:
            line = child.stdout.readline()
            assert line, 'writer process died early'
            flushed = int(line)
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
        child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    return flushed


def count_in_open_bag(bag_dir: Path, topic: str) -> int:
    """Count messages of ``topic`` in a bag still being written (no footer, maybe no file)."""
    if not any(bag_dir.glob('*.mcap')):
        return 0
    try:
        with open_bag(bag_dir) as bag:
            return bag.topics[topic].message_count if topic in bag.topics else 0
    except (BagFormatError, OSError):
        return 0
