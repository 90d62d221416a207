"""
``ellipsoid-nav bags``: look into bags without a ROS install; regenerate the committed ones.

``bags info BAG`` prints what ``ros2 bag info`` prints (files, size, storage, distro, duration,
start/end, message count, one line per topic) for a bag directory, a bare ``.mcap`` or a
Humble/Iron ``.db3``; ``--qos`` adds each topic's offered QoS. ``bags loop BAG`` measures how
fast a recorded closed loop ran: clouds per wall second and the cloud -> ``/ellipses`` ->
``/cmd_force`` latencies (:mod:`ellipsoid_tools.run_measurements`). ``bags reindex BAG``
rebuilds ``metadata.yaml`` (and completes torn ``.mcap`` files) of a bag whose recorder was
killed, like ``ros2 bag reindex`` (:mod:`ellipsoid_nav.bag.reindex`). ``bags regenerate``
re-records ``bags/map-2`` and ``bags/map-5`` with short demo runs (:mod:`ellipsoid_tools.demo`).
"""
from __future__ import annotations

import argparse
from datetime import datetime
from pathlib import Path
import shutil
import sys

from ellipsoid_nav.bag import BagFormatError, open_bag
from ellipsoid_nav.bag.reindex import reindex
from ellipsoid_tools.demo import DemoOptions, run_demo
from ellipsoid_tools.demo_report import format_report
from ellipsoid_tools.run_measurements import loop_timing, unanswered_clouds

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
    """
    Return the ``ros2 bag info``-style description of a bag.

    :param path: bag directory, ``.mcap`` or ``.db3``.
    :param show_qos: add one line of offered QoS per topic.
    """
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


def reindex_bag(bag_dir: Path) -> int:
    """
    Rebuild the metadata of a bag directory, print the report; return the exit code.

    1 (with the reason on stderr) for a path that is not a directory, holds no ``.mcap``, holds
    a file that is not a rosbag2 MCAP, or cannot be read or written.
    """
    if not bag_dir.is_dir():
        print(f'ellipsoid-nav bags reindex: {bag_dir} is not a bag directory', file=sys.stderr)
        return 1
    try:
        report = reindex(bag_dir)
    except (BagFormatError, OSError) as error:
        print(f'ellipsoid-nav bags reindex: cannot reindex: {error}', file=sys.stderr)
        return 1
    print(report.summary())
    return 0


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


def _record_once(name: str, target: Path, out_dir: Path) -> bool:
    """Record ``target`` once; return True when it was written."""
    plan = REGENERATE_PLAN[name]
    if target.exists():
        shutil.rmtree(target)
    options = DemoOptions(scenario=name, out_dir=Path(out_dir), bag_name=name,
                          record_topics=list(REGENERATE_TOPICS), png=False,
                          max_sim_s=plan['max_sim_s'],
                          real_time_factor=plan['real_time_factor'], lockstep=True,
                          timeout_s=240.0)
    result = run_demo(options)
    print(format_report(result))
    return not result.error and target.is_dir()


def regenerate(out_dir: Path, maps: list[str], attempts: int = 3) -> int:
    """
    Re-record ``bags/<map>/`` for each map; return 0 when each is written, small and answered.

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
    """Add the ``info``, ``loop``, ``reindex`` and ``regenerate`` sub-subcommands."""
    sub = parser.add_subparsers(dest='bags_command', metavar='ACTION')
    info_help = 'print topics, types, counts and duration of a bag (like ros2 bag info)'
    info = sub.add_parser('info', help=info_help, description=info_help)
    info.add_argument('bag', type=Path, help='bag directory, .mcap or .db3')
    info.add_argument('--qos', action='store_true', help='also print offered QoS per topic')
    loop_help = ('closed-loop rate and per-stage latencies of a recorded run (clouds, '
                 '/ellipses, /cmd_force, paired by stamp)')
    loop = sub.add_parser('loop', help=loop_help, description=loop_help)
    loop.add_argument('bag', type=Path, help='bag directory, .mcap or .db3')
    reindex_help = ('rebuild metadata.yaml of a bag whose recorder was killed (and complete '
                    'its torn .mcap files), like ros2 bag reindex')
    reindex_parser = sub.add_parser('reindex', help=reindex_help, description=reindex_help)
    reindex_parser.add_argument('bag', type=Path, help='bag directory holding .mcap files')
    regenerate_help = ('re-record the committed replay bags with short lockstep demo runs '
                       f'over DDS ({", ".join(REGENERATE_TOPICS)})')
    regenerate = sub.add_parser('regenerate', help='re-record the committed bags in bags/',
                                description=regenerate_help)
    regenerate.add_argument('--out', type=Path, default=Path('bags'),
                            help='directory for the regenerated bags (default: %(default)s)')
    regenerate.add_argument('--maps', nargs='+', default=sorted(REGENERATE_PLAN),
                            help='which bags to record (default: %(default)s)')


def run(args: argparse.Namespace) -> int:
    """Run the chosen action; return the process exit code."""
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
    if command == 'reindex':
        return reindex_bag(args.bag)
    if command == 'regenerate':
        return regenerate(args.out, args.maps)
    print('usage: ellipsoid-nav bags {info BAG, loop BAG, reindex BAG, regenerate}',
          file=sys.stderr)
    return 2
