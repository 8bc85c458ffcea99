"""Oriented 3D boxes in the LiDAR frame and their overlap measures.

Conventions: x forward, y left, z up (metres). A box's ``center`` is its geometric
centre (z at mid-height), ``size`` is (length along heading, width, height) and ``yaw``
is the heading about +z in radians, counter-clockwise from +x.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def wrap_angle(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """Wrap to [-pi, pi)."""
    wrapped = (np.asarray(angle_rad, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi
    return wrapped if isinstance(angle_rad, np.ndarray) else float(wrapped)


def yaw_difference_mod_pi(yaw_a: float, yaw_b: float) -> float:
    """Smallest absolute heading difference when a box's front and back are equivalent."""
    diff = abs(wrap_angle(yaw_a - yaw_b))
    return float(min(diff, np.pi - diff))


@dataclass(frozen=True)
class Box3D:
    """An oriented box: centre (m), size l/w/h (m), yaw (rad), all in one frame."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0
    frame_id: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        values = (*self.center, *self.size, self.yaw)
        if len(self.center) != 3 or len(self.size) != 3:
            raise ValueError("Box3D needs a 3-vector centre and a 3-vector size")
        if not np.all(np.isfinite(values)):
            raise ValueError(f"Box3D has a non-finite value: {values}")
        if min(self.size) < 0.0:
            raise ValueError(f"Box3D size must be non-negative, got {self.size}")
        object.__setattr__(self, "center", tuple(float(v) for v in self.center))
        object.__setattr__(self, "size", tuple(float(v) for v in self.size))
        object.__setattr__(self, "yaw", float(wrap_angle(float(self.yaw))))

    @property
    def bottom_z(self) -> float:
        return self.center[2] - 0.5 * self.size[2]

    def rotation(self) -> np.ndarray:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def corners(self) -> np.ndarray:
        """8x3 corners: bottom face first (counter-clockwise from front-left), then top."""
        length, width, height = self.size
        x = np.array([1, -1, -1, 1, 1, -1, -1, 1]) * 0.5 * length
        y = np.array([1, 1, -1, -1, 1, 1, -1, -1]) * 0.5 * width
        z = np.array([-1, -1, -1, -1, 1, 1, 1, 1]) * 0.5 * height
        return np.stack([x, y, z], axis=1) @ self.rotation().T + np.asarray(self.center)

    def bev_corners(self) -> np.ndarray:
        """4x2 footprint corners, counter-clockwise."""
        return self.corners()[:4, :2]

    def to_local(self, points_xyz: np.ndarray) -> np.ndarray:
        """Points expressed in the box frame (origin at centre, x along heading)."""
        return (np.asarray(points_xyz)[:, :3] - np.asarray(self.center)) @ self.rotation()

    def contains(self, points_xyz: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Boolean mask of points inside the box grown by ``margin_m`` on every side."""
        points = np.asarray(points_xyz)
        half = 0.5 * np.asarray(self.size) + margin_m
        # most points of a scan are far from a box: an axis-aligned bound rejects them with two
        # comparisons each, and only the rest are rotated into the box frame
        c, s = abs(np.cos(self.yaw)), abs(np.sin(self.yaw))
        reach = np.array([c * half[0] + s * half[1], s * half[0] + c * half[1], half[2]]) + 1e-9
        mask = np.abs(points[:, 0] - self.center[0]) <= reach[0]
        mask &= np.abs(points[:, 1] - self.center[1]) <= reach[1]
        candidates = np.flatnonzero(mask)
        mask[candidates] = np.all(np.abs(self.to_local(points[candidates])) <= half, axis=1)
        return mask

    def volume(self) -> float:
        return float(np.prod(self.size))

    def as_array(self) -> np.ndarray:
        """[x, y, z, l, w, h, yaw]."""
        return np.array([*self.center, *self.size, self.yaw])

    @classmethod
    def from_array(cls, values: np.ndarray, frame_id: str = "") -> "Box3D":
        v = np.asarray(values, dtype=float)
        return cls(tuple(v[:3]), tuple(v[3:6]), float(v[6]), frame_id)

    def transformed(self, T_target_from_source: np.ndarray, frame_id: str = "") -> "Box3D":
        """The box moved by a rigid 4x4 transform (yaw follows the rotation about z)."""
        T = np.asarray(T_target_from_source, dtype=float)
        center = T[:3, :3] @ np.asarray(self.center) + T[:3, 3]
        heading = T[:3, :3] @ np.array([np.cos(self.yaw), np.sin(self.yaw), 0.0])
        yaw = float(np.arctan2(heading[1], heading[0]))
        return Box3D(tuple(center), self.size, yaw, frame_id or self.frame_id)


def _clip_polygon(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: part of convex ``subject`` inside convex CCW ``clip``."""
    output = subject
    for i in range(len(clip)):
        if len(output) == 0:
            break
        a, b = clip[i], clip[(i + 1) % len(clip)]
        edge = b - a
        side = edge[0] * (output[:, 1] - a[1]) - edge[1] * (output[:, 0] - a[0])
        inside = side >= -1e-12
        new_points = []
        for j in range(len(output)):
            k = (j + 1) % len(output)
            if inside[j]:
                new_points.append(output[j])
            if inside[j] != inside[k]:
                t = side[j] / (side[j] - side[k])
                new_points.append(output[j] + t * (output[k] - output[j]))
        output = np.array(new_points) if new_points else np.zeros((0, 2))
    return output


def polygon_area(polygon_xy: np.ndarray) -> float:
    if len(polygon_xy) < 3:
        return 0.0
    x, y = polygon_xy[:, 0], polygon_xy[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def bev_intersection_area(box_a: Box3D, box_b: Box3D) -> float:
    return polygon_area(_clip_polygon(box_a.bev_corners(), box_b.bev_corners()))


def bev_iou(box_a: Box3D, box_b: Box3D) -> float:
    """Bird's-eye-view IoU of the two footprints."""
    inter = bev_intersection_area(box_a, box_b)
    union = box_a.size[0] * box_a.size[1] + box_b.size[0] * box_b.size[1] - inter
    return inter / union if union > 0 else 0.0


def iou_3d(box_a: Box3D, box_b: Box3D) -> float:
    """Volumetric IoU: footprint intersection times vertical overlap."""
    top = min(box_a.center[2] + 0.5 * box_a.size[2], box_b.center[2] + 0.5 * box_b.size[2])
    bottom = max(box_a.bottom_z, box_b.bottom_z)
    inter = bev_intersection_area(box_a, box_b) * max(0.0, top - bottom)
    union = box_a.volume() + box_b.volume() - inter
    return inter / union if union > 0 else 0.0


def points_in_boxes(points_xyz: np.ndarray, boxes: list[Box3D]) -> np.ndarray:
    """Index of the first box containing each point, -1 for none."""
    owner = np.full(len(points_xyz), -1, dtype=np.int64)
    for index, box in enumerate(boxes):
        inside = box.contains(points_xyz) & (owner < 0)
        owner[inside] = index
    return owner


def image_box_area(box_xyxy) -> float:
    """Area of an image rectangle (left, top, right, bottom), 0 when empty."""
    return float(max(box_xyxy[2] - box_xyxy[0], 0) * max(box_xyxy[3] - box_xyxy[1], 0))


def image_box_intersection(a, b) -> float:
    """Area two image rectangles (left, top, right, bottom) share."""
    return image_box_area((max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])))


def resized_about_near_corner(box: Box3D, size_lwh: tuple[float, float, float],
                              sensor_xy: tuple[float, float] = (0.0, 0.0)) -> Box3D:
    """``box`` with ``size_lwh``, its BEV corner nearest ``sensor_xy`` and its bottom unchanged."""
    corners = box.bev_corners()
    k = int(np.argmin(np.hypot(*(corners - np.asarray(sensor_xy)).T)))
    # the same corner of the new footprint (bev_corners' order) is put where the old one was
    resized = Box3D((0.0, 0.0, 0.0), tuple(size_lwh), box.yaw).bev_corners()
    centre_xy = corners[k] - resized[k]
    z_centre = box.bottom_z + 0.5 * size_lwh[2]
    return Box3D((float(centre_xy[0]), float(centre_xy[1]), float(z_centre)), tuple(float(v) for v in size_lwh),
                 box.yaw, box.frame_id)


def resized_about_centre(box: Box3D, size_lwh: tuple[float, float, float]) -> Box3D:
    """``box`` with ``size_lwh``, its BEV centre and its bottom unchanged."""
    return Box3D((box.center[0], box.center[1], box.bottom_z + 0.5 * size_lwh[2]), tuple(float(v) for v in size_lwh),
                 box.yaw, box.frame_id)


def sight_axes(offset_xy) -> tuple[np.ndarray, np.ndarray]:
    """(along, across): unit vectors along the line of sight to a point ``offset_xy`` (m,
    from the sensor) and perpendicular to it, counter-clockwise (zero for the sensor itself)."""
    offset = np.asarray(offset_xy, dtype=float)[:2]
    along = offset / max(float(np.hypot(offset[0], offset[1])), 1e-9)
    return along, np.array([-along[1], along[0]])
