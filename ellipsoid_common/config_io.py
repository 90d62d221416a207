"""
Typed configs as nested dataclasses, flattened to ROS parameter names and back.

One mechanism serves every node: a config dataclass whose fields carry a ``description`` in their
metadata is flattened to dotted names (``clustering.max_iter``) that the node declares as ROS
parameters, and the same YAML file (``<node>: ros__parameters: ...``) loads it without ROS.
Field types are bool, int, float, str or lists of them: ROS parameters have no ``None``.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
import typing
from typing import Any, Mapping, TypeVar

import yaml

C = TypeVar('C')


def describe(default: Any, description: str, **kwargs: Any) -> Any:
    """
    Declare a config field with a default and the description its ROS parameter shows.

    :param default: the default value (lists are copied per instance).
    :param description: one line for ``ParameterDescriptor.description``; say the unit.
    """
    metadata = {'description': description}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata=metadata,
                                 **kwargs)
    return dataclasses.field(default=default, metadata=metadata, **kwargs)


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
    out: dict[str, str] = {}
    hints = _field_types(cls)
    for field in dataclasses.fields(cls):
        ftype = hints[field.name]
        name = prefix + field.name
        if dataclasses.is_dataclass(ftype):
            out.update(descriptions(ftype, name + '.'))
        else:
            out[name] = field.metadata.get('description', name)
    return out


def _coerce(value: Any, ftype: Any, name: str) -> Any:
    """Convert a YAML/ROS value to the field's declared type, or raise ``ValueError``."""
    origin = typing.get_origin(ftype)
    if origin in (list, tuple):
        (item_type,) = typing.get_args(ftype)[:1] or (float,)
        if not isinstance(value, (list, tuple)):
            raise ValueError(f'{name}: expected a list, got {value!r}')
        return [_coerce(v, item_type, name) for v in value]
    if ftype is bool:
        if not isinstance(value, bool):
            raise ValueError(f'{name}: expected true/false, got {value!r}')
        return value
    if ftype is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f'{name}: expected an integer, got {value!r}')
        return value
    if ftype is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'{name}: expected a number, got {value!r}')
        return float(value)
    if ftype is str:
        if not isinstance(value, str):
            raise ValueError(f'{name}: expected a string, got {value!r}')
        return value
    return value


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
    validate = getattr(config, 'validate', None)
    if callable(validate) and not prefix:
        validate()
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
