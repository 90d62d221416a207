"""
``ellipsoid-nav``: the user CLI (``demo``, ``replay``, ``bench``, ``show``, ``gif``, ``bags``).

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``. :data:`SUBCOMMANDS` is the registry; only the module of the subcommand on
the command line is imported (``importlib``), so ``ellipsoid-nav --help`` stays fast and a
subcommand whose dependencies are missing does not break the others.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    'demo': ('ellipsoid_tools.demo',
             'closed-loop demo over Fast DDS: sim, perception, planner, recorder; writes a bag '
             'and a PNG'),
    'replay': ('ellipsoid_tools.replay',
               'feed a recorded bag through perception (and planner), write a bag of the '
               'outputs and a summary'),
    'bench': ('ellipsoid_tools.bench',
              'benchmarks: paper (Table II and figures), speed (reference vs default), '
              'tracking (vs ground truth and the classic tracker), mpc, perception, clustering'),
    'show': ('sim_world.show', 'draw a scenario (shapes, points, start, goal, motion) to a PNG'),
    'gif': ('ellipsoid_tools.gif',
            'an animated GIF of a recorded run (points, ellipses, predicted path, vehicle)'),
    'bags': ('ellipsoid_tools.bag_tools',
             'bag utilities: info, loop timing, reindex a killed recording, regenerate the '
             'committed bags'),
}
EPILOG = 'Run "ellipsoid-nav COMMAND --help" for the options of one command.'


def chosen_command(argv: list[str]) -> str | None:
    """Return the subcommand named on the command line (its first positional), or None."""
    for arg in argv:
        if not arg.startswith('-'):
            return arg if arg in SUBCOMMANDS else None
    return None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """
    Return the top-level parser with one sub-parser per subcommand.

    Only ``command``'s module is imported to add its options; the others show their one-line
    help. A module that cannot be imported is reported when its subcommand runs.
    """
    parser = argparse.ArgumentParser(
        prog='ellipsoid-nav', epilog=EPILOG,
        description='Ellipse obstacle identification + MPC navigation (Kaymaz & Ure, ICRA 2023).')
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        sub = subparsers.add_parser(name, help=help_text, description=help_text)
        sub.set_defaults(_module=module_name)
        if name != command:
            continue
        try:
            module = importlib.import_module(module_name)
        except ImportError as error:
            sub.set_defaults(_import_error=str(error))
            continue
        module.add_arguments(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse the command line and run the chosen subcommand; return its exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(chosen_command(argv))
    args, unknown = parser.parse_known_args(argv)
    if unknown and getattr(args, '_delegate', None) is None:
        parser.error(f'unrecognized arguments: {" ".join(unknown)}')
    if getattr(args, '_delegate', None) is not None:
        # A delegating benchmark (bench mpc/perception/clustering) owns every word after its name.
        args.rest = argv[argv.index(args.bench) + 1:]
    if not getattr(args, 'command', None):
        parser.print_help()
        return 2
    if getattr(args, '_import_error', None):
        print(f'ellipsoid-nav {args.command}: not available ({args._import_error})',
              file=sys.stderr)
        return 2
    module = importlib.import_module(args._module)
    return int(module.run(args) or 0)


if __name__ == '__main__':
    sys.exit(main())
