"""Declare a config dataclass as ROS parameters: defaults, descriptions, validation at set time."""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, TypeVar

from ellipsoid_common import config_io
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node

C = TypeVar('C')


def declare_config(node: Node, cls: type[C], on_change: Callable[[C], None] | None = None) -> C:
    """
    Declare every leaf field of ``cls`` as a parameter and return the typed config.

    Values from ``--params-file`` or ``-p`` override the dataclass defaults. A later
    ``ros2 param set`` is checked by building the whole config again (``validate()`` included)
    and is rejected with the reason when that fails; ``on_change`` gets the new config.

    :param node: the node that owns the parameters.
    :param cls: a config dataclass built with :func:`ellipsoid_common.config_io.describe`.
    :param on_change: called with the new config after an accepted change.
    """
    defaults = config_io.flatten(cls())
    texts = config_io.descriptions(cls)
    for name, default in defaults.items():
        node.declare_parameter(name, default, ParameterDescriptor(description=texts[name]))
    values = {name: node.get_parameter(name).value for name in defaults}
    config = config_io.from_flat(cls, values)

    def check(params: list[Any]) -> SetParametersResult:
        candidate = dict(values)
        for param in params:
            if param.name in candidate:
                candidate[param.name] = param.value
        try:
            new_config = config_io.from_flat(cls, candidate)
        except (ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        values.update(candidate)
        if on_change is not None:
            on_change(new_config)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)
    return config


def replace(config: C, **changes: Any) -> C:
    """Return a copy of a config with some fields changed (thin alias for readability)."""
    return dataclasses.replace(config, **changes)
