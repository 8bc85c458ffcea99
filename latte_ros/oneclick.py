"""One-click annotation: a click on an object -> its cluster -> its 3D box.

A frame is prepared once (ground removal), then every click is cheap: region growing over
the click's neighbourhood and a box fit on the local ground plane.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from latte_ros.boxfit import RIGID_CLASSES, BoxFitConfig, fit_box, fit_box_to_prior
from latte_ros.cluster import ClickError, ClusterConfig, cluster_from_click
from latte_ros.geometry import Box3D
from latte_ros.ground import GroundConfig, GroundResult, segment_ground
from latte_ros.occlusion import ScanView, SightConfig
from latte_ros.poles import without_poles
from latte_ros.quantiles import median


@dataclass(frozen=True)
class OneClickConfig:
    ground: GroundConfig = field(default_factory=GroundConfig)
    cluster: ClusterConfig = field(default_factory=ClusterConfig)
    boxfit: BoxFitConfig = field(default_factory=BoxFitConfig)
    footprint_min_height_m: float = 0.15  # cluster points lower than this above ground don't shape the box
    # Nor do points below body_min_height_m lying farther than low_reach_m (BEV) from every
    # point above it: a wheel or a foot stands under its body, while a ring of ground the
    # segmentation missed on a slope lies beside it, a little above a plane fitted a little
    # low. Measured on 9 synthetic scenes: ops per object summed 5.344 -> 5.092 (a parked
    # car's box 1.92 m wide for 1.51 m, 30 frames: ground 0.31 m beside it; 0.25 m: 5.105,
    # 0.4 m: 5.088); one-click: synthetic Car mean BEV IoU 0.870 -> 0.869, KITTI 0.785.
    body_min_height_m: float = 0.3
    low_reach_m: float = 0.3
    sight: SightConfig = field(default_factory=SightConfig)


@dataclass
class PreparedFrame:
    """A cloud split into ground and non-ground, ready for clicks."""

    points_xyz: np.ndarray
    ground: GroundResult
    sight: SightConfig = field(default_factory=SightConfig)

    @property
    def nonground_xyz(self) -> np.ndarray:
        return self.points_xyz[~self.ground.ground]

    @property
    def ground_xyz(self) -> np.ndarray:
        return self.points_xyz[self.ground.ground]

    @cached_property
    def view(self) -> ScanView:
        """The scan's lines of sight, made once for all of the frame's clicks."""
        return ScanView(self.nonground_xyz, self.sight, self.ground_xyz)


@dataclass
class ClickResult:
    box: Box3D
    cls: str
    cluster_xyz: np.ndarray


def prepare(points_xyz: np.ndarray, config: OneClickConfig = OneClickConfig()) -> PreparedFrame:
    points = np.asarray(points_xyz, dtype=np.float64)[:, :3]
    points = points[np.all(np.isfinite(points), axis=1)]
    return PreparedFrame(points, segment_ground(points, config.ground), config.sight)


def local_ground_z(ground_xyz: np.ndarray, x: float, y: float, radius_m: float = 3.0) -> float | None:
    """Median height of the ground points within ``radius_m`` (BEV) of (x, y), if any."""
    if ground_xyz is None or len(ground_xyz) == 0:
        return None
    near = np.hypot(ground_xyz[:, 0] - x, ground_xyz[:, 1] - y) <= radius_m
    return median(ground_xyz[near, 2]) if near.sum() >= 3 else None


def annotate_click(nonground_xyz: np.ndarray, click_xyz: np.ndarray,
                   ground: GroundResult | np.ndarray | None, config: OneClickConfig = OneClickConfig(),
                   cls: str | None = None, prior_yaw: float | None = None,
                   view: ScanView | None = None) -> ClickResult:
    """Box of the object under ``click_xyz``; raises ClickError for empty space or ground.

    ``ground``: the frame's ground planes, or its ground points (N, 3), or None (the box
    bottom is then the cluster's lowest point). ``view``: the non-ground scan's lines of
    sight (``ScanView(nonground_xyz, config.sight)``; made here when not given)."""
    indices = cluster_from_click(nonground_xyz, click_xyz, config.cluster)
    cluster = np.asarray(nonground_xyz)[indices, :3]
    if len(cluster) < 2:
        raise ClickError(f"the clicked object has only {len(cluster)} point(s)")
    view = view if view is not None else ScanView(nonground_xyz, config.sight)
    box, label = fit_cluster(cluster, ground, config, cls=cls, prior_yaw=prior_yaw, view=view)
    return ClickResult(box, label, cluster)


def fit_cluster(cluster_xyz: np.ndarray, ground: GroundResult | np.ndarray | None,
                config: OneClickConfig = OneClickConfig(), cls: str | None = None,
                prior_yaw: float | None = None, prior_box: Box3D | None = None,
                view: ScanView | None = None) -> tuple[Box3D, str]:
    """(box, class) of an object's points on the local ground. With ``prior_box`` (a tracked
    rigid object's prediction) its size is kept and only heading and placement are fitted;
    with ``view`` (the scan's lines of sight) a face seen to end is not completed past it."""
    body, ground_z = footprint(cluster_xyz, ground, config)
    # without a view (a tracker's re-fit), the LiDAR is where the sight config puts it
    sensor_xy = view.sensor_xy if view is not None else tuple(config.sight.sensor_xyz[:2])
    if prior_box is not None:
        cls = cls or "Car"
        if cls in RIGID_CLASSES:
            body = body[without_poles(body)]  # grown, the box would take in a post the car passes
        return fit_box_to_prior(body, prior_box, ground_z, config.boxfit, cls, sensor_xy=sensor_xy), cls
    if cls is None or cls in RIGID_CLASSES:
        vehicle = without_poles(body)
        if not vehicle.all():
            box, label = fit_box(body[vehicle], ground_z, config.boxfit, prior_yaw=prior_yaw, cls=cls,
                                 sensor_xy=sensor_xy, view=view)
            if label in RIGID_CLASSES:  # a vehicle with a post beside it, not a person by a car
                return box, label
    return fit_box(body, ground_z, config.boxfit, prior_yaw=prior_yaw, cls=cls, sensor_xy=sensor_xy, view=view)


def footprint(cluster_xyz: np.ndarray, ground: GroundResult | np.ndarray | None,
              config: OneClickConfig = OneClickConfig()) -> tuple[np.ndarray, float | None]:
    """(the points that shape an object's box, the local ground height under it (m) or None),
    as ``fit_cluster`` takes ``ground``; for a caller fitting one object more than once."""
    centre = cluster_xyz.mean(axis=0)
    heights = None
    if isinstance(ground, GroundResult):
        ground_z = ground.ground_z(float(centre[0]), float(centre[1]))
        heights = ground.height_above_ground(cluster_xyz)
    else:
        ground_z = local_ground_z(ground, float(centre[0]), float(centre[1])) if ground is not None else None
        if ground_z is not None:
            heights = cluster_xyz[:, 2] - ground_z
    # ground clutter the region grew into widens the footprint; the box bottom is the plane
    raised = _footprint_mask(cluster_xyz, heights, config) if heights is not None else None
    body = cluster_xyz[raised] if raised is not None and raised.sum() >= 3 else cluster_xyz
    return body, ground_z


def _footprint_mask(cluster_xyz: np.ndarray, heights_m: np.ndarray, config: OneClickConfig) -> np.ndarray:
    """The points that shape the box: above ``footprint_min_height_m``, and the low ones
    (below ``body_min_height_m``) only within ``low_reach_m`` of the body above them."""
    raised = heights_m > config.footprint_min_height_m
    body = heights_m > config.body_min_height_m
    low = np.flatnonzero(raised & ~body)
    if body.sum() < 3 or len(low) == 0:
        return raised
    distance, _ = cKDTree(cluster_xyz[body, :2]).query(cluster_xyz[low, :2], distance_upper_bound=config.low_reach_m)
    raised[low[np.isinf(distance)]] = False
    return raised
