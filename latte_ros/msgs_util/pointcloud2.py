"""PointCloud2 <-> numpy structured arrays, vectorized (no per-point Python loops)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

# sensor_msgs/PointField datatype constants -> numpy base type.
DATATYPES: dict[int, np.dtype] = {
    1: np.dtype(np.int8), 2: np.dtype(np.uint8), 3: np.dtype(np.int16), 4: np.dtype(np.uint16),
    5: np.dtype(np.int32), 6: np.dtype(np.uint32), 7: np.dtype(np.float32), 8: np.dtype(np.float64),
}
_DATATYPE_OF = {dtype.newbyteorder("="): code for code, dtype in DATATYPES.items()}


class MalformedMessageError(ValueError):
    """A message whose declared layout does not match its content."""


@dataclass(frozen=True)
class FieldSpec:
    """A PointField as plain data: name, byte offset, datatype code, element count."""

    name: str
    offset: int
    datatype: int
    count: int = 1


def cloud_dtype(fields: Sequence[Any], point_step: int, is_bigendian: bool = False) -> np.dtype:
    """Structured dtype of one point, from PointField-like objects, padded to ``point_step``."""
    names, formats, offsets = [], [], []
    byte_order = ">" if is_bigendian else "<"
    occupied: list[tuple[int, int, str]] = []
    for field in fields:
        if field.datatype not in DATATYPES:
            raise MalformedMessageError(f"field {field.name!r} has unknown PointField datatype {field.datatype}")
        if field.name in names:
            raise MalformedMessageError(f"field {field.name!r} appears twice")
        base = DATATYPES[field.datatype].newbyteorder(byte_order)
        count = max(int(field.count), 1)
        size = base.itemsize * count
        start, end = int(field.offset), int(field.offset) + size
        if end > point_step:
            raise MalformedMessageError(
                f"field {field.name!r} (bytes {start}..{end}) does not fit in point_step {point_step}")
        for other_start, other_end, other_name in occupied:
            if start < other_end and other_start < end:
                raise MalformedMessageError(f"fields {other_name!r} and {field.name!r} overlap")
        occupied.append((start, end, field.name))
        names.append(field.name)
        formats.append(base if count == 1 else np.dtype((base, (count,))))
        offsets.append(start)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})


def decode_cloud(msg: Any, skip_nans: bool = False, keep_organized: bool = False) -> np.ndarray:
    """Structured array of a PointCloud2 (rclpy or rosbags message); zero-copy when possible.

    ``skip_nans`` drops points with a NaN/inf in x, y or z (flattening an organized cloud);
    ``keep_organized`` returns shape (height, width) instead of (height * width,).
    """
    height, width, point_step, row_step = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    dtype = cloud_dtype(msg.fields, point_step, bool(msg.is_bigendian))
    if width * point_step > row_step and height > 0 and width > 0:
        raise MalformedMessageError(f"row_step {row_step} is smaller than width {width} x point_step {point_step}")
    data = _as_bytes(msg.data)
    expected = row_step * height
    if len(data) != expected:
        raise MalformedMessageError(
            f"PointCloud2 data has {len(data)} bytes, but height {height} x row_step {row_step} = {expected}")
    if height * width == 0:
        points = np.zeros(0, dtype=dtype)
    elif row_step == width * point_step:
        points = np.frombuffer(data, dtype=dtype, count=height * width)
    else:  # rows padded beyond width * point_step
        rows = np.frombuffer(data, dtype=np.uint8).reshape(height, row_step)[:, : width * point_step]
        points = np.ascontiguousarray(rows).view(dtype).reshape(-1)
    if skip_nans:
        return points[finite_xyz_mask(points)]
    return points.reshape(height, width) if keep_organized else points


def _as_bytes(data: Any) -> memoryview:
    if isinstance(data, np.ndarray):
        return memoryview(np.ascontiguousarray(data).view(np.uint8).reshape(-1))
    return memoryview(data).cast("B")


def finite_xyz_mask(points: np.ndarray) -> np.ndarray:
    names = [n for n in ("x", "y", "z") if n in (points.dtype.names or ())]
    mask = np.ones(points.shape, dtype=bool)
    for name in names:
        mask &= np.isfinite(points[name])
    return mask


def xyz_array(points: np.ndarray, dtype: np.dtype = np.float32) -> np.ndarray:
    """(N, 3) array of the x, y, z fields of a structured cloud."""
    names = points.dtype.names or ()
    missing = [n for n in ("x", "y", "z") if n not in names]
    if missing:
        raise MalformedMessageError(f"cloud has no {', '.join(missing)} field(s); fields: {list(names)}")
    flat = points.reshape(-1)
    out = np.empty((flat.shape[0], 3), dtype=dtype)
    out[:, 0], out[:, 1], out[:, 2] = flat["x"], flat["y"], flat["z"]
    return out


def field_specs(dtype: np.dtype) -> list[FieldSpec]:
    """PointField specs of a structured dtype (subarray fields become count > 1)."""
    if dtype.names is None:
        raise ValueError("a point cloud must be a numpy structured array")
    specs = []
    for name in dtype.names:
        field_dtype, offset = dtype.fields[name][:2]
        base, count = (field_dtype.base, int(np.prod(field_dtype.shape))) if field_dtype.shape else (field_dtype, 1)
        code = _DATATYPE_OF.get(base.newbyteorder("="))
        if code is None:
            raise ValueError(f"field {name!r} has dtype {base}, which PointCloud2 cannot hold")
        specs.append(FieldSpec(name, int(offset), code, count))
    return specs


def encode_cloud_bytes(points: np.ndarray) -> tuple[list[FieldSpec], int, bool, bytes | np.ndarray]:
    """(fields, point_step, is_bigendian, contiguous buffer) of a structured array."""
    flat = np.ascontiguousarray(points.reshape(-1))
    big = any(flat.dtype.fields[n][0].base.byteorder == ">" for n in flat.dtype.names)
    return field_specs(flat.dtype), flat.dtype.itemsize, big, flat


def make_xyz_points(points_xyz: np.ndarray, **extra_fields: np.ndarray) -> np.ndarray:
    """Structured float32 x, y, z cloud plus extra per-point fields (dtype of each array kept)."""
    points_xyz = np.asarray(points_xyz)
    descr = [("x", np.float32), ("y", np.float32), ("z", np.float32)]
    descr += [(name, np.asarray(values).dtype) for name, values in extra_fields.items()]
    out = np.empty(len(points_xyz), dtype=descr)
    out["x"], out["y"], out["z"] = points_xyz[:, 0], points_xyz[:, 1], points_xyz[:, 2]
    for name, values in extra_fields.items():
        out[name] = values
    return out


def with_fields(points: np.ndarray, **columns: np.ndarray) -> np.ndarray:
    """``points`` (structured) with ``columns`` added as fields, replacing same-named ones."""
    keep = [n for n in (points.dtype.names or ()) if n not in columns]
    descr = [(n, points.dtype.fields[n][0]) for n in keep]
    descr += [(n, np.asarray(c).dtype) for n, c in columns.items()]
    out = np.empty(len(points), dtype=descr)  # packed: one copy per field, no recfunctions
    for name in keep:
        out[name] = points[name]
    for name, values in columns.items():
        out[name] = values
    return out
