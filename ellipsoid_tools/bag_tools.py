"""``ellipsoid-nav bags``: look into bags without a ROS install (``info``, ``loop``),
regenerate ours.

``bags info BAG`` prints what ``ros2 bag info`` prints (files, size, storage, distro, duration,
start/end, message count, one line per topic) for a bag directory, a bare ``.mcap`` or a
Humble/Iron ``.db3``; ``--qos`` adds each topic's offered QoS. ``bags loop BAG`` measures how
fast a recorded closed loop ran: clouds per wall second and the cloud -> ``/ellipses`` ->
``/cmd_force`` latencies.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np

INDENT = ' ' * 19


def _size_text(size_bytes: int) -> str:
    value = float(size_bytes)
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if value < 1024 or unit == 'GiB':
            return f'{value:.0f} {unit}' if unit == 'B' else f'{value:.1f} {unit}'
        value /= 1024
    return f'{size_bytes} B'


def _time_text(stamp_ns: int) -> str:
    seconds, nanoseconds = divmod(stamp_ns, 1_000_000_000)
    when = datetime.fromtimestamp(seconds).strftime('%b %d %Y %H:%M:%S')
    return f'{when}.{nanoseconds:09d} ({seconds}.{nanoseconds:09d})'


def _bag_size(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob('*') if p.is_file())


def format_info(path: Path, show_qos: bool = False) -> str:
    """Return the ``ros2 bag info``-style description of a bag.

    :param path: bag directory, ``.mcap`` or ``.db3``.
    :param show_qos: add one line of offered QoS per topic.
    """
    from ellipsoid_nav.bag import open_bag

    with open_bag(path) as bag:
        span = bag.time_range_ns()
        distro = (bag.metadata or {}).get('ros_distro', '') or 'unknown'
        lines = [
            f'Files:             {", ".join(p.name for p in bag.files)}',
            f'Bag size:          {_size_text(_bag_size(path))}',
            f'Storage id:        {bag.storage_identifier}',
            f'ROS Distro:        {distro}',
        ]
        if span is None:
            lines.append('Duration:          0.000000000s')
        else:
            duration = span[1] - span[0]
            lines += [f'Duration:          {duration // 10**9}.{duration % 10**9:09d}s',
                      f'Start:             {_time_text(span[0])}',
                      f'End:               {_time_text(span[1])}']
        lines.append(f'Messages:          {bag.message_count}')
        if bag.truncated:
            lines.append('Note:              no summary (recording was killed); counts come '
                         'from a scan')
        label = 'Topic information: '
        for topic in bag.topics.values():
            lines.append(f'{label}Topic: {topic.name} | Type: {topic.type_name} | '
                         f'Count: {topic.message_count} | '
                         f'Serialization Format: {topic.serialization_format}')
            label = INDENT
            if show_qos:
                for qos in topic.qos:
                    lines.append(f'{INDENT}  QoS: {qos.get("reliability")}, '
                                 f'{qos.get("durability")}, {qos.get("history")} '
                                 f'depth {qos.get("depth")}')
        if not bag.topics:
            lines.append(label)
    return '\n'.join(lines)


# ----------------------------------------------------------------------------- regenerate
# The committed replay bags (bags/map-2, bags/map-5): short demo runs over DDS (the four node
# processes of ``ellipsoid-nav demo``), only the topics replay and its tests read, so each
# stays < 2 MB. The sim runs in lockstep (the demo's default), so perception answers every
# cloud before the next one and a replay of the bag sees the same frames the node saw.
# Map-2 is a motion-estimation map: its 2.5 s cover the plus crossing the origin (t = 1 s)
# while the planner drives anyway.
REGENERATE_TOPICS = ['/obstacles/points', '/odom', '/ellipses', '/goal_pose', '/cmd_force',
                     '/sim/obstacle_states', '/sim/ground_truth', '/sim/outcome',
                     '/diagnostics']
REGENERATE_PLAN: dict[str, dict[str, float]] = {
    'map-2': {'max_sim_s': 2.5, 'real_time_factor': 1.0},
    'map-5': {'max_sim_s': 2.5, 'real_time_factor': 1.0},
}
MAX_COMMITTED_BAG_BYTES = 2 * 1024 * 1024


# ----------------------------------------------------------------------------- loop timing

@dataclass
class LoopTiming:
    """How fast a recorded closed loop ran, from the recorder's receive (log) times.

    Latencies pair messages by stamp: a cloud, the ``/ellipses`` answer carrying its stamp and
    (lockstep runs only, where the planner answers each frame) the first ``/cmd_force``
    stamped at that time. Receive times are the recorder's, so each latency includes one DDS
    hop more than the nodes see.
    """

    clouds: int                 # distinct cloud stamps after t = 0
    unanswered: list[float]     # stamps [s] of clouds without an answer (but the last one)
    rate_hz: float              # clouds per second of wall time (first to last cloud)
    perception_ms: list[float] = field(default_factory=list)   # cloud -> its answer
    planner_ms: list[float] = field(default_factory=list)      # answer -> command
    loop_ms: list[float] = field(default_factory=list)         # cloud -> command
    lockstep: bool = True       # False (free run): commands are not paired with clouds

    def summary(self) -> str:
        """One line: rate, answers, and the median / p95 / max of each latency."""
        parts = [f'{self.clouds} clouds at {self.rate_hz:.1f} Hz (wall), '
                 f'{len(self.unanswered)} unanswered']
        if not self.lockstep:
            parts.append('free run: commands are not paired with clouds')
        for name, values in (('cloud -> /ellipses', self.perception_ms),
                             ('/ellipses -> /cmd_force', self.planner_ms),
                             ('cloud -> /cmd_force', self.loop_ms)):
            if values:
                parts.append(f'{name} median {np.median(values):.1f} p95 '
                             f'{np.percentile(values, 95):.1f} max {max(values):.1f} ms')
        return '; '.join(parts)


def unanswered_clouds(bag_dir: Path) -> list[float]:
    """Stamps [s] of recorded ``/obstacles/points`` clouds with no recorded ``/ellipses``
    answer, the last cloud left out (see :func:`loop_timing`)."""
    return loop_timing(bag_dir).unanswered


def _outcome_says_lockstep(data: str) -> bool:
    """The ``lockstep`` flag of a ``/sim/outcome`` JSON (true when it is missing)."""
    import json
    try:
        return bool(json.loads(data).get('lockstep', True))
    except (ValueError, AttributeError):
        return True


def _stamp_key(seconds: float) -> float:
    return round(seconds, 6)


def loop_timing(bag_dir: Path) -> LoopTiming:
    """Measure the loop rate and its per-stage latencies in a recorded run (see LoopTiming).

    The held t = 0 frame (sent again while perception starts) is left out of the rate. An
    answer carries its cloud's stamp in every row (an empty world has no rows and counts as
    no answer); the last cloud is not counted as unanswered: the recorder can stop between a
    cloud and its answer.
    """
    from ellipsoid_nav.bag import open_bag
    from ellipsoid_nav.ellipse_array import decode_tracks
    from ellipsoid_nav.nav_conversions import stamp_to_seconds

    clouds: dict[float, int] = {}
    answers: dict[float, int] = {}
    commands: dict[float, int] = {}
    lockstep = True
    with open_bag(bag_dir) as bag:
        for topic, log_ns, msg in bag.deserialized(['/obstacles/points', '/ellipses',
                                                    '/cmd_force', '/sim/outcome']):
            if topic == '/sim/outcome':
                lockstep = _outcome_says_lockstep(msg.data)
                continue
            if topic == '/ellipses':
                for stamp in {_stamp_key(track.stamp) for track in decode_tracks(msg)}:
                    answers.setdefault(stamp, log_ns)
                continue
            book = clouds if topic == '/obstacles/points' else commands
            book.setdefault(_stamp_key(stamp_to_seconds(msg.header.stamp)), log_ns)
    running = sorted(stamp for stamp in clouds if stamp > 0.0)
    span_s = (clouds[running[-1]] - clouds[running[0]]) * 1e-9 if len(running) > 1 else 0.0
    unanswered = [stamp for stamp in sorted(clouds)[:-1] if stamp not in answers]
    timing = LoopTiming(len(running), unanswered,
                        (len(running) - 1) / span_s if span_s > 0.0 else 0.0,
                        lockstep=lockstep)
    if not lockstep:       # the planner ticks on its own: a command answers no one cloud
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


def _record_once(name: str, target: Path, out_dir: Path) -> bool:
    """Record ``target`` once; True when it was written."""
    import shutil

    from ellipsoid_tools.demo import DemoOptions, format_report, run_demo

    plan = REGENERATE_PLAN[name]
    if target.exists():
        shutil.rmtree(target)
    options = DemoOptions(scenario=name, out_dir=Path(out_dir), bag_name=name,
                          record_topics=list(REGENERATE_TOPICS), png=False,
                          max_sim_s=plan['max_sim_s'],
                          real_time_factor=plan['real_time_factor'], lockstep=True,
                          timeout_s=240.0)
    result = run_demo(options)
    print(format_report(result, options))
    return not result.error and target.is_dir()


def regenerate(out_dir: Path, maps: list[str], attempts: int = 3) -> int:
    """Re-record ``bags/<map>/`` for each map; return 0 when every bag is written, small and
    has every cloud answered.

    A recording whose first answer was published before the recorder had matched
    ``/ellipses`` (DDS discovery) is recorded again, up to ``attempts`` times: the replay test
    needs the whole sequence.
    """
    status = 0
    for name in maps:
        if name not in REGENERATE_PLAN:
            print(f'regenerate: no plan for {name} (known: {", ".join(REGENERATE_PLAN)})',
                  file=sys.stderr)
            status = 1
            continue
        target = Path(out_dir) / name
        complete = False
        for attempt in range(1, attempts + 1):
            if not _record_once(name, target, out_dir):
                continue
            missing = unanswered_clouds(target)
            if missing:
                print(f'regenerate: {target} attempt {attempt}: clouds without an answer '
                      f'{missing}; recording again', file=sys.stderr)
                continue
            complete = True
            break
        if not complete:
            status = 1
            continue
        size = _bag_size(target)
        print(f'{target}: {_size_text(size)}')
        if size > MAX_COMMITTED_BAG_BYTES:
            print(f'regenerate: {target} is larger than 2 MiB', file=sys.stderr)
            status = 1
    return status


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``info`` and ``regenerate`` sub-subcommands."""
    sub = parser.add_subparsers(dest='bags_command', metavar='ACTION')
    info = sub.add_parser('info', help='print topics, types, counts and duration of a bag')
    info.add_argument('bag', type=Path, help='bag directory, .mcap or .db3')
    info.add_argument('--qos', action='store_true', help='also print offered QoS per topic')
    loop = sub.add_parser('loop', help='closed-loop rate and per-stage latencies of a '
                                       'recorded run (clouds, /ellipses, /cmd_force)')
    loop.add_argument('bag', type=Path, help='bag directory, .mcap or .db3')
    regenerate = sub.add_parser('regenerate', help='re-record the committed bags in bags/')
    regenerate.add_argument('--out', type=Path, default=Path('bags'),
                            help='directory for the regenerated bags')
    regenerate.add_argument('--maps', nargs='+', default=sorted(REGENERATE_PLAN),
                            help='which bags to record (default: %(default)s)')


def run(args: argparse.Namespace) -> int:
    """Run the chosen action; return the process exit code."""
    from ellipsoid_nav.bag import BagFormatError

    command = getattr(args, 'bags_command', None)
    if command == 'info':
        try:
            print(format_info(args.bag, show_qos=args.qos))
        except (BagFormatError, FileNotFoundError) as error:
            print(f'ellipsoid-nav bags info: {error}', file=sys.stderr)
            return 1
        return 0
    if command == 'loop':
        try:
            print(loop_timing(args.bag).summary())
        except (BagFormatError, FileNotFoundError) as error:
            print(f'ellipsoid-nav bags loop: {error}', file=sys.stderr)
            return 1
        return 0
    if command == 'regenerate':
        return regenerate(args.out, args.maps)
    print('usage: ellipsoid-nav bags {info BAG, loop BAG, regenerate}', file=sys.stderr)
    return 2
