"""
The one parameter rule (issue 12): every field of every node config declares what it accepts.

For every leaf field of every config, NaN and inf (floats), values beyond each bound, unknown
choices, empty strings and wrong list lengths are refused by ``from_flat`` (what YAML loading
and ``set_parameters`` use) and by ``validate()`` with a message that names the field and the
rule; the default obeys the rule. Cross-field checks stay small extras, tested at the end.
"""
from __future__ import annotations

import array
import dataclasses
import math
import typing

from ellipsoid_common import config_io
from ellipsoid_common.config_io import Rule
from ellipsoid_nav.bag.recording import RecorderConfig
from ellipsoid_perception.config import PerceptionConfig, PerceptionNodeConfig
from ellipsoid_perception.prediction import PredictionConfig
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
import pytest
from sim_world.config import SimConfig

CONFIGS = (PerceptionConfig, PerceptionNodeConfig, PlannerConfig, PlannerNodeConfig, SimConfig,
           RecorderConfig)
CONFIGS += (PredictionConfig,)     # perception_node's predicted-obstacle cloud
# String fields where any value (the empty one included) means something.
# sensor_frames: its items' names are checked by PerceptionNodeConfig.validate (distinct, named).
FREE_STRINGS = {(RecorderConfig, 'bag_path'), (SimConfig, 'ready_topic'),
                (PerceptionNodeConfig, 'sensor_frames')}
FIELDS = [(cls, name, ftype, rule) for cls in CONFIGS
          for name, (ftype, rule) in config_io.rules(cls).items()]
IDS = [f'{cls.__name__}.{name}' for cls, name, _, _ in FIELDS]


def _is_list(ftype) -> bool:
    return typing.get_origin(ftype) is list


def _bad_scalars(ftype, rule: Rule) -> list:
    """Return values of the field's (item) type that the rule must refuse."""
    bad: list = []
    if ftype is float:
        bad += [math.nan] + ([math.inf, -math.inf] if rule.finite else [])
    if ftype in (int, float):
        step = 1 if ftype is int else 1e-3
        if rule.low is not None:
            bad.append(ftype(rule.low - step))
        if rule.above is not None:
            bad += [ftype(rule.above), ftype(rule.above - step)]
        if rule.high is not None:
            bad.append(ftype(rule.high + step))
        if rule.below is not None:
            bad += [ftype(rule.below), ftype(rule.below + step)]
    if ftype is str:
        if rule.choices is not None:
            bad.append('bogus')
        if rule.prefix is not None:
            bad.append('no' + rule.prefix.replace('/', '-') + 'prefix')
    return bad


def bad_values(ftype, rule: Rule, default) -> list:
    """Return values the field's rule must refuse (lists: bad items, lengths, emptiness)."""
    if not _is_list(ftype):
        return _bad_scalars(ftype, rule) + ([''] if ftype is str and rule.nonempty else [])
    (item_type,) = typing.get_args(ftype)
    length = rule.length if rule.length is not None else max(len(default), 1)
    bad = [[item] + list(default[1:length]) for item in _bad_scalars(item_type, rule)]
    if rule.length is not None:
        bad += [list(default[:-1]), list(default) + list(default[:1])]
    if rule.nonempty:
        bad.append([])
    return bad


@pytest.mark.parametrize('cls, name, ftype, rule', FIELDS, ids=IDS)
def test_every_field_declares_a_rule_its_default_obeys(cls, name, ftype, rule):
    default = config_io.flatten(cls())[name]
    assert rule.accepts(default, ftype), f'default {default!r} breaks {rule.text(ftype)}'
    item_type = typing.get_args(ftype)[0] if _is_list(ftype) else ftype
    if item_type in (int, float):
        bounded = any(b is not None for b in (rule.low, rule.above, rule.high, rule.below))
        assert bounded or rule.choices is not None, f'{name}: a number needs a range'
    if item_type is str and (cls, name) not in FREE_STRINGS:
        assert rule.choices is not None or rule.nonempty or rule.prefix is not None, \
            f'{name}: a string needs choices or nonempty (or an entry in FREE_STRINGS)'
    assert bad_values(ftype, rule, default) or item_type is bool or (cls, name) in FREE_STRINGS


@pytest.mark.parametrize('cls, name, ftype, rule', FIELDS, ids=IDS)
def test_bad_values_are_refused_naming_field_and_rule(cls, name, ftype, rule):
    default = config_io.flatten(cls())[name]
    for value in bad_values(ftype, rule, default):
        with pytest.raises(ValueError) as error:
            config_io.from_flat(cls, {name: value})
        message = str(error.value)
        assert f'{name} = ' in message and rule.text(ftype) in message, message
        with pytest.raises(ValueError, match='refused: must be'):
            _with_value(cls(), name, value).validate()


def _with_value(config, dotted: str, value):
    """Return a copy of a nested config with one leaf replaced, bypassing the coercion."""
    head, _, rest = dotted.partition('.')
    if not rest:
        return dataclasses.replace(config, **{head: value})
    return dataclasses.replace(config, **{head: _with_value(getattr(config, head), rest, value)})


@pytest.mark.parametrize('cls', CONFIGS, ids=lambda c: c.__name__)
def test_defaults_load_and_validate(cls):
    cls().validate()
    assert config_io.from_flat(cls, {}) == cls()


def test_issue_12_run_time_values_are_refused():
    for cls, flat in [
            (PerceptionConfig, {'mvee.min_semi_axis': math.nan}),
            (PerceptionConfig, {'tracker.measurement_noise_pos': -0.1}),
            (PerceptionConfig, {'refinement.merge_threshold': math.nan}),
            (PerceptionConfig, {'tracker.match_gate': math.nan}),
            (PerceptionConfig, {'clustering.tol': -1.0}),
            (PerceptionConfig, {'clustering.covariance_prior_scale': math.nan}),
            (PerceptionConfig, {'tracker.max_missed_frames': -1}),
            (PerceptionConfig, {'clustering.dbscan_eps': math.nan}),
            (PerceptionConfig, {'clustering.weight_concentration_prior': -1.0}),
            (PerceptionConfig, {'clustering.hierarchical_linkage': 'bogus'}),
            (PerceptionNodeConfig, {'odom_max_dt': math.nan})]:
        with pytest.raises(ValueError, match=next(iter(flat)).replace('.', r'\.')):
            config_io.from_flat(cls, flat)


def test_list_parameters_accept_rclpy_arrays_and_check_each_item():
    config = config_io.from_flat(PlannerConfig, {'q_diag': array.array('d', [2, 2, 1, 1]),
                                                 'p_diag': (0.2, 0.2)})
    assert config.q_diag == [2.0, 2.0, 1.0, 1.0] and config.p_diag == [0.2, 0.2]
    assert type(config.q_diag) is list
    with pytest.raises(ValueError, match=r'q_diag = \[2\.0, -1\.0'):
        config_io.from_flat(PlannerConfig, {'q_diag': array.array('d', [2, -1, 1, 1])})
    with pytest.raises(ValueError, match='exactly 4 items'):
        config_io.from_flat(PlannerConfig, {'q_diag': array.array('d', [1, 1])})
    with pytest.raises(ValueError, match='expected a number'):
        config_io.from_flat(PlannerConfig, {'q_diag': ['a', 1.0, 1.0, 1.0]})


def test_every_refusal_is_reported_at_once():
    with pytest.raises(ValueError) as error:
        config_io.from_flat(PlannerNodeConfig, {'odom_timeout': math.nan, 'log_period': -1.0})
    assert 'odom_timeout = nan' in str(error.value) and 'log_period = -1.0' in str(error.value)


def test_rule_text_reads_like_the_bounds():
    assert Rule(above=0.0, below=1.0).text() == 'finite and in (0.0, 1.0)'
    assert Rule(low=0, high=3).text(int) == 'in [0, 3]'
    assert Rule(choices=('a', 'b')).text(str) == "one of 'a', 'b'"
    assert Rule(length=2, low=0.0).text(list[float]) == 'exactly 2 items, each finite and >= 0.0'
    with pytest.raises(TypeError):
        Rule(low=0.0, above=0.0)


def test_cross_field_checks_remain():
    with pytest.raises(ValueError, match='physics_rate_hz must be >= sensor_rate_hz'):
        config_io.from_flat(SimConfig, {'physics_rate_hz': 10.0, 'sensor_rate_hz': 20.0})
    with pytest.raises(ValueError, match='min_range_m < max_range_m'):
        config_io.from_flat(SimConfig, {'lidar.min_range_m': 5.0, 'lidar.max_range_m': 5.0})
    with pytest.raises(ValueError, match='use_points, use_scan'):
        config_io.from_flat(PerceptionNodeConfig, {'use_points': False, 'use_scan': False})
