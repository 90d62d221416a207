"""
Where one lockstep cycle of a recorded demo went: the four hand-overs of a frame, from its bag.

In lockstep a frame is strictly serial (sim_world.lockstep): the sim publishes frame ``t``
(the cloud), perception answers it (``/ellipses``), the sim releases ``/clock`` = ``t``, the
planner solves and publishes ``/cmd_force`` stamped ``t``, and only then does the sim step and
publish frame ``t + dt``. The recorder logs each message when it receives it, so per frame the
differences of those receive times split the cycle into

- ``perception``: cloud -> ``/ellipses`` (perception's compute, decoding, both hops),
- ``release``: ``/ellipses`` -> ``/clock`` (the sim seeing the answer),
- ``planner``: ``/clock`` -> ``/cmd_force`` (the planner's wake-up and its solve),
- ``step``: ``/cmd_force`` -> the next cloud (the sim's world step and its publishing),

which sum to the cycle (the next cloud's time minus this one's). The demo prints them; they
name the stage to speed up when the loop runs below 20 Hz. Only frames with all five messages
count (a lidar run answers ``/scan``: pass it as ``input_topic``).
"""
from __future__ import annotations

from pathlib import Path

from ellipsoid_nav.bag import open_bag
from ellipsoid_nav.ellipse_array import decode_tracks
from ellipsoid_nav.nav_conversions import stamp_to_seconds
from ellipsoid_tools.run_measurements import CLOUD_TOPIC, stamp_key
import numpy as np

STAGES = ('perception', 'release', 'planner', 'step')


def _message_times(bag_dir: Path, input_topic: str) -> dict[str, dict[float, int]]:
    """Return, per kind, the first receive time [ns] of each frame stamp [s] in the bag."""
    times: dict[str, dict[float, int]] = {'input': {}, 'answer': {}, 'clock': {}, 'force': {}}
    with open_bag(bag_dir) as bag:
        for topic, log_ns, msg in bag.deserialized([input_topic, '/ellipses', '/clock',
                                                    '/cmd_force']):
            if topic == '/ellipses':
                stamps = [track.stamp for track in decode_tracks(msg)[:1]]
                kind = 'answer'
            elif topic == '/clock':
                stamps, kind = [stamp_to_seconds(msg.clock)], 'clock'
            else:
                stamps = [stamp_to_seconds(msg.header.stamp)]
                kind = 'input' if topic == input_topic else 'force'
            for stamp in stamps:
                times[kind].setdefault(stamp_key(stamp), log_ns)
    return times


def cycle_stages(bag_dir: Path, input_topic: str = CLOUD_TOPIC) -> dict[str, np.ndarray]:
    """
    Return each stage's per-frame durations [ms] (``STAGES`` and ``'cycle'``) of a lockstep bag.

    Frame ``t`` = 0 is left out (it is held while the nodes start).
    """
    times = _message_times(Path(bag_dir), input_topic)
    frames = sorted(t for t in times['input'] if t > 0.0)
    rows = []
    for t, next_t in zip(frames[:-1], frames[1:]):
        marks = [times['input'][t], times['answer'].get(t), times['clock'].get(t),
                 times['force'].get(t), times['input'][next_t]]
        if None not in marks:
            rows.append(np.diff(marks) * 1e-6)
    table = np.asarray(rows, dtype=float).reshape(-1, len(STAGES))
    stages = {name: table[:, k] for k, name in enumerate(STAGES)}
    stages['cycle'] = table.sum(axis=1)
    return stages


def cycle_summary(bag_dir: Path, input_topic: str = CLOUD_TOPIC) -> str:
    """Return the stages' median / p90 [ms] as one line, '' when no frame had all messages."""
    stages = cycle_stages(bag_dir, input_topic)
    if not len(stages['cycle']):
        return ''
    parts = [f'{name} {np.median(ms):.1f} / {np.percentile(ms, 90):.1f}'
             for name, ms in stages.items()]
    return (f'{len(stages["cycle"])} frames, median / p90 ms: ' + ', '.join(parts)
            + ' (perception = cloud -> /ellipses, release = -> /clock, planner = -> /cmd_force, '
            'step = -> next cloud)')
