"""
Measurements of a closed-loop run: the loop timing in its bag and the nodes' ``/diagnostics``.

Both ``ellipsoid-nav demo`` (after a run) and ``ellipsoid-nav bags loop`` / ``bags regenerate``
read them: :func:`loop_timing` pairs perception's input messages (the clouds, or the scans of a
perception that reads ``/scan``), ``/ellipses`` answers and ``/cmd_force`` commands by stamp in a
recorded bag; :func:`last_diagnostics` returns the last ``/diagnostics`` status of
each node role (perception, planner) from a bag, and :func:`diagnostic_role` /
:func:`status_values` read one live status the same way.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import json
from pathlib import Path
from typing import Any

from ellipsoid_nav.bag import open_bag
from ellipsoid_nav.ellipse_array import decode_tracks
from ellipsoid_nav.nav_conversions import stamp_to_seconds
import numpy as np

CLOUD_TOPIC = '/obstacles/points'   # the sim's cloud (the input of a map-sensing perception)
# [ns] how much earlier than its input the recorder may log an answer (two topics, two DDS
# readers: 0.5 ms seen in a lidar demo bag)
ANSWER_REORDER_NS = 5_000_000


def diagnostic_role(status_name: str) -> str:
    """
    Return the node role of a ``/diagnostics`` status: 'perception', 'planner' or ''.

    Our nodes name their status ``'<node>: <role>'`` (:mod:`ellipsoid_nav.diagnostics`).
    """
    name = status_name.lower()
    if 'perception' in name:
        return 'perception'
    if 'planner' in name or 'mpc' in name:
        return 'planner'
    return ''


def status_values(status: Any) -> dict[str, str]:
    """Return the key/value pairs of one ``diagnostic_msgs/DiagnosticStatus``."""
    return {kv.key: kv.value for kv in status.values}


def last_diagnostics(bag_dir: Path) -> dict[str, dict[str, str]]:
    """Return the values of the last recorded ``/diagnostics`` status of each node role."""
    last: dict[str, dict[str, str]] = {}
    with open_bag(bag_dir) as bag:
        if '/diagnostics' not in bag.topics:
            return last
        for _, _, msg in bag.deserialized(['/diagnostics']):
            for status in msg.status:
                role = diagnostic_role(status.name)
                if role:
                    last[role] = status_values(status)
    return last


@dataclass
class LoopTiming:
    """
    How fast a recorded closed loop ran, from the recorder's receive (log) times.

    Latencies pair messages by stamp: a cloud (or scan: ``input_kind``), the ``/ellipses``
    answer carrying its stamp and
    (lockstep runs only, where the planner answers each frame) the first ``/cmd_force``
    stamped at that time. Receive times are the recorder's, so each latency includes one DDS
    hop more than the nodes see.
    """

    clouds: int                 # distinct input (cloud or scan) stamps after t = 0
    unanswered: list[float]     # stamps [s] of inputs without an answer (but the last one)
    rate_hz: float              # inputs per second of wall time (first to last input)
    perception_ms: list[float] = field(default_factory=list)   # cloud -> its answer
    planner_ms: list[float] = field(default_factory=list)      # answer -> command
    loop_ms: list[float] = field(default_factory=list)         # cloud -> command
    lockstep: bool = True       # False (free run): commands are not paired with clouds
    input_kind: str = 'clouds'  # what the input messages are: 'clouds' or 'scans'
    commands: int = 0           # free run: distinct /cmd_force stamps after t = 0
    command_ms: list[float] = field(default_factory=list)   # free run: frame t -> command t

    def summary(self) -> str:
        """One line: rate, answers, and the median / p95 / max of each latency."""
        parts = [f'{self.clouds} {self.input_kind} at {self.rate_hz:.1f} Hz (wall), '
                 f'{len(self.unanswered)} unanswered']
        if not self.lockstep:
            per_frame = self.commands / self.clouds if self.clouds else 0.0
            parts.append(f'free run: {self.clouds - len(self.unanswered)} of {self.clouds} '
                         f'{self.input_kind} answered, {self.commands} commands '
                         f'({per_frame:.2f} per frame; the planner ticks on its own clock)')
        source = self.input_kind[:-1]     # 'cloud' or 'scan'
        for name, values in ((f'{source} -> /ellipses', self.perception_ms),
                             ('/ellipses -> /cmd_force', self.planner_ms),
                             (f'{source} -> /cmd_force', self.loop_ms),
                             ('frame -> /cmd_force of its tick', self.command_ms)):
            if values:
                parts.append(f'{name} median {np.median(values):.1f} p95 '
                             f'{np.percentile(values, 95):.1f} max {max(values):.1f} ms')
        return '; '.join(parts)


def unanswered_clouds(bag_dir: Path) -> list[float]:
    """
    Return the stamps [s] of recorded clouds with no recorded ``/ellipses`` answer.

    The last cloud is left out (see :func:`loop_timing`).
    """
    return loop_timing(bag_dir).unanswered


def _outcome_says_lockstep(data: str) -> bool:
    """Return the ``lockstep`` flag of a ``/sim/outcome`` JSON (true when it is missing)."""
    try:
        return bool(json.loads(data).get('lockstep', True))
    except (ValueError, AttributeError):
        return True


def stamp_key(seconds: float) -> float:
    """Return a frame key from a stamp [s]: stamps are exact sim times rounded to ns."""
    return round(seconds, 6)


def _pair_empty_answers(inputs: dict[float, int], answers: dict[float, int],
                        empty_answers: list[int]) -> None:
    """
    Take each answer without rows as the answer to the newest input not answered yet.

    Newest: the node answers its latest input. Inputs received up to
    :data:`ANSWER_REORDER_NS` after the answer count, since the recorder reads the input and
    the answer on two topics and can log the answer first. A wrong pick (the next input) is
    mended by the next answer, which then takes the input left over: the count stays right.
    """
    for answer_ns in sorted(empty_answers):
        waiting = [stamp for stamp, input_ns in inputs.items()
                   if stamp not in answers and input_ns <= answer_ns + ANSWER_REORDER_NS]
        if waiting:
            answers[max(waiting, key=inputs.__getitem__)] = answer_ns


def _free_run_commands(timing: LoopTiming, clouds: dict[float, int], commands: dict[float, int],
                       running: list[float]) -> None:
    """
    Count a free run's commands and time each from its frame (the cloud of the same stamp).

    The planner's timer ticks on ``/clock``, so the command stamped ``t`` was planned at frame
    ``t``: from that frame's cloud to the command is how late it reached the base, and fewer
    commands than frames means the sim stepped frames with an old force.
    """
    timing.commands = sum(1 for stamp in commands if stamp > 0.0)
    timing.command_ms = [(commands[stamp] - clouds[stamp]) * 1e-6 for stamp in running
                         if stamp in commands]


def loop_timing(bag_dir: Path, input_topic: str = CLOUD_TOPIC) -> LoopTiming:
    """
    Measure the loop rate and its per-stage latencies in a recorded run (see LoopTiming).

    ``input_topic`` is what perception answered: the cloud, or ``/scan`` for a perception that
    reads the scan (config/perception_lidar.yaml); its messages are counted and timed.

    The held t = 0 frame (sent again while perception starts) is left out of the rate. An
    answer carries its cloud's stamp in every row; an empty world's answer (a lidar that sees
    nothing) has no rows, so it is paired by receive time (:func:`_pair_empty_answers`). The
    last cloud is not counted as unanswered: the recorder can stop between a cloud and its
    answer.
    """
    clouds: dict[float, int] = {}
    answers: dict[float, int] = {}
    commands: dict[float, int] = {}
    lockstep = True
    input_kind = 'clouds'
    empty_answers: list[int] = []       # receive times [ns] of answers without rows
    with open_bag(bag_dir) as bag:
        for topic, log_ns, msg in bag.deserialized([input_topic, '/ellipses',
                                                    '/cmd_force', '/sim/outcome']):
            if topic == '/sim/outcome':
                lockstep = _outcome_says_lockstep(msg.data)
                continue
            if topic == '/ellipses':
                stamps = {stamp_key(track.stamp) for track in decode_tracks(msg)}
                for stamp in stamps:
                    answers.setdefault(stamp, log_ns)
                if not stamps:
                    empty_answers.append(log_ns)
                continue
            if topic == input_topic and hasattr(msg, 'ranges'):   # a LaserScan
                input_kind = 'scans'
            book = clouds if topic == input_topic else commands
            book.setdefault(stamp_key(stamp_to_seconds(msg.header.stamp)), log_ns)
    _pair_empty_answers(clouds, answers, empty_answers)
    running = sorted(stamp for stamp in clouds if stamp > 0.0)
    span_s = (clouds[running[-1]] - clouds[running[0]]) * 1e-9 if len(running) > 1 else 0.0
    unanswered = [stamp for stamp in sorted(clouds)[:-1] if stamp not in answers]
    timing = LoopTiming(len(running), unanswered,
                        (len(running) - 1) / span_s if span_s > 0.0 else 0.0,
                        lockstep=lockstep, input_kind=input_kind)
    if not lockstep:       # the planner ticks on its own: a command answers no one cloud
        _free_run_commands(timing, clouds, commands, running)
        commands = {}
    for stamp in running:
        cloud, answer, command = clouds[stamp], answers.get(stamp), commands.get(stamp)
        if answer is not None:
            timing.perception_ms.append((answer - cloud) * 1e-6)
        if answer is not None and command is not None:
            timing.planner_ms.append((command - answer) * 1e-6)
        if command is not None:
            timing.loop_ms.append((command - cloud) * 1e-6)
    return timing
