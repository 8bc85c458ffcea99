"""Procedural street scenes seen by a spinning 64-beam LiDAR and a pinhole camera.

Deterministic by seed; exact ground truth: boxes with track ids, per-point and per-pixel
class/instance. The embedded default of the demo and the source of truth for tests.

The ego vehicle is parked by default (world frame = its LiDAR frame). With ``ego_speed_mps``
(and ``ego_yaw_rate_dps``) it drives: each sweep and image is cast from where it is, and
points and boxes are in that frame's LiDAR frame. ``extra["T_world_from_lidar"]`` is its pose
(the identity while parked), as a KITTI drive's OXTS or a bag's odometry give it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterator

import numpy as np

from latte_ros.calibration import Calibration
from latte_ros.datasets.base import POINT_DTYPE, Frame
from latte_ros.datasets.raycast import BoxPrimitive, CylinderPrimitive
from latte_ros.datasets.synthetic_world import (
    ACTOR_CLASSES, CLASS_IDS, REFLECTANCE, SIZE_PRIORS, Actor, GroundModel, Thing, actor_parts, cast_scene,
)
from latte_ros.geometry import Box3D, bev_intersection_area
from latte_ros.labels import LabelRecord


@dataclass(frozen=True)
class SyntheticConfig:
    seed: int = 7
    frames: int = 30
    period_s: float = 0.1
    beams: int = 64
    azimuth_steps: int = 1800        # 0.2 deg, ~115k rays a sweep
    max_range_m: float = 70.0
    range_noise_m: float = 0.015
    dropout: float = 0.03
    image_width: int = 621
    image_height: int = 188
    focal_px: float = 360.0
    render_image: bool = True
    moving_cars: int = 6
    vans: int = 1
    trucks: int = 1
    parked_cars: int = 4
    pedestrians: int = 5
    cyclists: int = 2
    ego_speed_mps: float = 0.0       # along the road (+x) from the origin
    ego_yaw_rate_dps: float = 0.0    # turning, counter-clockwise positive
    ground: GroundModel = GroundModel()


def hdl64_elevations_deg(beams: int = 64) -> np.ndarray:
    """HDL-64E-like elevation table: upper block +2..-8.33 deg, lower block -8.83..-24.33 deg."""
    upper = np.linspace(2.0, -8.33, beams // 2)
    lower = np.linspace(-8.83, -24.33, beams - beams // 2)
    return np.concatenate([upper, lower])


def kitti_like_calibration(config: SyntheticConfig) -> Calibration:
    """Camera 0.27 m ahead of and 0.08 m below the LiDAR, looking along +x (KITTI layout)."""
    rotation = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # lidar -> camera axes
    camera_in_lidar = np.array([0.27, 0.0, -0.08])
    Tr = np.hstack([rotation, (-rotation @ camera_in_lidar)[:, None]])
    P = np.array([[config.focal_px, 0.0, config.image_width / 2.0, 0.0],
                  [0.0, config.focal_px, config.image_height / 2.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    return Calibration(P, np.eye(3), Tr, (config.image_width, config.image_height))


class SceneSampler:
    """Places static structure and non-overlapping actors with KITTI-like motion."""

    def __init__(self, config: SyntheticConfig) -> None:
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        self.ground = config.ground
        self.ego_poses = self._ego_poses()

    def _ego_poses(self) -> list[np.ndarray]:
        """T_world_from_lidar per frame: the ego LiDAR driven as a unicycle over the ground."""
        c = self.config
        ego = Actor("Car", 0, (4.0, 1.8, 1.5), 0.0, 0.0, 0.0, c.ego_speed_mps,
                    yaw_rate=float(np.deg2rad(c.ego_yaw_rate_dps)))
        ego.simulate(c.frames, c.period_s)
        poses = []
        for x, y, yaw in ego.states:
            T = np.eye(4)
            T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
            T[:3, 3] = (x, y, float(self.ground.height(x, y) - self.ground.height(0.0, 0.0)))
            poses.append(T)
        return poses

    @property
    def ego_moves(self) -> bool:
        return self.config.ego_speed_mps != 0.0 or self.config.ego_yaw_rate_dps != 0.0

    def static_things(self) -> list[Thing]:
        rng, g = self.rng, self.ground
        things: list[Thing] = []
        instance = 1000
        for side in (-1.0, 1.0):
            x = -60.0
            while x < 60.0:
                length, depth, height = rng.uniform(12, 30), rng.uniform(6, 12), rng.uniform(5, 14)
                y = side * (g.road_half_width_m + 4.0 + depth / 2)
                z0 = float(g.height(x + length / 2, y))
                things.append(Thing("building", instance, [BoxPrimitive(
                    np.array([x + length / 2, y, z0 + height / 2]), np.array([length / 2, depth / 2, height / 2]),
                    0.0)], tuple(rng.uniform(0.45, 0.75, 3) * (1.0, 0.9, 0.8))))
                instance += 1
                x += length + rng.uniform(2, 8)
            for x in np.arange(-55.0, 60.0, rng.uniform(12, 18)):
                y = side * (g.road_half_width_m + 0.4)
                z0 = float(g.height(x, y))
                things.append(Thing("pole", instance, [CylinderPrimitive(float(x), float(y), 0.12, z0,
                                                                         z0 + rng.uniform(4, 7))], (0.3, 0.3, 0.32)))
                instance += 1
            for x in rng.uniform(-55, 60, 8):
                y = side * (g.road_half_width_m + rng.uniform(2.5, 3.5))
                z0 = float(g.height(x, y))
                size = rng.uniform([0.8, 0.8, 0.6], [2.5, 1.5, 1.3])
                things.append(Thing("vegetation", instance, [BoxPrimitive(
                    np.array([x, y, z0 + size[2] / 2]), size / 2, float(rng.uniform(0, np.pi)))],
                    (0.2, 0.5, 0.2), noise_m=0.08))
                instance += 1
        return things

    def actors(self) -> list[Actor]:
        c, g = self.config, self.ground
        half = g.road_half_width_m
        plan = ([("Car", "moving")] * c.moving_cars + [("Van", "moving")] * c.vans
                + [("Truck", "moving")] * c.trucks + [("Car", "parked")] * c.parked_cars
                + [("Pedestrian", "walk")] * c.pedestrians + [("Cyclist", "ride")] * c.cyclists)
        actors: list[Actor] = []
        for track_id, (cls, motion) in enumerate(plan, start=1):
            for _ in range(200):
                actor = self._sample_actor(cls, motion, track_id, half)
                actor.simulate(c.frames, c.period_s)
                if self._is_free(actor, actors):
                    actors.append(actor)
                    break
        return actors

    def _sample_actor(self, cls: str, motion: str, track_id: int, half: float) -> Actor:
        rng = self.rng
        mean, spread = SIZE_PRIORS[cls]
        size = tuple(float(v) for v in np.asarray(mean) * rng.normal(1.0, spread, 3))
        colour = tuple(float(v) for v in rng.uniform(0.1, 0.95, 3))
        if motion == "moving":
            direction = rng.choice([-1.0, 1.0])
            lane_y = -direction * rng.choice([1.8, 5.0])
            return Actor(cls, track_id, size, float(rng.uniform(-45, 45)), float(lane_y),
                         0.0 if direction > 0 else np.pi, float(rng.uniform(4, 13)),
                         accel=float(rng.choice([0.0, 0.0, 1.5, -1.5])),
                         yaw_rate=float(rng.choice([0.0, 0.0, 0.0, 0.12, -0.12])), colour=colour)
        if motion == "parked":
            side = rng.choice([-1.0, 1.0])
            return Actor(cls, track_id, size, float(rng.uniform(-40, 40)), float(side * (half - 1.1)),
                         float(rng.choice([0.0, np.pi]) + rng.normal(0, 0.03)), 0.0, colour=colour)
        if motion == "walk":
            side = rng.choice([-1.0, 1.0])
            crossing = rng.uniform() < 0.25
            y0 = side * (half + 1.5) if not crossing else side * rng.uniform(0, half)
            yaw = (rng.choice([0.0, np.pi]) if not crossing else -side * np.pi / 2) + rng.normal(0, 0.05)
            return Actor(cls, track_id, size, float(rng.uniform(-30, 35)), float(y0), float(yaw),
                         float(rng.uniform(0.8, 1.6)), colour=colour)
        direction = rng.choice([-1.0, 1.0])
        return Actor(cls, track_id, size, float(rng.uniform(-35, 35)), float(-direction * 6.0),
                     0.0 if direction > 0 else np.pi, float(rng.uniform(3, 6)), colour=colour)

    def _is_free(self, actor: Actor, others: list[Actor]) -> bool:
        for k in range(0, len(actor.states), 3):
            box = self.box_of(actor, k, margin_m=0.6)
            ego_x, ego_y = (np.linalg.inv(self.ego_poses[k]) @ np.array([*box.center, 1.0]))[:2]
            if abs(ego_x) < 4.0 and abs(ego_y) < 2.0:
                return False  # the ego vehicle is there
            for other in others:
                if bev_intersection_area(box, self.box_of(other, k, margin_m=0.6)) > 0:
                    return False
        return True

    def box_of(self, actor: Actor, k: int, margin_m: float = 0.0) -> Box3D:
        x, y, yaw = actor.states[k]
        z0 = float(self.ground.height(x, y))
        length, width, height = actor.size
        return Box3D((x, y, z0 + height / 2), (length + margin_m, width + margin_m, height), float(yaw), "velodyne")


class Synthetic:
    """A synthetic sequence as a dataset; frames are generated on demand and are exact."""

    sequential = True

    def __init__(self, config: SyntheticConfig | None = None) -> None:
        self.config = config or SyntheticConfig()
        sampler = SceneSampler(self.config)
        self.sampler = sampler
        self.static = sampler.static_things()
        self.actors = sampler.actors()
        self.calib = kitti_like_calibration(self.config)
        self.elevations_rad = np.deg2rad(hdl64_elevations_deg(self.config.beams))
        self.name = f"synthetic:seed={self.config.seed}"
        self.has_gt = True
        self.has_points = True
        self.has_poses = True

    def __len__(self) -> int:
        return self.config.frames

    def __iter__(self) -> Iterator[Frame]:
        return (self[i] for i in range(len(self)))

    def gt_boxes(self, k: int) -> list[LabelRecord]:
        """Frame ``k``'s boxes in its LiDAR frame."""
        stamp = self.stamp_ns(k)
        boxes = [self.sampler.box_of(a, k) for a in self.actors]
        if self.sampler.ego_moves:  # (parked: the world boxes as they are, yaw unwrapped)
            T_lidar_from_world = np.linalg.inv(self.sampler.ego_poses[k])
            boxes = [box.transformed(T_lidar_from_world) for box in boxes]
        return [LabelRecord(frame=k, cls=a.cls, box=box, track_id=a.track_id, source="gt", stamp_ns=stamp)
                for a, box in zip(self.actors, boxes)]

    def pose_extra(self, k: int) -> dict:
        return {"T_world_from_lidar": self.sampler.ego_poses[k]}

    def frame_labels(self, k: int) -> Frame:
        """Frame ``k`` with its GT boxes and stamp only (nothing rendered)."""
        if not 0 <= k < len(self):
            raise IndexError(k)
        return Frame(index=k, stamp_ns=self.stamp_ns(k), points=np.zeros(0, dtype=POINT_DTYPE),
                     calib=self.calib, gt=self.gt_boxes(k), extra=self.pose_extra(k))

    def stamp_ns(self, k: int) -> int:
        return int(round(k * self.config.period_s * 1e9))

    def things_at(self, k: int) -> list[Thing]:
        things = list(self.static)
        for actor in self.actors:
            box = self.sampler.box_of(actor, k)
            parts = actor_parts(actor.cls, actor.size, box.center[0], box.center[1], box.bottom_z, box.yaw)
            things.append(Thing(actor.cls, actor.track_id, parts, actor.colour))
        return things

    def __getitem__(self, k: int) -> Frame:
        if not 0 <= k < len(self):
            raise IndexError(k)
        rng = np.random.default_rng([self.config.seed, k])
        things = self.things_at(k)
        T_world_from_lidar = self.sampler.ego_poses[k]
        points, point_class, point_instance, ring = self._sweep(things, rng, T_world_from_lidar)
        extra = {"point_class": point_class, "point_instance": point_instance, "ring": ring, **self.pose_extra(k)}
        image = None
        if self.config.render_image:
            image, pixel_class, pixel_instance = self._render(things, rng, T_world_from_lidar)
            extra.update(image_class=pixel_class, image_instance=pixel_instance)
        gt = self.gt_boxes(k)
        counts = np.bincount(point_instance, minlength=max(a.track_id for a in self.actors) + 1) \
            if self.actors else np.zeros(1, int)
        gt = [replace(r, extra={"num_points": int(counts[r.track_id]) if r.track_id < len(counts) else 0})
              for r in gt]
        return Frame(index=k, stamp_ns=self.stamp_ns(k), points=points, image=image, calib=self.calib, gt=gt,
                     lidar_frame="velodyne", camera_frame="camera", extra=extra)

    def _sweep(self, things: list[Thing], rng: np.random.Generator, T_world_from_lidar: np.ndarray):
        c = self.config
        azimuth = np.linspace(-np.pi, np.pi, c.azimuth_steps, endpoint=False)
        elevation, azimuth = np.meshgrid(self.elevations_rad, azimuth, indexing="ij")
        dirs = np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                         np.sin(elevation)], axis=-1).reshape(-1, 3)
        ring = np.repeat(np.arange(c.beams, dtype=np.uint16), c.azimuth_steps)
        hits = cast_scene(T_world_from_lidar[:3, 3], dirs @ T_world_from_lidar[:3, :3].T, c.ground, things,
                          c.max_range_m)
        keep = np.isfinite(hits.distance) & (rng.uniform(size=len(dirs)) >= c.dropout)
        distance = hits.distance[keep] + rng.normal(0.0, 1.0, keep.sum()) * (c.range_noise_m + hits.noise_m[keep])
        xyz = dirs[keep] * distance[:, None]
        class_id = hits.class_id[keep]
        reflect = np.array([REFLECTANCE.get(name, 0.3) for name in _class_names_by_id()])[class_id]
        intensity = np.clip(reflect + rng.normal(0, 0.05, len(xyz)), 0.0, 1.0)
        points = np.empty(len(xyz), dtype=POINT_DTYPE)
        points["x"], points["y"], points["z"], points["intensity"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], intensity
        return points, class_id, hits.instance[keep], ring[keep]

    def _render(self, things: list[Thing], rng: np.random.Generator, T_world_from_lidar: np.ndarray):
        c, calib = self.config, self.calib
        u, v = np.meshgrid(np.arange(c.image_width) + 0.5, np.arange(c.image_height) + 0.5)
        K = calib.P[:, :3]
        rays_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1).reshape(-1, 3)
        T_world_from_cam = T_world_from_lidar @ calib.T_lidar_from_cam
        dirs = rays_cam @ T_world_from_cam[:3, :3].T
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        origin = T_world_from_cam[:3, 3]
        hits = cast_scene(origin, dirs, c.ground, things, 150.0)
        sky = np.clip(np.array([0.55, 0.7, 0.9]) + 0.3 * dirs[:, 2:3], 0, 1)
        depth = np.where(np.isfinite(hits.distance), hits.distance, 150.0)
        shade = (1.0 - 0.55 * np.clip(depth / 80.0, 0, 1))[:, None]
        colour = np.where(np.isfinite(hits.distance)[:, None], hits.colour * shade, sky)
        colour = colour + rng.normal(0, 0.02, colour.shape)
        image = (np.clip(colour, 0, 1) * 255).astype(np.uint8).reshape(c.image_height, c.image_width, 3)
        shape = (c.image_height, c.image_width)
        return image, hits.class_id.reshape(shape), hits.instance.reshape(shape)

    # ------------------------------------------------------------ writing out

    def write_kitti(self, root: str | Path, layout: str = "tracking", sequence: str = "0000") -> Path:
        """Write as a KITTI tracking sequence (velodyne/SEQ, image_02/SEQ, calib, label_02)
        or as a KITTI object split (velodyne, image_2, calib, label_2)."""
        import cv2

        from latte_ros.io_util import write_text_atomic
        from latte_ros.labels import kitti_object_text, kitti_tracking_text

        root = Path(root) / "training"
        records: list[LabelRecord] = []
        for frame in self:
            name = f"{frame.index:06d}"
            folder = ("velodyne/" + sequence) if layout == "tracking" else "velodyne"
            image_folder = ("image_02/" + sequence) if layout == "tracking" else "image_2"
            (root / folder).mkdir(parents=True, exist_ok=True)
            (root / image_folder).mkdir(parents=True, exist_ok=True)
            xyzi = np.stack([frame.points[n] for n in POINT_DTYPE.names], axis=1).astype("<f4")
            xyzi.tofile(root / folder / f"{name}.bin")
            if frame.image is not None:
                cv2.imwrite(str(root / image_folder / f"{name}.png"), frame.image[:, :, ::-1])
            if layout == "object":
                write_text_atomic(root / "calib" / f"{name}.txt", self.calib.to_kitti_text())
                write_text_atomic(root / "label_2" / f"{name}.txt", kitti_object_text(frame.gt, self.calib))
            records.extend(frame.gt)
        if layout == "tracking":
            write_text_atomic(root / "calib" / f"{sequence}.txt", self.calib.to_kitti_text())
            write_text_atomic(root / "label_02" / f"{sequence}.txt", kitti_tracking_text(records, self.calib))
        return root.parent


def _class_names_by_id() -> list[str]:
    names = ["none"] * (max(CLASS_IDS.values()) + 1)
    for name, index in CLASS_IDS.items():
        names[index] = name
    return names


__all__ = ["ACTOR_CLASSES", "CLASS_IDS", "Synthetic", "SyntheticConfig", "hdl64_elevations_deg",
           "kitti_like_calibration"]
