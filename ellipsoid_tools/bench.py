"""
``ellipsoid-nav bench``: the benchmarks, one sub-subcommand each.

- ``paper``: Table II, the Map-2 motion-error figure, the compute-time figure and the random
  suite, written to a Markdown report (``ellipsoid_tools.paper``).
- ``speed``: the paper-faithful reference perception vs the default, interleaved on the same
  frames, plus MPC solve times in the closed loop (``ellipsoid_tools.speed``).
- ``mpc``: the planner's own micro benchmark (``ellipsoid_tools.planner_bench``).
- ``perception``: the perception's own micro benchmark (``ellipsoid_tools.perception_bench``).
- ``clustering``: the VB-GMM backends, sklearn vs fast, cold vs warm
  (``ellipsoid_tools.clustering_bench``).
- ``tracking``: tracking against ground truth, ours vs the classic tracker
  (``ellipsoid_tools.tracking_bench``).

``mpc``, ``perception`` and ``clustering`` keep their own command lines: the arguments after
the name go to the module's ``main(argv)``, imported only when it runs (the same registry idea
as the CLI's).
"""
from __future__ import annotations

import argparse
import importlib

from ellipsoid_tools import paper, speed, tracking_bench

PAPER_HELP = 'Table II, Map-2 errors, compute time, random suite -> Markdown report + PNGs'
SPEED_HELP = 'reference vs default perception on the same frames; MPC solve times in the loop'
TRACKING_HELP = 'tracking vs ground truth (sim lidar, real bag): ours vs the classic tracker'
DELEGATES: tuple[tuple[str, str, str], ...] = (   # (name, module, one-line help)
    ('mpc', 'ellipsoid_tools.planner_bench', 'MPC solve-time micro benchmark'),
    ('perception', 'ellipsoid_tools.perception_bench', 'perception micro benchmark'),
    ('clustering', 'ellipsoid_tools.clustering_bench',
     'VB-GMM backends: sklearn vs fast, cold vs warm'),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the sub-commands: paper, speed, tracking, mpc, perception, clustering."""
    subparsers = parser.add_subparsers(dest='bench', metavar='BENCH')
    paper.add_arguments(subparsers.add_parser('paper', help=PAPER_HELP, description=PAPER_HELP))
    speed.add_arguments(subparsers.add_parser('speed', help=SPEED_HELP, description=SPEED_HELP))
    tracking_bench.add_arguments(subparsers.add_parser('tracking', help=TRACKING_HELP,
                                                       description=TRACKING_HELP))
    for name, module, help_text in DELEGATES:
        sub = subparsers.add_parser(name, help=help_text, add_help=False,
                                    description=f'{help_text}; arguments go to {module}')
        sub.add_argument('rest', nargs=argparse.REMAINDER,
                         help=f'arguments passed to {module} (try: -- --help)')
        sub.set_defaults(_delegate=module)


def run(args: argparse.Namespace) -> int:
    """Run the chosen benchmark; return its exit code."""
    which = getattr(args, 'bench', None)
    if which is None:
        print('usage: ellipsoid-nav bench {paper,speed,tracking,mpc,perception,clustering} [...]')
        return 2
    if which == 'paper':
        return paper.run(args)
    if which == 'speed':
        return speed.run(args)
    if which == 'tracking':
        return tracking_bench.run(args)
    module = importlib.import_module(args._delegate)
    rest = [arg for arg in args.rest if arg != '--']
    return int(module.main(rest) or 0)
