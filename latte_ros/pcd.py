"""Point Cloud Library's PCD files (v0.7), the cloud format annotation tools open: written
``binary`` (little-endian float32 x, y, z[, intensity]), read ``ascii`` or ``binary``."""

from __future__ import annotations

import numpy as np

PCD_FIELDS = ("x", "y", "z", "intensity")  # what viewers colour by; a cloud's other fields stay in the bag


class PcdError(ValueError):
    """A PCD file that cannot be read."""


def pcd_bytes(points: np.ndarray) -> bytes:
    """A binary PCD of a structured cloud's finite points: x, y, z (m), and intensity when
    the cloud has it (an annotator's view of the scan; NaN points of an organised cloud go)."""
    names = [name for name in PCD_FIELDS if name in (points.dtype.names or ())]
    if names[:3] != ["x", "y", "z"]:
        raise ValueError(f"a PCD needs fields x, y, z; the cloud has {points.dtype.names}")
    values = np.stack([np.asarray(points[name], dtype=np.float32) for name in names], axis=1)
    values = values[np.all(np.isfinite(values), axis=1)]
    count = len(values)
    header = (f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {' '.join(names)}\n"
              f"SIZE {' '.join('4' * len(names))}\nTYPE {' '.join('F' * len(names))}\n"
              f"COUNT {' '.join('1' * len(names))}\nWIDTH {count}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
              f"POINTS {count}\nDATA binary\n")
    return header.encode("ascii") + values.astype("<f4").tobytes()


def read_pcd(data: bytes) -> np.ndarray:
    """(N, F) float64 values of an ascii or binary PCD with one value per field, and the
    field names: ``(values, names)``."""
    header: dict[str, list[str]] = {}
    offset = 0
    while "DATA" not in header:
        end = data.find(b"\n", offset)
        if end < 0:
            raise PcdError("PCD header has no DATA line")
        words = data[offset:end].decode("ascii", errors="replace").split()
        offset = end + 1
        if words and not words[0].startswith("#"):
            header[words[0].upper()] = words[1:]
    names, sizes, types = header.get("FIELDS", []), header.get("SIZE", []), header.get("TYPE", [])
    count = int(header.get("POINTS", ["0"])[0])
    if not names or len(sizes) != len(names) or len(types) != len(names):
        raise PcdError(f"PCD header fields {names}, sizes {sizes} and types {types} do not match")
    if header["DATA"][0] == "ascii":
        rows = data[offset:].decode("ascii").split("\n")
        values = np.array([[float(v) for v in row.split()] for row in rows if row.strip()], dtype=np.float64)
        return values.reshape(-1, len(names)), names
    if header["DATA"][0] != "binary":
        raise PcdError(f"PCD DATA {header['DATA'][0]} is not supported (ascii, binary)")
    dtype = np.dtype([(name, f"<{'f' if kind == 'F' else 'i' if kind == 'I' else 'u'}{size}")
                      for name, size, kind in zip(names, sizes, types)])
    if len(data) - offset < count * dtype.itemsize:
        raise PcdError(f"PCD holds {len(data) - offset} bytes of data, {count} points need {count * dtype.itemsize}")
    records = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    return np.stack([records[name].astype(np.float64) for name in names], axis=1), names
