"""The label record and its readers/writers: JSON lines, KITTI object ``label_2``,
KITTI tracking ``label_02``.

Records hold boxes in the LiDAR frame. KITTI files hold them in the rectified camera
frame (bottom-centre location, dims h/w/l, rotation_y about camera y); the conversion goes
through ``Calibration.T_cam_from_lidar``. Every writer is atomic.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable

import numpy as np

from latte_ros.calibration import Calibration
from latte_ros.geometry import Box3D, wrap_angle
from latte_ros.io_util import write_text_atomic

SOURCES = ("click", "fusion", "tracker", "manual", "gt")
DONT_CARE = "DontCare"


class LabelFormatError(ValueError):
    """A label file line cannot be read."""


@dataclass(frozen=True)
class LabelRecord:
    """One labelled object in one frame; ``box`` is in the LiDAR frame (None for DontCare)."""

    frame: int
    cls: str
    box: Box3D | None
    track_id: int = -1
    score: float = 1.0
    source: str = "gt"
    stamp_ns: int = 0
    # KITTI image-side fields, kept so files read and written back are unchanged.
    truncated: float = 0.0
    occluded: int = 0
    alpha: float | None = None
    bbox_2d: tuple[float, float, float, float] | None = None
    extra: dict = field(default_factory=dict, compare=False)

    def with_box(self, box: Box3D) -> "LabelRecord":
        return replace(self, box=box)


# ---------------------------------------------------------------- camera <-> LiDAR boxes

def box_from_kitti_camera(dims_hwl: np.ndarray, location_cam: np.ndarray, rotation_y: float,
                          calib: Calibration) -> Box3D:
    """KITTI camera-frame box (bottom-centre location) -> LiDAR-frame Box3D."""
    height, width, length = (float(v) for v in dims_hwl)
    center_cam = np.asarray(location_cam, dtype=float) - np.array([0.0, 0.5 * height, 0.0])
    T = calib.T_lidar_from_cam
    center = T[:3, :3] @ center_cam + T[:3, 3]
    heading_cam = np.array([np.cos(rotation_y), 0.0, -np.sin(rotation_y)])
    heading = T[:3, :3] @ heading_cam
    return Box3D(tuple(center), (length, width, height), float(np.arctan2(heading[1], heading[0])))


def box_to_kitti_camera(box: Box3D, calib: Calibration) -> tuple[np.ndarray, np.ndarray, float]:
    """LiDAR-frame Box3D -> (dims h,w,l; bottom-centre location in camera; rotation_y)."""
    T = calib.T_cam_from_lidar
    center_cam = T[:3, :3] @ np.asarray(box.center) + T[:3, 3]
    heading_cam = T[:3, :3] @ np.array([np.cos(box.yaw), np.sin(box.yaw), 0.0])
    rotation_y = float(wrap_angle(np.arctan2(-heading_cam[2], heading_cam[0])))
    length, width, height = box.size
    location = center_cam + np.array([0.0, 0.5 * height, 0.0])
    return np.array([height, width, length]), location, rotation_y


def image_box(box: Box3D, calib: Calibration) -> tuple[float, float, float, float] | None:
    """2D box (left, top, right, bottom) of the projected corners, clipped to the image."""
    uv, depth = calib.project_lidar(box.corners())
    if np.all(depth <= 0.1):
        return None
    uv = uv[depth > 0.1]
    left, top = uv.min(axis=0)
    right, bottom = uv.max(axis=0)
    if calib.image_size is not None:
        width, height = calib.image_size
        left, right = np.clip([left, right], 0, width - 1)
        top, bottom = np.clip([top, bottom], 0, height - 1)
    return float(left), float(top), float(right), float(bottom)


# ---------------------------------------------------------------- KITTI text fields

def _parse_kitti_fields(values: list[str], frame: int, track_id: int, calib: Calibration | None,
                        where: str, source: str) -> LabelRecord:
    if len(values) < 15:
        raise LabelFormatError(f"{where}: expected at least 15 values, got {len(values)}")
    cls = values[0]
    try:
        numbers = [float(v) for v in values[1:15]]
        score = float(values[15]) if len(values) > 15 else 1.0
    except ValueError as error:
        raise LabelFormatError(f"{where}: {error}") from None
    truncated, occluded, alpha = numbers[0], int(numbers[1]), numbers[2]
    bbox = tuple(numbers[3:7])
    box = None
    extra = {"dont_care_3d": numbers[7:14]} if cls == DONT_CARE else {}
    if cls != DONT_CARE:
        if calib is None:
            raise LabelFormatError(f"{where}: a calibration is needed to place boxes in the LiDAR frame")
        box = box_from_kitti_camera(np.array(numbers[7:10]), np.array(numbers[10:13]), numbers[13], calib)
    return LabelRecord(frame=frame, cls=cls, box=box, track_id=track_id, score=score, source=source,
                       truncated=truncated, occluded=occluded, alpha=alpha, bbox_2d=bbox,  # type: ignore[arg-type]
                       extra=extra)


def _kitti_fields(record: LabelRecord, calib: Calibration, decimals: int,
                  integer_truncation: bool) -> list[str]:
    fmt = f"{{:.{decimals}f}}"
    truncated = str(int(record.truncated)) if integer_truncation else f"{record.truncated:.2f}"
    if record.box is None:
        bbox = record.bbox_2d or (-1.0, -1.0, -1.0, -1.0)
        # KITTI object and tracking files fill a DontCare's 3D fields differently: keep what was read.
        placeholder = record.extra.get("dont_care_3d", (-1, -1, -1, -1000, -1000, -1000, -10))
        return [DONT_CARE, truncated, str(record.occluded), fmt.format(-10)] + \
            [fmt.format(v) for v in bbox] + [fmt.format(v) for v in placeholder]
    dims, location, rotation_y = box_to_kitti_camera(record.box, calib)
    alpha = record.alpha
    if alpha is None:
        alpha = float(wrap_angle(rotation_y - np.arctan2(location[0], location[2])))
    bbox = record.bbox_2d or image_box(record.box, calib) or (-1.0, -1.0, -1.0, -1.0)
    numbers = [alpha, *bbox, *dims, *location, rotation_y]
    return [record.cls, truncated, str(record.occluded)] + [fmt.format(v) for v in numbers]


def read_kitti_object_labels(path: str | Path, calib: Calibration, frame: int = 0) -> list[LabelRecord]:
    """Read a KITTI object ``label_2/ID.txt``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"label file not found: {path}")
    records = []
    for line_number, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            records.append(_parse_kitti_fields(line.split(), frame, -1, calib, f"{path}:{line_number}", "gt"))
    return records


def kitti_object_text(records: Iterable[LabelRecord], calib: Calibration, with_score: bool = False) -> str:
    lines = []
    for record in records:
        fields = _kitti_fields(record, calib, 2, integer_truncation=False)
        if with_score:
            fields.append(f"{record.score:.4f}")
        lines.append(" ".join(fields))
    return "\n".join(lines) + ("\n" if lines else "")


def write_kitti_object_labels(path: str | Path, records: Iterable[LabelRecord], calib: Calibration,
                              with_score: bool = False) -> Path:
    return write_text_atomic(path, kitti_object_text(records, calib, with_score))


def read_kitti_tracking_labels(path: str | Path, calib: Calibration) -> list[LabelRecord]:
    """Read a KITTI tracking ``label_02/SEQ.txt`` (all frames, with track ids)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"label file not found: {path}")
    records = []
    for line_number, line in enumerate(path.read_text().splitlines(), 1):
        values = line.split()
        if not values:
            continue
        where = f"{path}:{line_number}"
        try:
            frame, track_id = int(values[0]), int(values[1])
        except (ValueError, IndexError):
            raise LabelFormatError(f"{where}: frame and track id must be integers") from None
        records.append(_parse_kitti_fields(values[2:], frame, track_id, calib, where, "gt"))
    return records


def kitti_tracking_text(records: Iterable[LabelRecord], calib: Calibration, with_score: bool = False) -> str:
    lines = []
    for record in sorted(records, key=lambda r: (r.frame, r.track_id if r.box is not None else -1)):
        fields = [str(record.frame), str(record.track_id)] + _kitti_fields(record, calib, 6, True)
        if with_score:
            fields.append(f"{record.score:.6f}")
        lines.append(" ".join(fields))
    return "\n".join(lines) + ("\n" if lines else "")


def write_kitti_tracking_labels(path: str | Path, records: Iterable[LabelRecord], calib: Calibration,
                                with_score: bool = False) -> Path:
    return write_text_atomic(path, kitti_tracking_text(records, calib, with_score))


# ---------------------------------------------------------------- JSON lines

def record_to_dict(record: LabelRecord, with_extra: bool = True) -> dict:
    out = {"frame": record.frame, "stamp_ns": record.stamp_ns, "track_id": record.track_id,
           "class": record.cls, "score": record.score, "source": record.source, "box": None}
    if record.box is not None:
        out["box"] = {"center": list(record.box.center), "size": list(record.box.size),
                      "yaw": record.box.yaw, "frame_id": record.box.frame_id}
    if record.extra and with_extra:
        out["extra"] = record.extra
    return out


def record_from_dict(data: dict) -> LabelRecord:
    box = None
    if data.get("box") is not None:
        b = data["box"]
        box = Box3D(tuple(b["center"]), tuple(b["size"]), float(b["yaw"]), b.get("frame_id", ""))
    return LabelRecord(frame=int(data["frame"]), cls=str(data["class"]), box=box,
                       track_id=int(data.get("track_id", -1)), score=float(data.get("score", 1.0)),
                       source=str(data.get("source", "manual")), stamp_ns=int(data.get("stamp_ns", 0)),
                       extra=dict(data.get("extra", {})))


def jsonl_text(records: Iterable[LabelRecord]) -> str:
    return "".join(json.dumps(record_to_dict(r), sort_keys=True) + "\n" for r in records)


def write_jsonl(path: str | Path, records: Iterable[LabelRecord]) -> Path:
    return write_text_atomic(path, jsonl_text(records))


def read_jsonl(path: str | Path) -> list[LabelRecord]:
    path = Path(path)
    records = []
    for line_number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            records.append(record_from_dict(json.loads(line)))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
            raise LabelFormatError(f"{path}:{line_number}: {error}") from None
    return records
