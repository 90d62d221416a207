"""
Typed configs as nested dataclasses, flattened to ROS parameter names and back.

One mechanism serves every node: a config dataclass whose fields carry a ``description`` in their
metadata is flattened to dotted names (``clustering.max_iter``) that the node declares as ROS
parameters, and the same YAML file (``<node>: ros__parameters: ...``) loads it without ROS.
Field types are bool, int, float, str or lists of them: ROS parameters have no ``None``.

Each field also declares its :class:`Rule` (range, known values, finiteness), and
:func:`validate_fields` applies every rule: a config's ``validate()`` calls it (then checks
what spans fields, such as ``low < high``), and :func:`from_flat` calls ``validate()``, so a
value is refused with the same reason from a YAML file, from Python and from ``set_parameters``.
"""
from __future__ import annotations

import array
import dataclasses
import functools
import math
import numbers
from pathlib import Path
import typing
from typing import Any, Mapping, TypeVar

import yaml

C = TypeVar('C')


@dataclasses.dataclass(frozen=True)
class Rule:
    """
    The values a config field accepts besides its type: the one rule every node applies.

    Numbers must be finite (unless ``finite=False``) and within the bounds: ``low``/``high``
    inclusive, ``above``/``below`` exclusive. ``choices`` lists the known values. For a list
    field every item obeys the rule, ``length`` is the exact item count and ``nonempty`` asks
    for at least one; for a string ``nonempty`` refuses ``''`` and ``prefix`` is required.
    """

    low: float | None = None
    high: float | None = None
    above: float | None = None
    below: float | None = None
    choices: tuple[Any, ...] | None = None
    finite: bool = True
    length: int | None = None
    nonempty: bool = False
    prefix: str | None = None

    def __post_init__(self) -> None:
        """Refuse a rule with two bounds on one side (a typo in a config class)."""
        if self.low is not None and self.above is not None:
            raise TypeError('a rule takes low or above, not both')
        if self.high is not None and self.below is not None:
            raise TypeError('a rule takes high or below, not both')

    def text(self, ftype: Any = float) -> str:
        """Return the rule in words, e.g. ``'finite and in (0, 1]'``, for messages and docs."""
        if _is_list(ftype):
            (item_type,) = typing.get_args(ftype)[:1] or (float,)
            count = (f'exactly {self.length} items' if self.length is not None
                     else 'at least one item' if self.nonempty else 'any number of items')
            item = self._item_text(item_type, in_list=True)
            return count + (f', each {item}' if item else '')
        return self._item_text(ftype)

    def _item_text(self, ftype: Any, in_list: bool = False) -> str:
        parts = []
        if ftype is float and self.finite:
            parts.append('finite')
        if self.choices is not None:
            parts.append('one of ' + ', '.join(repr(c) for c in self.choices))
        bounds = self._bounds_text()
        if bounds:
            parts.append(bounds)
        if ftype is str and self.nonempty and not in_list:
            parts.append('not empty')
        if self.prefix is not None:
            parts.append(f'starting with {self.prefix!r}')
        return ' and '.join(parts)

    def _bounds_text(self) -> str:
        low = self.low if self.low is not None else self.above
        high = self.high if self.high is not None else self.below
        if low is not None and high is not None:
            left = '[' if self.low is not None else '('
            right = ']' if self.high is not None else ')'
            return f'in {left}{low!r}, {high!r}{right}'
        if low is not None:
            return f'{">=" if self.low is not None else ">"} {low!r}'
        if high is not None:
            return f'{"<=" if self.high is not None else "<"} {high!r}'
        return ''

    def accepts(self, value: Any, ftype: Any = float) -> bool:
        """Return whether a value of the field's type obeys the rule."""
        if _is_list(ftype):
            (item_type,) = typing.get_args(ftype)[:1] or (float,)
            if self.length is not None and len(value) != self.length:
                return False
            if self.nonempty and not value:
                return False
            return all(self._accepts_item(item, item_type, in_list=True) for item in value)
        return self._accepts_item(value, ftype)

    def _accepts_item(self, value: Any, ftype: Any, in_list: bool = False) -> bool:
        if self.choices is not None and value not in self.choices:
            return False
        if ftype is str:
            return ((in_list or not self.nonempty or value != '')
                    and (self.prefix is None or value.startswith(self.prefix)))
        if ftype is bool or not isinstance(value, numbers.Real):
            return True
        if math.isnan(value) or (self.finite and not math.isfinite(value)):
            return False
        return ((self.low is None or value >= self.low)
                and (self.above is None or value > self.above)
                and (self.high is None or value <= self.high)
                and (self.below is None or value < self.below))


def describe(default: Any, description: str, *, low: float | None = None,
             high: float | None = None, above: float | None = None,
             below: float | None = None, choices: tuple[Any, ...] | None = None,
             finite: bool = True, length: int | None = None, nonempty: bool = False,
             prefix: str | None = None, **kwargs: Any) -> Any:
    """
    Declare a config field: its default, the description its ROS parameter shows, its rule.

    :param default: the default value (lists are copied per instance); it must obey the rule.
    :param description: one line for ``ParameterDescriptor.description``; say the unit.
    :param low: smallest value accepted (inclusive); ``above``: exclusive lower bound.
    :param high: largest value accepted (inclusive); ``below``: exclusive upper bound.
    :param choices: the known values of the field (e.g. method names).
    :param finite: refuse inf (NaN is always refused).
    :param length: list fields: the exact number of items.
    :param nonempty: strings: refuse ``''``; lists: refuse ``[]``.
    :param prefix: strings (or string items): the prefix they must start with.
    """
    rule = Rule(low=low, high=high, above=above, below=below,
                choices=tuple(choices) if choices is not None else None, finite=finite,
                length=length, nonempty=nonempty, prefix=prefix)
    metadata = {'description': description, 'rule': rule}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata=metadata,
                                 **kwargs)
    return dataclasses.field(default=default, metadata=metadata, **kwargs)


def _is_list(ftype: Any) -> bool:
    return typing.get_origin(ftype) in (list, tuple)


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def flatten(config: Any, prefix: str = '') -> dict[str, Any]:
    """Return ``{dotted_name: value}`` for every leaf field of a (nested) config dataclass."""
    flat: dict[str, Any] = {}
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        name = prefix + field.name
        if dataclasses.is_dataclass(value):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def descriptions(cls: type, prefix: str = '') -> dict[str, str]:
    """Return ``{dotted_name: description}`` for every leaf field of a config dataclass type."""
    return {name: field.metadata.get('description', name)
            for name, (field, _) in _leaves(cls, prefix).items()}


def rules(cls: type, prefix: str = '') -> dict[str, tuple[Any, Rule]]:
    """Return ``{dotted_name: (field type, rule)}`` for every leaf field of a config type."""
    return {name: (ftype, field.metadata.get('rule', Rule()))
            for name, (field, ftype) in _leaves(cls, prefix).items()}


@functools.lru_cache(maxsize=None)
def _leaves(cls: type, prefix: str) -> dict[str, tuple[dataclasses.Field, Any]]:
    """Return ``{dotted_name: (field, type)}`` of the leaves (cached: type hints are slow)."""
    out: dict[str, tuple[dataclasses.Field, Any]] = {}
    hints = _field_types(cls)
    for field in dataclasses.fields(cls):
        ftype = hints[field.name]
        name = prefix + field.name
        if dataclasses.is_dataclass(ftype):
            out.update(_leaves(ftype, name + '.'))
        else:
            out[name] = (field, ftype)
    return out


def _coerce(value: Any, ftype: Any, name: str) -> Any:
    """Convert a YAML/ROS value to the field's declared type, or raise ``ValueError``."""
    if _is_list(ftype):
        (item_type,) = typing.get_args(ftype)[:1] or (float,)
        # rclpy gives array('d') / array('q') for double and integer array parameters.
        if not isinstance(value, (list, tuple, array.array)):
            raise ValueError(f'{name}: expected a list, got {value!r}')
        return [_coerce(v, item_type, name) for v in value]
    if ftype is bool:
        if not isinstance(value, bool):
            raise ValueError(f'{name}: expected true/false, got {value!r}')
        return value
    if ftype is int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f'{name}: expected an integer, got {value!r}')
        return int(value)
    if ftype is float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f'{name}: expected a number, got {value!r}')
        return float(value)
    if ftype is str:
        if not isinstance(value, str):
            raise ValueError(f'{name}: expected a string, got {value!r}')
        return value
    return value


def refusal(name: str, value: Any, ftype: Any, rule: Rule) -> str | None:
    """Return why ``value`` is refused for the field ``name`` (None when it is valid)."""
    try:
        value = _coerce(value, ftype, name)
    except ValueError as error:
        return str(error)
    if rule.accepts(value, ftype):
        return None
    return f'{name} = {value!r} refused: must be {rule.text(ftype)}'


def validate_fields(config: Any) -> None:
    """
    Apply every field's rule to a (nested) config; raise one ``ValueError`` naming each refusal.

    The one rule of every node: the same check runs when a config is loaded from YAML, built
    in Python (``validate()``), declared as ROS parameters and set at run time.
    """
    values = flatten(config)
    reasons = [reason for name, (ftype, rule) in rules(type(config)).items()
               if (reason := refusal(name, values[name], ftype, rule)) is not None]
    if reasons:
        raise ValueError('; '.join(reasons))


def validate(config: Any) -> None:
    """Check a config the way nodes do: its own validate method if it has one, else each field."""
    check = getattr(config, 'validate', None)
    if callable(check):
        check()
    else:
        validate_fields(config)


def from_flat(cls: type[C], flat: Mapping[str, Any], prefix: str = '',
              strict: bool = True) -> C:
    """
    Build a config dataclass from dotted names; missing names keep their defaults.

    :param strict: raise ``ValueError`` on names that match no field (typos in YAML).
    """
    hints = _field_types(cls)
    kwargs: dict[str, Any] = {}
    known = set()
    for field in dataclasses.fields(cls):
        ftype = hints[field.name]
        name = prefix + field.name
        if dataclasses.is_dataclass(ftype):
            kwargs[field.name] = from_flat(ftype, flat, name + '.', strict=False)
            known.update(k for k in flat if k.startswith(name + '.'))
        elif name in flat:
            kwargs[field.name] = _coerce(flat[name], ftype, name)
            known.add(name)
    if strict and not prefix:
        unknown = sorted(set(flat) - known)
        if unknown:
            raise ValueError(f'unknown parameter(s) for {cls.__name__}: {", ".join(unknown)}')
    config = cls(**kwargs)
    if not prefix:
        validate(config)
    return config


def _flatten_mapping(mapping: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in mapping.items():
        name = prefix + str(key)
        if isinstance(value, Mapping):
            flat.update(_flatten_mapping(value, name + '.'))
        else:
            flat[name] = value
    return flat


def from_dict(cls: type[C], mapping: Mapping[str, Any]) -> C:
    """Build a config from a nested or dotted mapping (what a YAML file holds)."""
    return from_flat(cls, _flatten_mapping(mapping))


def load_ros_params_yaml(path: str | Path, node_name: str) -> dict[str, Any]:
    """Return the flat ``ros__parameters`` of ``node_name`` (or ``/**``) from a ROS params file."""
    with open(path, encoding='utf-8') as stream:
        document = yaml.safe_load(stream) or {}
    merged: dict[str, Any] = {}
    for key in ('/**', node_name, '/' + node_name):
        section = document.get(key, {}) or {}
        merged.update(_flatten_mapping(section.get('ros__parameters', {}) or {}))
    merged.pop('use_sim_time', None)
    return merged


def from_ros_params_yaml(cls: type[C], path: str | Path, node_name: str,
                         ignore: tuple[type, ...] = ()) -> C:
    """
    Load a config from the same YAML file the node gets with ``--params-file``.

    :param ignore: other config classes whose parameters share the node's
        ``ros__parameters`` section (e.g. its topics); their names are skipped, while names
        known to no class still raise ``ValueError`` (typos).
    """
    flat = load_ros_params_yaml(path, node_name)
    shared = {name for other in ignore for name in flatten(other())}
    return from_flat(cls, {name: value for name, value in flat.items() if name not in shared})
