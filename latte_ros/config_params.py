"""A config dataclass from a node's parameters as a graph file gives them (no rclpy).

The names are those ``nodes.params.declare_config`` declares (both walk a config with
``build_config``): ``field``, ``prefix.field``, ``dict_field.key``. Work done after the graph (the backfill's ground segmentation) uses this
to run with the settings the graph's nodes ran with.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping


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


def build_config(config_type: type, value_of: Callable[[str, Any], Any], prefix: str = "",
                 defaults: Any = None, nested: bool = True) -> Any:
    """``config_type`` (its defaults, or ``defaults``) with each field's value from
    ``value_of(name, default)``: a scalar or tuple field is one name (``prefix.field``), a
    dict field one per key (``field.key``), a dict of dataclasses one per key and field
    (``noise.Car.jerk_std``); a dataclass field is walked the same way with ``nested``, else
    kept as it is."""
    defaults = config_type() if defaults is None else defaults
    values = {}
    for field in dataclasses.fields(config_type):
        default = getattr(defaults, field.name)
        name = f"{prefix}.{field.name}" if prefix else field.name
        if dataclasses.is_dataclass(default):
            if nested:
                values[field.name] = build_config(type(default), value_of, name, default, nested)
        elif isinstance(default, dict):
            values[field.name] = {
                key: build_config(type(item), value_of, f"{name}.{key}", item, nested)
                if dataclasses.is_dataclass(item) else value_of(f"{name}.{key}", item)
                for key, item in default.items()}
        else:
            values[field.name] = value_of(name, default)
    return dataclasses.replace(defaults, **values)


def config_from_parameters(config_type: type, parameters: Mapping[str, Any], prefix: str = "",
                           defaults: Any = None) -> Any:
    """``config_type`` (its defaults, or ``defaults``) with the fields ``parameters`` name;
    other names are the node's own parameters and are left alone. A value of the wrong type
    raises ValueError naming the parameter."""
    def value_of(name: str, default: Any) -> Any:
        return _typed(parameters[name], default, name) if name in parameters else default

    return build_config(config_type, value_of, prefix, defaults)
