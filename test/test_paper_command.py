"""The paper report names the command that reruns it, with every option that was set."""
from __future__ import annotations

import argparse

from ellipsoid_tools.paper import add_arguments, command_line


def _parsed(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(argv)


def test_the_command_line_keeps_every_option_off_its_default_and_reparses_to_the_same():
    argv = ['--methods', 'vbgmm', '--random', '20', '--no-speed', '--lidar-random', '40',
            '--lidar-profiles', 'default', 'table1', '--deterministic', '--jobs', '1',
            '--out', 'docs/results_profiles.md']
    args = _parsed(argv)
    text = command_line(args)
    assert text.startswith('ellipsoid-nav bench paper ')
    for option in ('--no-speed', '--deterministic', '--lidar-profiles default table1',
                   '--random 20', '--lidar-random 40', '--methods vbgmm', '--jobs 1'):
        assert option in text
    again = _parsed(text.split()[3:])
    assert vars(again) == vars(args)


def test_defaults_are_left_out():
    args = _parsed(['--out', 'x.md'])
    assert command_line(args) == 'ellipsoid-nav bench paper --jobs 2 --out x.md'
