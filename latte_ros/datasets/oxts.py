"""KITTI OXTS (GPS/IMU) records -> poses, so the tracker can work in a world frame.

Each record starts ``lat lon alt roll pitch yaw`` (degrees, metres, radians). As KITTI's
devkit does, positions are a Mercator projection scaled at the first record's latitude, the
rotation is Rz(yaw) Ry(pitch) Rx(roll), and poses are relative to the first one:
T_world_from_imu. With the IMU-to-LiDAR extrinsic (``Tr_imu_to_velo``) that gives
T_world_from_lidar per frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from latte_ros.datasets.base import DatasetError

EARTH_RADIUS_M = 6378137.0


def _rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def oxts_poses(records: np.ndarray) -> list[np.ndarray]:
    """T_world_from_imu (4x4) per record, the first at the origin."""
    records = np.atleast_2d(np.asarray(records, dtype=float))
    if records.shape[1] < 6 or not np.all(np.isfinite(records[:, :6])):
        raise DatasetError("OXTS records need finite lat, lon, alt, roll, pitch, yaw")
    scale = np.cos(np.deg2rad(records[0, 0]))
    poses = []
    for lat, lon, alt, roll, pitch, yaw in records[:, :6]:
        T = np.eye(4)
        T[:3, :3] = _rotation(roll, pitch, yaw)
        T[:3, 3] = (scale * EARTH_RADIUS_M * np.deg2rad(lon),
                    scale * EARTH_RADIUS_M * np.log(np.tan(np.deg2rad(90.0 + lat) / 2.0)), alt)
        poses.append(T)
    origin = np.linalg.inv(poses[0])
    return [origin @ T for T in poses]


def read_oxts(path: str | Path) -> np.ndarray:
    """Records of a KITTI tracking ``oxts/SEQ.txt`` (one line per frame) or of a raw drive's
    ``oxts/data/`` folder (one file per frame)."""
    path = Path(path)
    files = sorted(path.glob("*.txt")) if path.is_dir() else [path]
    try:
        rows = [np.array(line.split(), dtype=float) for f in files for line in f.read_text().splitlines()
                if line.strip()]
    except (OSError, ValueError) as error:
        raise DatasetError(f"{path}: unreadable OXTS records ({error})") from error
    if not rows:
        raise DatasetError(f"{path}: no OXTS records")
    return np.vstack([r[:6] for r in rows])


def lidar_poses(records: np.ndarray, T_velo_from_imu: np.ndarray) -> list[np.ndarray]:
    """T_world_from_lidar per record (world = the first IMU pose)."""
    T_imu_from_velo = np.linalg.inv(T_velo_from_imu)
    return [T @ T_imu_from_velo for T in oxts_poses(records)]


def read_imu_to_velo(calib_path: str | Path) -> np.ndarray | None:
    """``Tr_imu_to_velo`` (tracking calib) or R/T of ``calib_imu_to_velo.txt`` (raw) as 4x4."""
    path = Path(calib_path)
    if not path.is_file():
        return None
    values: dict[str, np.ndarray] = {}
    for line in path.read_text().splitlines():
        key, _, rest = line.partition(":")
        try:
            values[key.strip()] = np.array(rest.split(), dtype=float)
        except ValueError:
            continue
    T = np.eye(4)
    for key in ("Tr_imu_to_velo", "Tr_imu_velo"):
        if key in values and values[key].size == 12:
            T[:3, :] = values[key].reshape(3, 4)
            return T
    if values.get("R") is not None and values["R"].size == 9 and values.get("T") is not None and values["T"].size == 3:
        T[:3, :3], T[:3, 3] = values["R"].reshape(3, 3), values["T"]
        return T
    return None
