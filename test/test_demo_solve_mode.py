"""``ellipsoid-nav demo --solve-mode``: the planner's ``solve_mode`` passed through or left."""
import argparse

from ellipsoid_planner.config import PlannerNodeConfig
from ellipsoid_tools import demo
import pytest


def _options(argv: list[str]) -> demo.DemoOptions:
    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    return demo.options_from_args(parser.parse_args(argv))


def test_solve_mode_flag_reaches_the_planner_parameters():
    options = _options(['--map', 'map-5', '--free-run', '--solve-mode', 'async'])
    assert options.solve_mode == 'async'
    assert demo._planner_parameters(options)['solve_mode'] == 'async'


def test_without_the_flag_the_parameter_file_decides_and_the_default_is_inline():
    options = _options(['--map', 'map-5', '--free-run'])
    assert 'solve_mode' not in demo._planner_parameters(options)
    assert PlannerNodeConfig().solve_mode == 'inline'
    yaml_default = PlannerNodeConfig.from_yaml(demo.CONFIG_DIR / 'planner.yaml')
    assert yaml_default.solve_mode == 'inline'


def test_an_unknown_solve_mode_is_refused():
    with pytest.raises(SystemExit):
        _options(['--map', 'map-5', '--solve-mode', 'threads'])
    with pytest.raises(ValueError, match='solve_mode'):
        PlannerNodeConfig(solve_mode='threads').validate()
