"""Build messages either as rclpy message objects or as rosbags dataclasses.

Both are made from keyword fields, so every encoder in msgs_util is written once and serves
the nodes (rclpy) and the bag readers/writers (rosbags) alike.
"""

from __future__ import annotations

import array
import importlib
from typing import Any, Protocol

import numpy as np


class MessageFactory(Protocol):
    def new(self, typename: str, **fields: Any) -> Any: ...
    def byte_buffer(self, buffer: Any) -> Any: ...


class RclpyFactory:
    """rclpy message classes, e.g. ``sensor_msgs/msg/PointCloud2``."""

    def new(self, typename: str, **fields: Any) -> Any:
        package, _, name = typename.split("/")
        cls = getattr(importlib.import_module(f"{package}.msg"), name)
        msg = cls()
        for key, value in fields.items():
            setattr(msg, key, value)
        return msg

    def byte_buffer(self, buffer: Any) -> Any:
        # The fast path for large uint8[] fields: numpy views or memoryviews cost 60-130 ms.
        out = array.array("B")
        out.frombytes(memoryview(np.ascontiguousarray(buffer)).cast("B") if isinstance(buffer, np.ndarray)
                      else memoryview(buffer).cast("B"))
        return out


_BASE_DEFAULTS = {"bool": False, "string": ""}


class RosbagsFactory:
    """Dataclasses of a rosbags typestore (all fields required: missing ones get defaults)."""

    def __init__(self, typestore: Any) -> None:
        self.typestore = typestore

    def new(self, typename: str, **fields: Any) -> Any:
        cls = self.typestore.types[typename]
        _, defs = self.typestore.fielddefs[typename]
        # ROS 1 spells some fields in capitals (CameraInfo K, D, P, R): match case-insensitively.
        by_lower = {key.lower(): value for key, value in fields.items()}
        values = {}
        for name, desc in defs:
            values[name] = by_lower[name.lower()] if name.lower() in by_lower else self._default(desc)
        unknown = set(by_lower) - {name.lower() for name in values}
        if unknown:
            raise TypeError(f"{typename} has no field(s) {sorted(unknown)}")
        return cls(**values)

    def _default(self, desc: tuple) -> Any:
        kind, spec = int(desc[0]), desc[1]
        if kind == 1:  # BASE
            base = spec[0]
            return _BASE_DEFAULTS.get(base, 0.0 if base.startswith("float") else 0)
        if kind == 2:  # NAME
            return self.new(spec)
        if kind == 3:  # ARRAY of fixed length
            element, length = spec
            if int(element[0]) == 1 and element[1][0] not in _BASE_DEFAULTS:
                return np.zeros(length, dtype=_numpy_type(element[1][0]))
            return [self._default(element) for _ in range(length)]
        # SEQUENCE
        element = spec[0]
        if int(element[0]) == 1 and element[1][0] not in _BASE_DEFAULTS:
            return np.zeros(0, dtype=_numpy_type(element[1][0]))
        return []

    def byte_buffer(self, buffer: Any) -> Any:
        if isinstance(buffer, np.ndarray):
            return np.ascontiguousarray(buffer).view(np.uint8).reshape(-1)
        return np.frombuffer(buffer, dtype=np.uint8)


def _numpy_type(base: str) -> np.dtype:
    aliases = {"byte": "uint8", "char": "uint8", "octet": "uint8"}
    return np.dtype(aliases.get(base, base))


RCLPY = RclpyFactory()


def stamp_fields(stamp_ns: int) -> dict[str, int]:
    return {"sec": int(stamp_ns // 1_000_000_000), "nanosec": int(stamp_ns % 1_000_000_000)}


def stamp_to_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header(factory: MessageFactory, stamp_ns: int, frame_id: str) -> Any:
    return factory.new("std_msgs/msg/Header", stamp=factory.new("builtin_interfaces/msg/Time", **stamp_fields(stamp_ns)),
                       frame_id=frame_id)
