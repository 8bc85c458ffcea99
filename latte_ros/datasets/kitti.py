"""KITTI loaders: object benchmark, raw drives and tracking sequences."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from latte_ros.calibration import Calibration, CalibrationError, read_kitti_calib, read_kitti_raw_calib
from latte_ros.datasets.base import POINT_DTYPE, DatasetError, Frame, read_rgb, read_velodyne_bin
from latte_ros.labels import LabelFormatError, LabelRecord, read_kitti_object_labels, read_kitti_tracking_labels

KITTI_PERIOD_NS = 100_000_000  # 10 Hz


def _poses(oxts: Path, imu_calib: Path) -> list[np.ndarray] | None:
    """T_world_from_lidar per frame when the OXTS records and the IMU extrinsic are there."""
    from latte_ros.datasets.oxts import lidar_poses, read_imu_to_velo, read_oxts

    if not oxts.exists():
        return None
    T_velo_from_imu = read_imu_to_velo(imu_calib)
    if T_velo_from_imu is None:
        raise DatasetError(f"{oxts} has poses but {imu_calib} no Tr_imu_to_velo to bring them to the LiDAR")
    return lidar_poses(read_oxts(oxts), T_velo_from_imu)


def _pose_extra(poses: list[np.ndarray] | None, index: int) -> dict:
    return {"T_world_from_lidar": poses[index]} if poses is not None and index < len(poses) else {}


def _load_calib(path: Path) -> Calibration:
    try:
        return read_kitti_calib(path)
    except CalibrationError as error:
        raise DatasetError(str(error)) from None


def _readable(index: int, stamp_ns: int, read: Callable[[int], Frame]) -> Frame:
    """Frame ``index``, or, where one of its files is broken (a truncated scan, a calibration
    without P2, an image or a label that cannot be read), a frame that says why: a run
    records it as unreadable and goes on with the others."""
    try:
        return read(index)
    except (DatasetError, CalibrationError, LabelFormatError) as error:
        return Frame(index=index, stamp_ns=stamp_ns, points=np.zeros(0, dtype=POINT_DTYPE), error=str(error))


def _with_image_size(calib: Calibration, image: np.ndarray | None) -> Calibration:
    return calib if image is None else calib.with_image_size(image.shape[1], image.shape[0])


class KittiObject:
    """``training/{velodyne,image_2,calib,label_2}/ID.*`` (``root`` may be the parent of training).
    Its frames are snapshots of unrelated drives, stamped 0.1 s apart only to keep them in order."""

    sequential = False

    def __init__(self, root: str | Path, split: str = "training") -> None:
        root = Path(root)
        self.root = root / split if (root / split).is_dir() else root
        velodyne = self.root / "velodyne"
        if not velodyne.is_dir():
            raise DatasetError(f"{self.root}: no velodyne/ folder (expected a KITTI object split)")
        self.ids = sorted(p.stem for p in velodyne.glob("*.bin"))
        if not self.ids:
            raise DatasetError(f"{velodyne}: no .bin scans")
        self.name = f"kitti_object:{self.root}"
        self.has_gt = (self.root / "label_2").is_dir()
        self.has_poses = False
        self.frame_names = self.ids  # label_2/007347.txt goes with velodyne/007347.bin

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, index: int) -> Frame:
        return _readable(index, index * KITTI_PERIOD_NS, self._read)

    def _read(self, index: int) -> Frame:
        frame_id = self.ids[index]
        points = read_velodyne_bin(self.root / "velodyne" / f"{frame_id}.bin")
        image = read_rgb(self.root / "image_2" / f"{frame_id}.png")
        calib = _with_image_size(_load_calib(self.root / "calib" / f"{frame_id}.txt"), image)
        label_path = self.root / "label_2" / f"{frame_id}.txt"
        gt = read_kitti_object_labels(label_path, calib, frame=index) if label_path.is_file() else []
        return Frame(index=index, stamp_ns=index * KITTI_PERIOD_NS,
                     points=points, image=image, calib=calib, gt=gt, extra={"kitti_id": frame_id})

    def __iter__(self) -> Iterator[Frame]:
        return (self[i] for i in range(len(self)))


def _read_timestamps(path: Path) -> list[int] | None:
    if not path.is_file():
        return None
    stamps = []
    for line in path.read_text().splitlines():
        if line.strip():
            whole, _, fraction = line.strip().partition(".")
            seconds = datetime.fromisoformat(whole).timestamp()
            stamps.append(int(seconds) * 1_000_000_000 + int(fraction.ljust(9, "0")[:9]))
    return stamps


class KittiRaw:
    """A raw drive: ``velodyne_points/data/*.bin``, ``image_02/data/*.png``.

    Calibration: ``calib/calib.txt`` in the drive (tracking format), or the raw
    ``calib_cam_to_cam.txt`` + ``calib_velo_to_cam.txt`` in the drive or its date folder.
    """

    sequential = True

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.scans = sorted((self.root / "velodyne_points" / "data").glob("*.bin"))
        if not self.scans:
            raise DatasetError(f"{self.root}: no velodyne_points/data/*.bin scans (expected a KITTI raw drive)")
        self.calib = self._find_calib()
        stamps = _read_timestamps(self.root / "velodyne_points" / "timestamps.txt")
        self.stamps = stamps if stamps and len(stamps) >= len(self.scans) else \
            [i * KITTI_PERIOD_NS for i in range(len(self.scans))]
        self.name = f"kitti_raw:{self.root}"
        self.has_gt = False
        imu_calib = next((f / "calib_imu_to_velo.txt" for f in (self.root, self.root.parent)
                          if (f / "calib_imu_to_velo.txt").is_file()), self.root / "calib" / "calib.txt")
        self.poses = _poses(self.root / "oxts" / "data", imu_calib)
        self.has_poses = self.poses is not None

    def _find_calib(self) -> Calibration:
        if (self.root / "calib" / "calib.txt").is_file():
            return _load_calib(self.root / "calib" / "calib.txt")
        for folder in (self.root, self.root.parent):
            cam, velo = folder / "calib_cam_to_cam.txt", folder / "calib_velo_to_cam.txt"
            if cam.is_file() and velo.is_file():
                try:
                    return read_kitti_raw_calib(cam, velo)
                except CalibrationError as error:
                    raise DatasetError(str(error)) from None
        raise DatasetError(f"{self.root}: no calibration (calib/calib.txt, or calib_cam_to_cam.txt and "
                           "calib_velo_to_cam.txt in the drive or its parent)")

    def __len__(self) -> int:
        return len(self.scans)

    def __getitem__(self, index: int) -> Frame:
        return _readable(index, self.stamps[index], self._read)

    def _read(self, index: int) -> Frame:
        scan = self.scans[index]
        image = read_rgb(self.root / "image_02" / "data" / f"{scan.stem}.png")
        return Frame(index=index, stamp_ns=self.stamps[index], points=read_velodyne_bin(scan), image=image,
                     calib=_with_image_size(self.calib, image), extra=_pose_extra(self.poses, index))

    def __iter__(self) -> Iterator[Frame]:
        return (self[i] for i in range(len(self)))


class KittiTracking:
    """A tracking sequence: ``velodyne/SEQ/*.bin``, ``image_02/SEQ/*.png``, ``calib/SEQ.txt``,
    ``label_02/SEQ.txt``. Labels alone are enough: frames then have empty clouds."""

    sequential = True

    def __init__(self, root: str | Path, sequence: str | int, split: str = "training") -> None:
        root = Path(root)
        self.root = root / split if (root / split).is_dir() else root
        self.sequence = f"{int(sequence):04d}" if str(sequence).isdigit() else str(sequence)
        self.calib = _load_calib(self.root / "calib" / f"{self.sequence}.txt")
        label_path = self.root / "label_02" / f"{self.sequence}.txt"
        self.labels = read_kitti_tracking_labels(label_path, self.calib) if label_path.is_file() else []
        self.scans = sorted((self.root / "velodyne" / self.sequence).glob("*.bin"))
        if not self.scans and not self.labels:
            raise DatasetError(f"{self.root}: sequence {self.sequence} has neither scans nor labels")
        label_frames = max((r.frame for r in self.labels), default=-1) + 1
        self.length = max(len(self.scans), label_frames)
        self.by_frame: dict[int, list[LabelRecord]] = {}
        for record in self.labels:
            self.by_frame.setdefault(record.frame, []).append(record)
        self.name = f"kitti_tracking:{self.root}:{self.sequence}"
        self.has_gt = bool(self.labels)
        self.poses = _poses(self.root / "oxts" / f"{self.sequence}.txt", self.root / "calib" / f"{self.sequence}.txt")
        self.has_points = bool(self.scans)
        self.has_poses = self.poses is not None

    @staticmethod
    def sequences(root: str | Path, split: str = "training") -> list[str]:
        root = Path(root)
        base = root / split if (root / split).is_dir() else root
        return sorted(p.stem for p in (base / "calib").glob("*.txt"))

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> Frame:
        return _readable(index, index * KITTI_PERIOD_NS, self._read)

    def _read(self, index: int) -> Frame:
        scan = self.root / "velodyne" / self.sequence / f"{index:06d}.bin"
        points = read_velodyne_bin(scan) if scan.is_file() else np.zeros(0, dtype=POINT_DTYPE)
        image = read_rgb(self.root / "image_02" / self.sequence / f"{index:06d}.png")
        return Frame(index=index, stamp_ns=index * KITTI_PERIOD_NS, points=points, image=image,
                     calib=_with_image_size(self.calib, image), gt=list(self.by_frame.get(index, [])),
                     extra=_pose_extra(self.poses, index))

    def frame_labels(self, index: int) -> Frame:
        """Frame ``index`` with its labels and stamp only (no cloud or image read)."""
        return Frame(index=index, stamp_ns=index * KITTI_PERIOD_NS, points=np.zeros(0, dtype=POINT_DTYPE),
                     image=None, calib=self.calib, gt=list(self.by_frame.get(index, [])),
                     extra=_pose_extra(self.poses, index))

    def __iter__(self) -> Iterator[Frame]:
        return (self[i] for i in range(len(self)))
