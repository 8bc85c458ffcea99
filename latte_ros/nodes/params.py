"""Declare a config dataclass's fields as ROS parameters (same names) and build it back.

Scalars and tuples map to one parameter each; a dict field maps to one parameter per key
(``gate_m.Car``), and a dict of dataclasses to one per key and field (``noise.Car.jerk_std``).
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node

from latte_ros.config_params import build_config


def _declare(node: Node, name: str, default: Any) -> Any:
    declared = list(default) if isinstance(default, tuple) else default
    value = node.declare_parameter(name, declared).value
    return tuple(value) if isinstance(default, tuple) else value


def declare_config(node: Node, config_type: type, prefix: str = "", defaults: Any = None) -> Any:
    """``config_type`` built from parameters ``prefix.field`` (defaults = the dataclass's);
    nested dataclass fields keep their defaults."""
    return build_config(config_type, lambda name, default: _declare(node, name, default), prefix, defaults,
                        nested=False)
