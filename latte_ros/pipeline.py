"""The pre-labelling graph's per-frame work in one process, stage by stage.

The nodes call these same core functions in the same order (ground_segmentation ->
image_fusion -> box_tracker with ``step_topic`` = proposals -> label_recorder), so a run of
``PrelabelPipeline`` gives the labels the separate-process graph writes; tests compare the
two, and the throughput benchmark times each stage here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from latte_ros.datasets.base import Frame
from latte_ros.fusion import FusionConfig, frame_proposals, label_points, project
from latte_ros.ground import GroundConfig, ground_under, segment_ground
from latte_ros.labels import LabelRecord
from latte_ros.msgs_util.pointcloud2 import finite_xyz_mask, xyz_array
from latte_ros.odometry import ScanOdometry, ScanOdometryConfig
from latte_ros.tracking import BoxTracker, TrackerConfig
from latte_ros.tracking_refit import RefitConfig, step_with_refits


@dataclass
class PipelineConfig:
    ground: GroundConfig = field(default_factory=GroundConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    tracker: TrackerConfig = field(default_factory=lambda: TrackerConfig(min_hits=2, max_coast_s=0.5))
    refit: RefitConfig = field(default_factory=RefitConfig)
    refit_skip_near_m: float = 2.0
    include_predicted: bool = False
    scan_odometry: bool = False  # the LiDAR's poses from its scans (a source without poses), as box_tracker's
    odometry: ScanOdometryConfig = field(default_factory=ScanOdometryConfig)


class PrelabelPipeline:
    def __init__(self, model=None, config: PipelineConfig = PipelineConfig()) -> None:
        # the LiDAR where fusion's lines of sight put it, for the tracker's re-fits too (as
        # the graph's box_tracker takes ``sight.*``)
        sight = config.fusion.oneclick.sight
        config = replace(config, refit=replace(config.refit, oneclick=replace(config.refit.oneclick, sight=sight)))
        self.model, self.config = model, config
        self.tracker = BoxTracker(config.tracker, sight.sensor_xyz)
        self.odometry = ScanOdometry(config.odometry) if config.scan_odometry else None
        self.seconds: dict[str, float] = {"ground_segmentation": 0.0, "image_fusion": 0.0, "box_tracker": 0.0}

    def run_frame(self, frame: Frame) -> list[LabelRecord]:
        """The labels the recorder writes for ``frame``."""
        start = time.perf_counter()
        points = frame.points[finite_xyz_mask(frame.points)] if len(frame.points) else frame.points
        xyz = xyz_array(points).astype(np.float64)
        result = segment_ground(xyz, self.config.ground)
        nonground = xyz_array(points[~result.ground]).astype(np.float64)
        # as the graph passes it on: the non-ground cloud's float32 height_above_ground field
        under = ground_under(nonground, result.heights_m[~result.ground].astype(np.float32))
        t1 = time.perf_counter()
        point_labels = None
        if self.model is not None and frame.image is not None and frame.calib is not None:
            height, width = frame.image.shape[:2]
            projection = project(nonground, frame.calib, width, height, self.config.fusion.min_depth_m)
            point_labels = label_points(nonground, self.model(frame.image), projection, self.config.fusion)
        boxes = frame_proposals(nonground, point_labels, self.config.fusion, frame.stamp_ns, under,
                                xyz[result.ground])
        t2 = time.perf_counter()
        # as the player publishes it on /latte/odom: with the sensor's pose, tracks live in the world
        pose = frame.extra.get("T_world_from_lidar")
        if self.odometry is not None:
            pose = self.odometry.register(nonground, frame.stamp_ns)
        step = step_with_refits(self.tracker, frame.stamp_ns, boxes, nonground, self.config.refit_skip_near_m,
                                self.config.refit, pose)
        t3 = time.perf_counter()
        for key, value in zip(self.seconds, (t1 - start, t2 - t1, t3 - t2)):
            self.seconds[key] += value
        return [r for r in step.boxes if self.config.include_predicted or r.source != "predicted"]
