"""The Frame record every dataset yields, and the dataset protocol."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator, Protocol

import numpy as np

from latte_ros.calibration import Calibration
from latte_ros.labels import LabelRecord

POINT_DTYPE = np.dtype([("x", np.float32), ("y", np.float32), ("z", np.float32), ("intensity", np.float32)])


class DatasetError(ValueError):
    """A dataset folder or file that cannot be read; the message names the path."""


@dataclass
class Frame:
    """One LiDAR sweep with what belongs to it.

    ``points``: structured array in the LiDAR frame (at least x, y, z; metres).
    ``image``: RGB uint8 (H, W, 3) or None when the frame has no camera.
    ``gt``: ground-truth boxes in the LiDAR frame (empty when none are known).
    ``error``: why the frame's cloud could not be read (its points are then empty); a run
    records such a frame as unreadable instead of losing it or stopping at it.
    """

    index: int
    stamp_ns: int
    points: np.ndarray
    image: np.ndarray | None = None
    calib: Calibration | None = None
    gt: list[LabelRecord] = field(default_factory=list)
    lidar_frame: str = "velodyne"
    camera_frame: str = "camera"
    extra: dict = field(default_factory=dict)
    error: str = ""


class Dataset(Protocol):
    name: str
    has_gt: bool
    has_poses: bool  # frames carry extra["T_world_from_lidar"] (OXTS, odometry on /tf, a driving ego)
    sequential: bool  # frames follow each other in time; False: unrelated snapshots (a KITTI object split)
    # optional ``frame_names``: the source's own name of each frame, for label files (a KITTI
    # object split's ids); a source without it has its frames named by index

    def __len__(self) -> int: ...
    def __iter__(self) -> Iterator[Frame]: ...


def is_sequence(dataset) -> bool:
    """Whether a dataset's frames follow each other in time, so a tracker may carry boxes
    between them (a source that does not say is taken for a sequence)."""
    return bool(getattr(dataset, "sequential", True))


def points_from_xyzi(values: np.ndarray) -> np.ndarray:
    """Structured x, y, z, intensity cloud from an (N, 4) float array."""
    out = np.empty(len(values), dtype=POINT_DTYPE)
    for column, name in enumerate(POINT_DTYPE.names):
        out[name] = values[:, column]
    return out


def read_velodyne_bin(path) -> np.ndarray:
    """KITTI ``.bin`` scan: float32 x, y, z, reflectance."""
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"scan not found: {path}")
    raw = np.fromfile(path, dtype="<f4")
    if raw.size % 4:
        raise DatasetError(f"{path}: {path.stat().st_size} bytes is not a whole number of 16-byte points")
    return points_from_xyzi(raw.reshape(-1, 4))


def read_rgb(path) -> np.ndarray | None:
    """RGB uint8 image, or None when the file does not exist."""
    import cv2
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        return None
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DatasetError(f"{path}: not a readable image")
    return np.ascontiguousarray(bgr[:, :, ::-1])
