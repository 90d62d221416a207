"""Declare a config dataclass as ROS parameters: defaults, descriptions, validation at set time."""
from __future__ import annotations

import array
import dataclasses
import typing
from typing import Any, Callable, Iterable, TypeVar

from ellipsoid_common import config_io
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

C = TypeVar('C')
# The parameter type of an empty list default, by item type (rclpy cannot infer it from []).
ARRAY_TYPES = {bool: Parameter.Type.BOOL_ARRAY, int: Parameter.Type.INTEGER_ARRAY,
               float: Parameter.Type.DOUBLE_ARRAY, str: Parameter.Type.STRING_ARRAY}


def plain_value(value: Any) -> Any:
    """Return a parameter value as the config holds it: rclpy's array('d'/'q') as a list."""
    if isinstance(value, (array.array, tuple)):
        return list(value)
    return value


def descriptor(description: str, constraints: str) -> ParameterDescriptor:
    """Return the descriptor of a config parameter: its description and its rule in words."""
    return ParameterDescriptor(description=description, additional_constraints=constraints)


def declare_parameter(node: Node, name: str, default: Any, ftype: Any,
                      description: ParameterDescriptor) -> None:
    """
    Declare one parameter with its default.

    An empty list is declared by its item type: from ``[]`` rclpy infers a byte array and then
    refuses every string or number list given for it.
    """
    if not (isinstance(default, list) and not default):
        node.declare_parameter(name, default, description)
        return
    kind = ARRAY_TYPES[typing.get_args(ftype)[0]]
    node.declare_parameter(name, kind, description)
    try:
        node.get_parameter(name)
    except ParameterUninitializedException:   # no override given: the default, typed
        node.set_parameters([Parameter(name, kind, [])])


def declare_config(node: Node, cls: type[C], on_change: Callable[[C], None] | None = None) -> C:
    """
    Declare every leaf field of ``cls`` as a parameter and return the typed config.

    Values from ``--params-file`` or ``-p`` override the dataclass defaults; the config is
    built and validated (every field's rule, then ``validate()``), so a bad start-up value
    raises ``ValueError`` with the reason. A later ``set_parameters`` is checked the same way
    on the whole candidate config and refused with the reason when that fails (the parameter
    keeps its old value). Accepted changes are applied only after every callback of the node
    accepted them (a post-set callback), and ``on_change`` then gets the new config.

    :param node: the node that owns the parameters.
    :param cls: a config dataclass built with :func:`ellipsoid_common.config_io.describe`.
    :param on_change: called with the new config after an accepted change.
    """
    defaults = config_io.flatten(cls())
    texts = config_io.descriptions(cls)
    rules = config_io.rules(cls)
    for name, default in defaults.items():
        ftype, rule = rules[name]
        declare_parameter(node, name, default, ftype, descriptor(texts[name], rule.text(ftype)))
    values = {name: plain_value(node.get_parameter(name).value) for name in defaults}
    config = config_io.from_flat(cls, values)

    def candidate(params: Iterable[Any]) -> dict[str, Any] | None:
        """Return the flat values with the changes to this config, or None if none are."""
        changes = {p.name: plain_value(p.value) for p in params if p.name in values}
        return {**values, **changes} if changes else None

    def check(params: list[Any]) -> SetParametersResult:
        flat = candidate(params)
        if flat is not None:
            try:
                config_io.from_flat(cls, flat)
            except (ValueError, TypeError) as error:
                return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def apply(params: list[Any]) -> None:
        flat = candidate(params)
        if flat is None:
            return
        new_config = config_io.from_flat(cls, flat)
        values.update(flat)
        if on_change is not None:
            on_change(new_config)

    node.add_on_set_parameters_callback(check)
    node.add_post_set_parameters_callback(apply)
    return config


def replace(config: C, **changes: Any) -> C:
    """Return a copy of a config with some fields changed (thin alias for readability)."""
    return dataclasses.replace(config, **changes)
