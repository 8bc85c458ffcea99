"""A config dataclass from a node's parameters as a graph file gives them (no rclpy).

The names are those ``nodes.params.declare_config`` declares: ``field``, ``prefix.field``,
``dict_field.key``. Work done after the graph (the backfill's ground segmentation) uses this
to run with the settings the graph's nodes ran with.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping


def _typed(value: Any, default: Any, name: str) -> Any:
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"parameter {name}: expected a list, got {value!r}")
        return tuple(value)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"parameter {name}: expected true or false, got {value!r}")
        return value
    if isinstance(default, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"parameter {name}: expected a number, got {value!r}")
        return float(value) if isinstance(default, float) else int(value)
    return value


def config_from_parameters(config_type: type, parameters: Mapping[str, Any], prefix: str = "",
                           defaults: Any = None) -> Any:
    """``config_type`` (its defaults, or ``defaults``) with the fields ``parameters`` name;
    other names are the node's own parameters and are left alone. A value of the wrong type
    raises ValueError naming the parameter."""
    defaults = config_type() if defaults is None else defaults
    values = {}
    for field in dataclasses.fields(config_type):
        default = getattr(defaults, field.name)
        name = f"{prefix}.{field.name}" if prefix else field.name
        if dataclasses.is_dataclass(default):
            values[field.name] = config_from_parameters(type(default), parameters, name, default)
        elif isinstance(default, dict):
            values[field.name] = {
                key: config_from_parameters(type(item), parameters, f"{name}.{key}", item)
                if dataclasses.is_dataclass(item) else _typed(parameters.get(f"{name}.{key}", item), item, name)
                for key, item in default.items()}
        elif name in parameters:
            values[field.name] = _typed(parameters[name], default, name)
    return dataclasses.replace(defaults, **values)
