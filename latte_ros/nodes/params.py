"""Declare a config dataclass's fields as ROS parameters (same names) and build it back.

Scalars and tuples map to one parameter each; a dict field maps to one parameter per key
(``gate_m.Car``), and a dict of dataclasses to one per key and field (``noise.Car.jerk_std``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from rclpy.node import Node


def _declare(node: Node, name: str, default: Any) -> Any:
    declared = list(default) if isinstance(default, tuple) else default
    value = node.declare_parameter(name, declared).value
    return tuple(value) if isinstance(default, tuple) else value


def declare_config(node: Node, config_type: type, prefix: str = "", defaults: Any = None) -> Any:
    """``config_type`` built from parameters ``prefix.field`` (defaults = the dataclass's)."""
    defaults = config_type() if defaults is None else defaults
    values = {}
    for field in dataclasses.fields(config_type):
        default = getattr(defaults, field.name)
        name = f"{prefix}.{field.name}" if prefix else field.name
        if dataclasses.is_dataclass(default):
            continue
        if isinstance(default, dict):
            values[field.name] = {
                key: declare_config(node, type(item), f"{name}.{key}", item) if dataclasses.is_dataclass(item)
                else _declare(node, f"{name}.{key}", item) for key, item in default.items()}
        else:
            values[field.name] = _declare(node, name, default)
    return dataclasses.replace(defaults, **values)
