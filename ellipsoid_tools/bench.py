"""
``ellipsoid-nav bench``: the benchmarks, one sub-subcommand each.

- ``paper``: Table II, the Map-2 motion-error figure, the compute-time figure and the random
  suite, written to a Markdown report (``ellipsoid_tools.paper``).
- ``speed``: the paper-faithful reference perception vs the default, interleaved on the same
  frames, plus MPC solve times in the closed loop (``ellipsoid_tools.speed``).
- ``mpc``: the planner's own micro benchmark (``ellipsoid_tools.planner_bench``).
- ``perception``: the perception's own micro benchmark (``ellipsoid_tools.perception_bench``).
- ``tracking``: tracking against ground truth, ours vs the classic tracker
  (``ellipsoid_tools.tracking_bench``).
"""
from __future__ import annotations

import argparse
import importlib


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``paper``, ``speed``, ``mpc``, ``perception`` and ``tracking`` sub-subcommands."""
    subparsers = parser.add_subparsers(dest='bench', metavar='BENCH')

    paper = subparsers.add_parser('paper', help='Table II, Map-2 errors, compute time, random '
                                                'suite -> Markdown report + PNGs')
    from ellipsoid_tools.paper import add_arguments as add_paper_arguments
    add_paper_arguments(paper)

    speed = subparsers.add_parser('speed', help='reference vs default perception on the same '
                                                'frames; MPC solve times in the closed loop')
    from ellipsoid_tools.speed import add_arguments as add_speed_arguments
    add_speed_arguments(speed)

    tracking = subparsers.add_parser('tracking', help='tracking vs ground truth (sim lidar, '
                                                      'real bag): ours vs the classic tracker')
    from ellipsoid_tools.tracking_bench import add_arguments as add_tracking_arguments
    add_tracking_arguments(tracking)

    for name, module, help_text in (
            ('mpc', 'ellipsoid_tools.planner_bench', 'MPC solve-time micro benchmark'),
            ('perception', 'ellipsoid_tools.perception_bench', 'perception micro benchmark')):
        sub = subparsers.add_parser(name, help=help_text, add_help=False,
                                    description=f'{help_text}; arguments go to {module}')
        sub.add_argument('rest', nargs=argparse.REMAINDER,
                         help=f'arguments passed to {module} (try: -- --help)')
        sub.set_defaults(_delegate=module)


def run(args: argparse.Namespace) -> int:
    """Run the chosen benchmark; return its exit code."""
    which = getattr(args, 'bench', None)
    if which is None:
        print('usage: ellipsoid-nav bench {paper,speed,mpc,perception,tracking} [...]')
        return 2
    if which == 'paper':
        from ellipsoid_tools.paper import run as run_paper
        return run_paper(args)
    if which == 'speed':
        from ellipsoid_tools.speed import run as run_speed
        return run_speed(args)
    if which == 'tracking':
        from ellipsoid_tools.tracking_bench import run as run_tracking
        return run_tracking(args)
    module = importlib.import_module(args._delegate)
    rest = [arg for arg in args.rest if arg != '--']
    return int(module.main(rest) or 0)
