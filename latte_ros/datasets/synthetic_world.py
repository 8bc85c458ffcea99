"""The synthetic street: non-flat ground (a slope and curbs), buildings, poles, vegetation
and moving actors of realistic sizes, with exact per-hit class and instance.

World frame = LiDAR frame of a parked ego vehicle: x forward, y left, z up, origin at the
sensor, ground ``sensor_height_m`` below it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from latte_ros.datasets.raycast import (
    BoxPrimitive, ray_box, ray_cylinder, ray_height_plane, ray_vertical_plane_y,
    sphere_candidates,
)

# Per-point / per-pixel semantic ids.
CLASS_IDS: dict[str, int] = {
    "none": 0, "ground": 1, "building": 2, "pole": 3, "vegetation": 4,
    "Car": 10, "Van": 11, "Truck": 12, "Pedestrian": 13, "Cyclist": 14,
}
CLASS_NAMES = {v: k for k, v in CLASS_IDS.items()}
ACTOR_CLASSES = ("Car", "Van", "Truck", "Pedestrian", "Cyclist")

# (mean l, w, h), std: KITTI-like object sizes (m).
SIZE_PRIORS: dict[str, tuple[tuple[float, float, float], float]] = {
    "Car": ((3.9, 1.62, 1.53), 0.08), "Van": ((5.1, 1.95, 2.15), 0.06), "Truck": ((9.5, 2.5, 3.2), 0.05),
    "Pedestrian": ((0.8, 0.62, 1.75), 0.06), "Cyclist": ((1.76, 0.6, 1.74), 0.05),
}
REFLECTANCE = {"ground": 0.25, "building": 0.35, "pole": 0.5, "vegetation": 0.2,
               "Car": 0.55, "Van": 0.55, "Truck": 0.5, "Pedestrian": 0.3, "Cyclist": 0.4}


@dataclass(frozen=True)
class GroundModel:
    """Road z = -H (+ slope beyond ``slope_start_m``); sidewalks |y| > half width, curb higher."""

    sensor_height_m: float = 1.73
    road_half_width_m: float = 7.0
    curb_height_m: float = 0.15
    slope_start_m: float = 22.0
    slope: float = 0.06

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x, y = np.asarray(x, float), np.asarray(y, float)
        z = -self.sensor_height_m + self.slope * np.maximum(0.0, x - self.slope_start_m)
        return z + np.where(np.abs(y) > self.road_half_width_m, self.curb_height_m, 0.0)

    def cast(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Distance to the ground surface (road, sidewalk, curb faces) per ray."""
        best = np.full(len(dirs), np.inf)
        half = self.road_half_width_m
        for on_sidewalk in (False, True):
            lift = self.curb_height_m if on_sidewalk else 0.0
            for sloped in (False, True):
                slope = self.slope if sloped else 0.0
                offset = -self.sensor_height_m + lift - slope * self.slope_start_m
                t = ray_height_plane(origin, dirs, slope, offset)
                hit = origin + np.where(np.isfinite(t), t, 0.0)[:, None] * dirs
                in_x = (hit[:, 0] >= self.slope_start_m) if sloped else (hit[:, 0] < self.slope_start_m)
                in_y = (np.abs(hit[:, 1]) > half) if on_sidewalk else (np.abs(hit[:, 1]) <= half)
                best = np.where(in_x & in_y & (t < best), t, best)
        for side in (-half, half):
            t = ray_vertical_plane_y(origin, dirs, side)
            hit = origin + np.where(np.isfinite(t), t, 0.0)[:, None] * dirs
            road = self.height(hit[:, 0], np.zeros(len(hit)))
            face = (hit[:, 2] >= road) & (hit[:, 2] <= road + self.curb_height_m)
            best = np.where(face & (t < best), t, best)
        return best


@dataclass
class Thing:
    """A static or moving object made of primitive parts, with one class and instance id."""

    cls: str
    instance: int
    parts: list
    colour: tuple[float, float, float]
    noise_m: float = 0.0  # extra range noise (vegetation is not a clean surface)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        centres = np.array([p.center for p in self.parts])
        radii = np.array([p.radius if isinstance(p, BoxPrimitive) else p.bounding_radius for p in self.parts])
        middle = 0.5 * (centres.min(axis=0) + centres.max(axis=0))
        return middle, float(np.max(np.linalg.norm(centres - middle, axis=1) + radii))


def cast_thing(origin: np.ndarray, dirs: np.ndarray, thing: Thing) -> tuple[np.ndarray, np.ndarray]:
    """(ray indices that may hit, distance per such ray)."""
    centre, radius = thing.bounding_sphere()
    candidates = sphere_candidates(origin, dirs, centre, radius)
    best = np.full(len(candidates), np.inf)
    if len(candidates) == 0:
        return candidates, best
    subset = dirs[candidates]
    for part in thing.parts:
        t = ray_box(origin, subset, part) if isinstance(part, BoxPrimitive) else ray_cylinder(origin, subset, part)
        best = np.minimum(best, t)
    return candidates, best


@dataclass
class Hits:
    distance: np.ndarray
    class_id: np.ndarray
    instance: np.ndarray
    noise_m: np.ndarray
    colour: np.ndarray


def cast_scene(origin: np.ndarray, dirs: np.ndarray, ground: GroundModel, things: list[Thing],
               max_range_m: float) -> Hits:
    n = len(dirs)
    distance = ground.cast(origin, dirs)
    class_id = np.where(np.isfinite(distance), CLASS_IDS["ground"], CLASS_IDS["none"]).astype(np.uint8)
    instance = np.zeros(n, dtype=np.int32)
    noise = np.zeros(n)
    colour = np.tile(np.array([0.42, 0.42, 0.45]), (n, 1))
    sidewalk = np.abs((origin + np.where(np.isfinite(distance), distance, 0)[:, None] * dirs)[:, 1]) \
        > ground.road_half_width_m
    colour[sidewalk] = (0.62, 0.6, 0.56)
    for thing in things:
        candidates, t = cast_thing(origin, dirs, thing)
        closer = t < distance[candidates]
        index = candidates[closer]
        distance[index] = t[closer]
        class_id[index] = CLASS_IDS[thing.cls]
        instance[index] = thing.instance
        noise[index] = thing.noise_m
        colour[index] = thing.colour
    far = distance > max_range_m
    distance[far] = np.inf
    class_id[far] = CLASS_IDS["none"]
    instance[far] = 0
    return Hits(distance, class_id, instance, noise, colour)


# ---------------------------------------------------------------- actors and their motion

@dataclass
class Actor:
    """A moving (or parked) road user: unicycle motion with constant accel and yaw rate."""

    cls: str
    track_id: int
    size: tuple[float, float, float]
    x0: float
    y0: float
    yaw0: float
    speed0: float
    accel: float = 0.0
    yaw_rate: float = 0.0
    colour: tuple[float, float, float] = (0.5, 0.5, 0.5)
    states: list = field(default_factory=list)  # (x, y, yaw) per frame

    def simulate(self, frames: int, period_s: float, substeps: int = 10) -> None:
        x, y, yaw, speed = self.x0, self.y0, self.yaw0, self.speed0
        self.states = [(x, y, yaw)]
        dt = period_s / substeps
        for _ in range(frames - 1):
            for _ in range(substeps):
                x += speed * np.cos(yaw) * dt
                y += speed * np.sin(yaw) * dt
                yaw += self.yaw_rate * dt
                speed = max(0.0, speed + self.accel * dt)
            self.states.append((x, y, yaw))


def actor_parts(cls: str, size: tuple[float, float, float], x: float, y: float, z_bottom: float,
                yaw: float) -> list[BoxPrimitive]:
    """Box parts shaping the actor inside its (l, w, h) envelope."""
    length, width, height = size
    c, s = np.cos(yaw), np.sin(yaw)

    def part(dx: float, dy: float, z0: float, z1: float, l: float, w: float) -> BoxPrimitive:
        center = np.array([x + c * dx - s * dy, y + s * dx + c * dy, z_bottom + 0.5 * (z0 + z1)])
        return BoxPrimitive(center, np.array([0.5 * l, 0.5 * w, 0.5 * (z1 - z0)]), yaw)

    if cls in ("Car", "Van", "Truck"):
        body_top = 0.55 * height if cls == "Car" else 0.85 * height
        parts = [part(0, 0, 0.3, body_top, length, width)]
        cabin_length = 0.5 * length if cls == "Car" else (0.25 * length if cls == "Truck" else 0.7 * length)
        cabin_dx = -0.08 * length if cls == "Car" else (0.37 * length if cls == "Truck" else 0.1 * length)
        parts.append(part(cabin_dx, 0, body_top, height, cabin_length, 0.92 * width))
        if cls == "Truck":
            parts.append(part(-0.12 * length, 0, body_top, height, 0.74 * length, width))
        for sx in (-0.35, 0.35):
            for sy in (-0.42, 0.42):
                parts.append(part(sx * length, sy * width, 0.0, 0.35, 0.6, 0.16 * width + 0.05))
        return parts
    if cls == "Pedestrian":
        return [part(0, 0.12 * width, 0.0, 0.85, 0.3, 0.18), part(0, -0.12 * width, 0.0, 0.85, 0.3, 0.18),
                part(0, 0, 0.85, 1.5, 0.35, 0.55 * width), part(0, 0, 1.5, height, 0.25, 0.3)]
    if cls == "Cyclist":
        return [part(0, 0, 0.0, 0.95, length, 0.12), part(0, 0, 0.95, 1.45, 0.45, width),
                part(0.05, 0, 1.45, height, 0.25, 0.3)]
    raise ValueError(f"no shape for class {cls!r}")
