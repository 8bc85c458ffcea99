"""Declare a config dataclass's fields as ROS parameters (same names) and build it back."""

from __future__ import annotations

import dataclasses
from typing import Any

from rclpy.node import Node


def declare_config(node: Node, config_type: type, prefix: str = "") -> Any:
    """``config_type`` built from parameters ``prefix.field`` (defaults = the dataclass's)."""
    defaults = config_type()
    values = {}
    for field in dataclasses.fields(config_type):
        default = getattr(defaults, field.name)
        if dataclasses.is_dataclass(default):
            continue
        name = f"{prefix}.{field.name}" if prefix else field.name
        declared = list(default) if isinstance(default, tuple) else default
        value = node.declare_parameter(name, declared).value
        values[field.name] = tuple(value) if isinstance(default, tuple) else value
    return dataclasses.replace(defaults, **values)
