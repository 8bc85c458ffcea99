"""Camera/LiDAR calibration: KITTI files (object, tracking and raw layouts) and projection.

Frames: ``lidar`` (velodyne), ``cam`` (rectified camera 0, KITTI's "rect" frame),
image pixels of the camera whose projection matrix is ``P`` (KITTI: P2, left colour).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

# Key spellings used by the different KITTI releases for the same matrices.
_ALIASES = {
    "R_rect": "R0_rect", "R_rect_00": "R0_rect", "R0_rect": "R0_rect",
    "Tr_velo_cam": "Tr_velo_to_cam", "Tr_velo_to_cam": "Tr_velo_to_cam",
    "Tr_imu_velo": "Tr_imu_to_velo", "Tr_imu_to_velo": "Tr_imu_to_velo",
}


class CalibrationError(ValueError):
    """A calibration file is missing, unreadable or lacks a matrix."""


def _to_homogeneous(matrix_3x4: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[: matrix_3x4.shape[0], : matrix_3x4.shape[1]] = matrix_3x4
    return out


@dataclass(frozen=True)
class Calibration:
    """P (3x4, rectified camera -> pixels), R0_rect (3x3), Tr_velo_to_cam (3x4)."""

    P: np.ndarray
    R0_rect: np.ndarray
    Tr_velo_to_cam: np.ndarray
    image_size: tuple[int, int] | None = None  # (width, height) in pixels, when known

    def __post_init__(self) -> None:
        for name, shape in (("P", (3, 4)), ("R0_rect", (3, 3)), ("Tr_velo_to_cam", (3, 4))):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise CalibrationError(f"{name} must be a finite {shape} matrix, got {value.shape}")
            object.__setattr__(self, name, value)

    @property
    def T_cam_from_lidar(self) -> np.ndarray:
        """4x4 rigid transform, LiDAR -> rectified camera."""
        return _to_homogeneous(self.R0_rect) @ _to_homogeneous(self.Tr_velo_to_cam)

    @property
    def T_lidar_from_cam(self) -> np.ndarray:
        return np.linalg.inv(self.T_cam_from_lidar)

    @property
    def K(self) -> np.ndarray:
        return self.P[:, :3]

    def lidar_to_cam(self, points_xyz: np.ndarray) -> np.ndarray:
        T = self.T_cam_from_lidar
        return np.asarray(points_xyz)[:, :3] @ T[:3, :3].T + T[:3, 3]

    def cam_to_lidar(self, points_cam: np.ndarray) -> np.ndarray:
        T = self.T_lidar_from_cam
        return np.asarray(points_cam)[:, :3] @ T[:3, :3].T + T[:3, 3]

    def project_cam(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N,2) and depth (N,) of rectified-camera points; depth <= 0 is behind."""
        homogeneous = np.hstack([points_cam[:, :3], np.ones((len(points_cam), 1))]) @ self.P.T
        depth = homogeneous[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = homogeneous[:, :2] / depth[:, None]
        return uv, depth

    def project_lidar(self, points_xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels and depth of LiDAR points: x_img = P . R0_rect . Tr_velo_to_cam . x."""
        return self.project_cam(self.lidar_to_cam(points_xyz))

    def in_image(self, uv: np.ndarray, depth: np.ndarray, width: int, height: int,
                 min_depth_m: float = 0.1) -> np.ndarray:
        return ((depth > min_depth_m) & (uv[:, 0] >= 0) & (uv[:, 0] < width)
                & (uv[:, 1] >= 0) & (uv[:, 1] < height))

    @classmethod
    def from_camera(cls, P: np.ndarray, T_cam_from_lidar: np.ndarray,
                    image_size: tuple[int, int] | None = None, R_rect: np.ndarray | None = None) -> "Calibration":
        """A CameraInfo's rectified P and R (R0_rect; identity for a monocular camera) plus a
        LiDAR -> camera optical frame extrinsic."""
        return cls(P=np.asarray(P), R0_rect=np.eye(3) if R_rect is None else np.asarray(R_rect),
                   Tr_velo_to_cam=np.asarray(T_cam_from_lidar)[:3, :], image_size=image_size)

    def same_camera(self, other: "Calibration | None") -> bool:
        """Whether ``other`` is this camera: the same image size, and matrices equal to float
        noise (a CameraInfo and transform sent again, a calibration read back from text)."""
        return other is not None and self.image_size == other.image_size and all(
            np.allclose(getattr(self, name), getattr(other, name)) for name in ("P", "R0_rect", "Tr_velo_to_cam"))

    def with_image_size(self, width: int, height: int) -> "Calibration":
        return Calibration(self.P, self.R0_rect, self.Tr_velo_to_cam, (int(width), int(height)))

    def to_kitti_text(self) -> str:
        """Object-benchmark calib text (P0..P3 all set to P for readers that need them)."""
        rows = [f"P{i}: " + " ".join(f"{v:.12e}" for v in self.P.ravel()) for i in range(4)]
        rows.append("R0_rect: " + " ".join(f"{v:.12e}" for v in self.R0_rect.ravel()))
        rows.append("Tr_velo_to_cam: " + " ".join(f"{v:.12e}" for v in self.Tr_velo_to_cam.ravel()))
        return "\n".join(rows) + "\n"


def _parse_key_values(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise CalibrationError(f"calibration file not found: {path}")
    values: dict[str, np.ndarray] = {}
    for line_number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        key, _, rest = line.partition(" ")
        key = key.rstrip(":")
        try:
            values[key] = np.array([float(v) for v in rest.split()])
        except ValueError:
            if key in _ALIASES or key.startswith("P"):
                raise CalibrationError(f"{path}:{line_number}: cannot read numbers for {key!r}") from None
    return values


def _matrix(values: dict[str, np.ndarray], key: str, shape: tuple[int, int], path: Path) -> np.ndarray:
    if key not in values:
        raise CalibrationError(f"{path}: no {key} in calibration file (keys: {sorted(values)})")
    if values[key].size != shape[0] * shape[1]:
        raise CalibrationError(f"{path}: {key} has {values[key].size} numbers, expected {shape[0] * shape[1]}")
    return values[key].reshape(shape)


def read_kitti_calib(path: str | Path, camera: int = 2) -> Calibration:
    """Object (``calib/ID.txt``) or tracking (``calib/SEQ.txt``) calibration file."""
    path = Path(path)
    raw = _parse_key_values(path)
    values = {_ALIASES.get(k, k): v for k, v in raw.items()}
    return Calibration(
        P=_matrix(values, f"P{camera}", (3, 4), path),
        R0_rect=_matrix(values, "R0_rect", (3, 3), path),
        Tr_velo_to_cam=_matrix(values, "Tr_velo_to_cam", (3, 4), path),
    )


def read_kitti_raw_calib(cam_to_cam: str | Path, velo_to_cam: str | Path, camera: int = 2) -> Calibration:
    """KITTI raw drive calibration: ``calib_cam_to_cam.txt`` + ``calib_velo_to_cam.txt``."""
    cam_path, velo_path = Path(cam_to_cam), Path(velo_to_cam)
    cam = _parse_key_values(cam_path)
    velo = _parse_key_values(velo_path)
    rotation = _matrix(velo, "R", (3, 3), velo_path)
    translation = _matrix(velo, "T", (3, 1), velo_path)
    size = cam.get(f"S_rect_{camera:02d}")
    return Calibration(
        P=_matrix(cam, f"P_rect_{camera:02d}", (3, 4), cam_path),
        R0_rect=_matrix(cam, "R_rect_00", (3, 3), cam_path),
        Tr_velo_to_cam=np.hstack([rotation, translation]),
        image_size=(int(size[0]), int(size[1])) if size is not None and size.size == 2 else None,
    )
