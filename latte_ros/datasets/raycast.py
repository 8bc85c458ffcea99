"""Vectorized ray casting against the primitives of the synthetic world.

Every function takes ray origins ``origin`` (3,) and unit directions ``dirs`` (N, 3) and
returns the hit distance per ray (inf for a miss), so scene code keeps the nearest hit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BoxPrimitive:
    """Upright box: centre (m), half extents (m), yaw (rad)."""

    center: np.ndarray
    half: np.ndarray
    yaw: float

    @property
    def radius(self) -> float:
        return float(np.linalg.norm(self.half))


@dataclass(frozen=True)
class CylinderPrimitive:
    """Vertical cylinder: axis at (x, y), radius, z from bottom to top (m)."""

    x: float
    y: float
    radius: float
    z_bottom: float
    z_top: float

    @property
    def center(self) -> np.ndarray:
        return np.array([self.x, self.y, 0.5 * (self.z_bottom + self.z_top)])

    @property
    def bounding_radius(self) -> float:
        return float(np.hypot(self.radius, 0.5 * (self.z_top - self.z_bottom)))


def sphere_candidates(origin: np.ndarray, dirs: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    """Indices of rays that can touch a sphere (cheap culling before the exact test)."""
    to_center = np.asarray(center, dtype=float) - origin
    distance = float(np.linalg.norm(to_center))
    if distance <= radius:
        return np.arange(len(dirs))
    along = dirs @ to_center
    perpendicular_sq = distance * distance - along * along
    return np.flatnonzero((along > 0) & (perpendicular_sq <= radius * radius))


def ray_box(origin: np.ndarray, dirs: np.ndarray, box: BoxPrimitive) -> np.ndarray:
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    rotation_t = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    local_origin = rotation_t @ (origin - box.center)
    local_dirs = dirs @ rotation_t.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-box.half - local_origin) / local_dirs
        t2 = (box.half - local_origin) / local_dirs
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (t_far >= np.maximum(t_near, 0.0)) & (t_far > 0)
    return np.where(hit, np.where(t_near > 0, t_near, t_far), np.inf)


def ray_cylinder(origin: np.ndarray, dirs: np.ndarray, cyl: CylinderPrimitive) -> np.ndarray:
    ox, oy = origin[0] - cyl.x, origin[1] - cyl.y
    a = dirs[:, 0] ** 2 + dirs[:, 1] ** 2
    b = 2.0 * (ox * dirs[:, 0] + oy * dirs[:, 1])
    c = ox * ox + oy * oy - cyl.radius ** 2
    disc = b * b - 4 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2 * a)
    z = origin[2] + t * dirs[:, 2]
    hit = (disc >= 0) & (a > 1e-12) & (t > 0) & (z >= cyl.z_bottom) & (z <= cyl.z_top)
    return np.where(hit, t, np.inf)


def ray_height_plane(origin: np.ndarray, dirs: np.ndarray, slope_x: float, offset_z: float) -> np.ndarray:
    """Distance to the plane z = slope_x * x + offset_z (inf when parallel or behind)."""
    denominator = dirs[:, 2] - slope_x * dirs[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (slope_x * origin[0] + offset_z - origin[2]) / denominator
    return np.where(np.isfinite(t) & (t > 0), t, np.inf)


def ray_vertical_plane_y(origin: np.ndarray, dirs: np.ndarray, y: float) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (y - origin[1]) / dirs[:, 1]
    return np.where(np.isfinite(t) & (t > 0), t, np.inf)
