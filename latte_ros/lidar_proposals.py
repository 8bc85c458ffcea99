"""Vehicle and moving-person proposals from the LiDAR alone, where no image model looks.

A front camera sees a quarter of a spinning LiDAR's scan: on the synthetic street 61 % of
the objects with 10 or more points lie outside its view, and a bag without a camera (or a
run without a model) has no proposals at all. There every car would be drawn by hand.

Without an image there is no class evidence, so only what the points alone tell apart is
proposed: a vehicle, as a cluster standing on the ground (its lowest points near it: tree
crowns and awnings float), as tall as a car's roof to a van's (a hedge or a fence is lower,
a building higher), and showing at least a car's width along its longer side and a metre
across (a pole, a trunk or a person shows less, a wall more). Measured on the real kitti_raw
drive, in the camera's view, against YOLOX's fusion proposals: 60 of 80 such clusters were
vehicles the image model found too; 2.5 m instead of 1.5 m along the longer side: 24 of 27,
but on the 9 synthetic scenes the whole scan's operations per object went 22.90 -> 15.78
instead of -> 14.13 (``benchmarks/bench_lidar_proposals.py``). A vehicle straight ahead or behind shows its rear
(or front) alone, a car's width (1.2-2.2 m) across the line of sight and less than a metre
along it (``end_on``): its box is laid along the line of sight. On the 9 synthetic scenes
that took the whole scan's operations per object 7.50 -> 6.77, the camera's view unchanged;
on kitti_raw it adds 4 boxes in 20 frames, 3 of them the car ahead in the sensor's lane.
From afar such a car may be two clusters, stacked along the line of sight (``join_stacked``),
and so may a van or pickup whose lower body steps down behind its cab.

Where an image model looks, it has the say where it judged (``fusion.judged_points``): a
per-pixel model judges every point in view; a detector all but the points under a vehicle's
box (one it scored too low, or another's) that no detection claimed. On kitti_raw, YOLOX-nano
left 10 such vehicles in view that the LiDAR proposes (each one a car, by eye).

Each proposal is fitted like a click's (``fit_box``, completed where the LiDAR saw past its
ends) as the class its shape gives (Car or Van: one wider than 2.3 m, which the fit's guess
calls a truck, is a Van within these heights and lengths), with ``extra.lidar_only`` set.

A cluster taller than a van (``trucks``) that shows a truck's L or, end-on, its rear or
front face, or one longer than a van whose top the highest beam cuts off (a truck passing
close by), is proposed as a Truck with ``extra.moving_only``: where the beams end below a
building's first storey, a building's corner looks the same, and only motion tells them
apart (the tracker wants 3 m/s along the box's length: ``TrackerConfig.moving_only_vehicle_*``).
9 synthetic scenes, whole scan 5.424 -> 4.997 operations per object, the camera's view
unchanged; on kitti_raw (with scan odometry) one more track: a bus driving behind the sensor.

A person-sized cluster (``people``: standing on the ground, or with its legs hidden behind
something nearer, its top 1.0-2.2 m above it, at most 2.3 x 1.3 m of footprint) is proposed as the Pedestrian or Cyclist its shape gives, with
``extra.moving_only``: what tells a person from a pole, a trunk or a bin to a LiDAR is that
a person moves. The tracker reports such a track only once its path, in a world frame, shows
it moving (``TrackerConfig.moving_only_min_speed_mps``); without the sensor's poses it never
does. A person standing still is left to the image model or a click.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from latte_ros.boxfit import SIZE_STD, TYPICAL_SIZE, Headings, fit_box, visible_box
from latte_ros.cluster import euclidean_clusters, voxel_representatives
from latte_ros.geometry import Box3D, bev_iou, sight_axes, wrap_angle
from latte_ros.labels import LabelRecord
from latte_ros.occlusion import ScanView
from latte_ros.oneclick import OneClickConfig, footprint
from latte_ros.poles import without_poles
from latte_ros.quantiles import median, percentile
from latte_ros.sampling import BeamRuns, beam_bands, beam_runs, range_roughness_m, rough_points

WHERE = ("outside_view", "everywhere", "off")
PROPOSED_CLASSES = ("Car", "Van")
PERSON_CLASSES = ("Pedestrian", "Cyclist")


@dataclass(frozen=True)
class LidarProposalConfig:
    # outside_view: where the image model passed no verdict (``fusion.judged_points``): outside
    # the camera's view, and in it, a vehicle a detector saw but did not detect (a per-pixel
    # model judges all it sees); everywhere in a frame without a model or image. everywhere:
    # where the model judged too, beside its proposals. off
    where: str = "outside_view"
    cluster_eps_m: float = 0.6
    cluster_voxel_m: float = 0.15   # the whole scan is clustered over one point per voxel
    min_points: int = 15
    # BEV from the LiDAR; farther clusters show too little (9 synthetic scenes, whole scan:
    # 6.77 operations per object at 50 m, 6.20 at 70)
    max_range_m: float = 70.0
    max_bottom_m: float = 0.6       # above the ground: where the cluster's lowest points lie
    min_top_m: float = 1.2          # above the ground: where its highest point lies
    max_top_m: float = 2.3
    min_length_m: float = 1.5       # its points' extent along and across its fitted heading
    max_length_m: float = 6.5
    min_width_m: float = 1.0
    max_width_m: float = 2.6
    # a vehicle seen from straight behind or ahead shows its rear (or front) alone: a car's
    # width across the line of sight, little depth along it
    end_on: bool = True
    end_on_min_face_m: float = 1.2
    end_on_max_face_m: float = 2.2
    end_on_min_angle_deg: float = 60.0  # between the face and the line of sight
    # a vehicle seen end-on from afar may fall into two clusters, its bumper and boot and,
    # behind them, its rear window and roof (the boot lid between, flat to the beams, returns
    # little): such stacked parts are joined
    join_stacked: bool = True
    # taller than a van (its top above max_top_m): a truck, shown by an L of a truck's length
    # and width or, end-on, by its rear or front face alone (a truck's width, shallow, across
    # the line of sight); a single long face (a wall's, a fence's) is no truck. Where the
    # highest beam ends below a building's first storey, a building's corner shows such an L:
    # as a person's, a truck's track is reported once it moves (``extra.moving_only``)
    trucks: bool = True
    truck_max_top_m: float = 4.5
    truck_min_length_m: float = 4.0
    truck_max_length_m: float = 18.0
    truck_min_width_m: float = 1.8
    truck_max_width_m: float = 2.9
    truck_min_face_m: float = 2.0
    truck_max_face_m: float = 2.9
    max_seen_share: float = 0.5     # outside_view: at most this share of its points in the camera's view
    score: float = 0.5
    # the median second difference of range along a beam on the cluster
    # (``sampling.range_roughness_m``): a vehicle's body 0.02-0.03 m, up to 0.08 m on a car
    # seen through its rear window (kitti_raw); vegetation 0.12-0.29 m in the synthetic
    # scene, trees 58 m out on kitti_raw 0.27-0.62 m
    max_roughness_m: float = 0.1
    # person-sized clusters, for the tracker to report once they move (see the module's text)
    people: bool = True
    person_max_range_m: float = 40.0
    person_max_bottom_m: float = 0.4
    # or higher, up to person_min_top_m, where something nearer hides what lies below: a
    # person's torso behind a parked car (vehicles: see ``_stands``)
    person_hidden_bottom: bool = True
    person_min_top_m: float = 1.0
    person_max_top_m: float = 2.2
    person_max_length_m: float = 2.3  # its points' extent (a bicycle's length)
    person_max_width_m: float = 1.3
    person_score: float = 0.3

    def __post_init__(self) -> None:
        if self.where not in WHERE:
            raise ValueError(f"lidar proposals where={self.where!r}: one of {', '.join(WHERE)}")


def lidar_proposals(points_xyz: np.ndarray, ground_under_points: np.ndarray | None, view: ScanView,
                    config: LidarProposalConfig = LidarProposalConfig(),
                    oneclick: OneClickConfig = OneClickConfig(), seen: np.ndarray | None = None,
                    stamp_ns: int = 0, first_id: int = 0) -> list[LabelRecord]:
    """Vehicle and person boxes of the non-ground cloud ``points_xyz`` (its frame), numbered
    from ``first_id``. ``ground_under_points``: the ground below each point
    (``ground.ground_under``; None: nothing is proposed, as nothing tells what stands on the
    ground); ``view``: the scan's lines of sight; ``seen``: which points an image model passed
    a verdict on (``PointLabels.judged``; None: it judged none, so every cluster may be proposed)."""
    if config.where == "off" or ground_under_points is None or len(points_xyz) == 0:
        return []
    points = np.asarray(points_xyz, dtype=float)[:, :3]
    offset = points[:, :2] - np.asarray(view.sensor_xy)
    near = np.flatnonzero(np.all(np.isfinite(points), axis=1) & (np.hypot(offset[:, 0], offset[:, 1]) <= config.max_range_m))
    heights = points[:, 2] - np.asarray(ground_under_points, dtype=float)[:, 2]
    out: list[LabelRecord] = []
    clusters = [near[c] for c in euclidean_clusters(points[near], eps_m=config.cluster_eps_m,
                                                    min_points=config.min_points, voxel_m=config.cluster_voxel_m)]
    if config.join_stacked:
        clusters = _stacked_joined(clusters, points, heights, view.sensor_xy)
    parts = [part for members in clusters for part in _smooth_parts(members, points, heights, view, config)]
    for members, runs in parts:
        if config.where == "outside_view" and seen is not None and seen[members].mean() > config.max_seen_share:
            continue  # the image model's to name
        cluster, cluster_heights, under = points[members], heights[members], ground_under_points[members]
        extra = {"num_points": int(len(members)), "lidar_only": True}
        found = _vehicle(cluster, cluster_heights, under, view, config, oneclick, runs)
        score = config.score
        if found is None and config.people and _within(cluster, view, config.person_max_range_m):
            found, score = _person(cluster, cluster_heights, under, view, config, oneclick), config.person_score
            extra["moving_only"] = True
        if found is None:
            continue
        box, cls, visible_lw = found
        if cls == "Truck":  # as tall as a building's lowest storey where the beams end: only motion tells
            extra["moving_only"] = True
        out.append(LabelRecord(frame=-1, cls=cls, box=box, track_id=first_id + len(out), score=score,
                               source="proposal", stamp_ns=stamp_ns, extra={**extra, "visible_lw": visible_lw}))
    return out


ROUGH_SPLIT_SHARE = 0.3  # of a cluster's points, rough (a bush in it): its smooth points are clustered apart


def _smooth_parts(members: np.ndarray, points_xyz: np.ndarray, heights_m: np.ndarray, view: ScanView,
                  config: LidarProposalConfig) -> list[tuple[np.ndarray, BeamRuns | None]]:
    """A cluster with a bush in it (ROUGH_SPLIT_SHARE of its points or more where the surface
    is rough: ``sampling.rough_points``), as the clusters its smooth points make: a person
    walking past a hedge, a car parked against a bush. Others as they are. Each with its
    ``beam_runs`` where they were made (None: not yet)."""
    if len(members) > FIT_MAX_POINTS or float(heights_m[members].max()) < min(config.min_top_m,
                                                                             config.person_min_top_m):
        return [(members, None)]  # a building's front; or lower than anything proposed
    cluster = points_xyz[members]
    reach = np.hypot(config.max_length_m, config.max_width_m) + POLE_REACH_M
    if np.hypot(*np.ptp(cluster[:, :2], axis=0)) > reach and _diameter_at_least(cluster) > reach:
        return [(members, None)]  # a row of trees: no one object
    runs = beam_runs(cluster, view.sensor)
    # a voxel is rough where half its runs are: with few rough runs, few rough voxels
    if runs is None or np.mean(runs.second > config.max_roughness_m) < 0.5 * ROUGH_SPLIT_SHARE:
        return [(members, runs)]
    rough = rough_points(cluster, config.max_roughness_m, view.sensor, runs=runs)
    smooth = members[~rough]
    if rough.mean() < ROUGH_SPLIT_SHARE or len(smooth) < config.min_points:
        return [(members, runs)]
    parts = [smooth[c] for c in euclidean_clusters(points_xyz[smooth], eps_m=config.cluster_eps_m,
                                                   min_points=config.min_points, voxel_m=config.cluster_voxel_m)]
    # the bush's own smooth-looking points make parts too: a part is the bush's where most of
    # the cluster's points over its footprint are rough
    return [(part, None) for part in parts if rough[_over(cluster, points_xyz[part])].mean() < ROUGH_SPLIT_SHARE]


def _over(points_xyz: np.ndarray, part_xyz: np.ndarray, margin_m: float = 0.1) -> np.ndarray:
    """Which of ``points_xyz`` lie within the part's footprint (its axis-aligned extent, plus ``margin_m``)."""
    low, high = part_xyz[:, :2].min(axis=0) - margin_m, part_xyz[:, :2].max(axis=0) + margin_m
    return np.all((points_xyz[:, :2] >= low) & (points_xyz[:, :2] <= high), axis=1)


STACK_LOW_TOP_M = 1.0       # the lower part's top above the ground, at most
STACK_HIGH_BOTTOM_M = 0.4   # the upper part's bottom, at least
STACK_GAP_M = (0.0, 1.5)    # from the lower part's far end to the upper part's near end, along the line of sight
STACK_OVERLAP = 0.6         # of the narrower part's angular span, shared with the other
# a taller low part (up to STEP_LOW_TOP_M) joins the part above and behind it only as a
# vehicle's stepped back (a van's or a pickup's lower body, its cab set back): the upper part's
# top STEP_RISE_M above ground (at least [0] higher, at most [1]), its bottom no more than
# STEP_CONTINUES_M over the low part's top, as wide across the line of sight (STEP_WIDTH_SHARE)
STEP_LOW_TOP_M = 2.0
STEP_RISE_M = (0.2, 2.3)
STEP_CONTINUES_M = 0.3
STEP_WIDTH_SHARE = 0.7


def _stacked_joined(clusters: list[np.ndarray], points_xyz: np.ndarray, heights_m: np.ndarray,
                    sensor_xy) -> list[np.ndarray]:
    """The clusters (point indices), each low one joined with the one stacked above and
    behind it along the line of sight, over the same angular span."""
    shape = [_sight_extent(points_xyz[c], heights_m[c], sensor_xy) for c in clusters]
    joined: dict[int, int] = {}
    for low, (low_az, low_span, _, low_far, _, low_top) in enumerate(shape):
        if low_top > STEP_LOW_TOP_M or low in joined.values():  # (each cluster in one join at most)
            continue
        for high, (high_az, high_span, high_near, _, high_bottom, high_top) in enumerate(shape):
            if high == low or high in joined or high in joined.values() or high_bottom < STACK_HIGH_BOTTOM_M:
                continue
            if low_top > STACK_LOW_TOP_M and not (
                    high_top - low_top >= STEP_RISE_M[0] and high_top <= STEP_RISE_M[1]
                    and high_bottom <= low_top + STEP_CONTINUES_M and high_span >= STEP_WIDTH_SHARE * low_span):
                continue
            gap = high_near - low_far
            apart = wrap_angle(high_az - low_az)  # across the azimuth seam too
            shared = min(low_span, apart + high_span) - max(-low_span, apart - high_span)
            if STACK_GAP_M[0] <= gap <= STACK_GAP_M[1] and shared >= STACK_OVERLAP * 2 * min(low_span, high_span):
                joined[low] = high
                break
    parts = set(joined) | set(joined.values())
    return [c for k, c in enumerate(clusters) if k not in parts] + [
        np.concatenate([clusters[low], clusters[high]]) for low, high in joined.items()]


def _sight_extent(cluster_xyz: np.ndarray, heights_m: np.ndarray, sensor_xy) -> tuple[float, ...]:
    """(azimuth of its middle, half its angular span (rad), its near and far range (m) along
    the line of sight, its bottom (2 %) and top above the ground (m))."""
    offset = cluster_xyz[:, :2] - np.asarray(sensor_xy, dtype=float)
    middle = float(np.arctan2(*offset.mean(axis=0)[::-1]))
    azimuth = wrap_angle(np.arctan2(offset[:, 1], offset[:, 0]) - middle)
    ranges = np.hypot(offset[:, 0], offset[:, 1])
    low, high = float(azimuth.min()), float(azimuth.max())
    return (middle + 0.5 * (low + high), 0.5 * (high - low), percentile(ranges, 5),
            percentile(ranges, 95), percentile(heights_m, 2), float(heights_m.max()))


def _stands(cluster_xyz: np.ndarray, heights_m: np.ndarray, under_xyz: np.ndarray, view: ScanView,
            max_bottom_m: float, min_top_m: float, max_top_m: float, hidden_bottom: bool = False) -> bool:
    """Whether a cluster (its points' heights above the ground) stands on the ground, its top
    between ``min_top_m`` and ``max_top_m``: its lowest 2 % within ``max_bottom_m`` of it (tree
    crowns and awnings float), or (``hidden_bottom``) no higher than ``min_top_m`` where
    something nearer hides what lies below them (a person's torso behind a parked car).

    On the 9 synthetic scenes the hidden bottoms took the whole scan's operations per object
    6.198 -> 5.978 for people; for vehicles too, to 6.270: a car's roof over the car in front
    is boxed from its rear window on, 1.2 m short of its hidden rear (BEV IoU under 0.5: a
    false box and a miss)."""
    if not min_top_m <= float(heights_m.max()) <= max_top_m:
        return False
    bottom = percentile(heights_m, 2)
    if bottom <= max_bottom_m:
        return True
    if not hidden_bottom or bottom > min_top_m:
        return False
    start, end = _near_face(cluster_xyz, view.sensor_xy)
    ground_z = median(under_xyz[:, 2])
    return view.hidden_below(start, end, ground_z, ground_z + bottom)


def _near_face(cluster_xyz: np.ndarray, sensor_xy) -> tuple[np.ndarray, np.ndarray]:
    """The ends (BEV) of a cluster's near side: across the line of sight to its middle, at
    the range of its nearest points."""
    offset = cluster_xyz[:, :2] - np.asarray(sensor_xy, dtype=float)
    ray, lateral = sight_axes(offset.mean(axis=0))
    near = percentile(offset @ ray, 5)
    across = offset @ lateral
    base = np.asarray(sensor_xy, dtype=float) + near * ray
    return base + across.min() * lateral, base + across.max() * lateral


def _within(cluster_xyz: np.ndarray, view: ScanView, range_m: float) -> bool:
    return float(np.hypot(*(cluster_xyz[:, :2].mean(axis=0) - np.asarray(view.sensor_xy)))) <= range_m


def _person(cluster_xyz: np.ndarray, heights_m: np.ndarray, under_xyz: np.ndarray, view: ScanView,
            config: LidarProposalConfig, oneclick: OneClickConfig) -> tuple[Box3D, str, list[float]] | None:
    """(box, class, visible length and width) of a cluster shaped like a pedestrian or a
    cyclist, else None: whether it is one, only its motion tells (``extra.moving_only``)."""
    if not _stands(cluster_xyz, heights_m, under_xyz, view, config.person_max_bottom_m, config.person_min_top_m,
                   config.person_max_top_m, config.person_hidden_bottom):
        return None
    if np.hypot(*np.ptp(cluster_xyz[:, :2], axis=0)) > np.hypot(config.person_max_length_m, config.person_max_width_m):
        return None
    body, ground_z = footprint(cluster_xyz, under_xyz, oneclick)
    box, cls = fit_box(body, ground_z, oneclick.boxfit, view=view)
    if cls not in PERSON_CLASSES:
        return None
    length, width = np.ptp(box.to_local(body)[:, :2], axis=0)  # along and across its heading
    if length > config.person_max_length_m or width > config.person_max_width_m:
        return None
    return box, cls, _visible_lw(length, width)


def _vehicle(cluster_xyz: np.ndarray, heights_m: np.ndarray, under_xyz: np.ndarray, view: ScanView,
             config: LidarProposalConfig, oneclick: OneClickConfig,
             runs: BeamRuns | None = None) -> tuple[Box3D, str, list[float]] | None:
    """(box, class, visible length and width) of a cluster that looks like a vehicle, else
    None (``runs``: the cluster's ``beam_runs``, when made)."""
    whole_xyz = cluster_xyz
    if float(heights_m.max()) > config.max_top_m and \
            _diameter_at_least(cluster_xyz) <= np.hypot(config.max_length_m, config.max_width_m) + POLE_REACH_M:
        # a post or a sign beside a car is no part of it: it would make the car a van's height or more
        kept = without_poles(cluster_xyz)
        cluster_xyz, heights_m, under_xyz = cluster_xyz[kept], heights_m[kept], under_xyz[kept]
    tall = config.trucks and _stands(cluster_xyz, heights_m, under_xyz, view, config.max_bottom_m,
                                     config.max_top_m, config.truck_max_top_m)
    if not tall and not _stands(cluster_xyz, heights_m, under_xyz, view, config.max_bottom_m, config.min_top_m,
                                config.max_top_m):
        return None
    # no heading makes a footprint longer than its axis-aligned extent's diagonal: most
    # clusters (poles, people, bins) are told from a vehicle before any fit
    shortest = min(config.min_length_m, config.end_on_min_face_m) if config.end_on else config.min_length_m
    if np.hypot(*np.ptp(cluster_xyz[:, :2], axis=0)) < shortest:
        return None
    if tall and _diameter_at_least(cluster_xyz) > np.hypot(config.truck_max_length_m, config.truck_max_width_m) + 1.0:
        return None  # a building's front (most tall clusters), before any fit
    roughness = range_roughness_m(whole_xyz, view.sensor, runs=runs) if runs is not None else \
        range_roughness_m(_some_beams(whole_xyz, view, FIT_MAX_POINTS), view.sensor)
    if roughness is not None and roughness > config.max_roughness_m:
        return None  # a bush, a hedge or a tree: no vehicle's body returns from depths apart
    if len(cluster_xyz) > FIT_MAX_POINTS:
        # a vehicle beside the sensor returns up to 30k points (kitti_raw's tanker: 30-80 ms a
        # fit): one a voxel shapes the same box
        kept = np.sort(voxel_representatives(cluster_xyz, FIT_VOXEL_M)[0])
        cluster_xyz, under_xyz = cluster_xyz[kept], under_xyz[kept]
    body, ground_z = footprint(cluster_xyz, under_xyz, oneclick)
    body = body[without_poles(body)]  # a post the car stands by
    headings = Headings()  # its three fits search the same points: once
    visible = visible_box(body, ground_z, oneclick.boxfit, headings)
    length, width = visible.size[:2]
    if tall or config.trucks and length > config.max_length_m and view.top_cut(body):
        # taller than a van, or longer than one where the highest beam hides how tall (a
        # truck passing close by shows its lowest 2 m)
        return _truck(body, ground_z, visible, view, config, oneclick, headings)
    end_on = not (config.min_length_m <= length <= config.max_length_m
                  and config.min_width_m <= width <= config.max_width_m)
    if end_on and not _end_on(visible, view, config):
        return None
    # seen end-on, the face is the vehicle's width across the line of sight: its length lies
    # along it, however the face compares with the class's width
    across_view_m = length if end_on else None
    box, cls = fit_box(body, ground_z, oneclick.boxfit, view=view, across_view_m=across_view_m, headings=headings)
    # within a van's height and length only its width (2.3-2.6 m) says truck; end-on, a face
    # wider than a car's is a van's, however low the points on it reach (its cabin's rear,
    # set back, may be another cluster)
    if cls == "Truck" or end_on and cls == "Car" and length > TYPICAL_SIZE["Car"][1] + 2 * SIZE_STD["Car"][1]:
        box, cls = fit_box(body, ground_z, oneclick.boxfit, view=view, cls="Van", across_view_m=across_view_m,
                           headings=headings)
    if cls not in PROPOSED_CLASSES:
        return None
    return box, cls, _visible_lw(length, width)


def _some_beams(cluster_xyz: np.ndarray, view: ScanView, max_points: int) -> np.ndarray:
    """The cluster's points on every k-th beam, about ``max_points`` of them. A beam's points
    stay together, as its roughness needs them; the roughness of kitti_raw's 30k-point tanker
    then takes 0.4 ms."""
    if len(cluster_xyz) <= max_points:
        return cluster_xyz
    band = beam_bands(cluster_xyz[:, :3] - view.sensor)
    return cluster_xyz[band % int(np.ceil(len(cluster_xyz) / max_points)) == 0]


def _visible_lw(length_m: float, width_m: float) -> list[float]:
    """A proposal's ``extra.visible_lw``: what the LiDAR saw of it along and across, mm-rounded."""
    return [round(float(length_m), 3), round(float(width_m), 3)]


FIT_MAX_POINTS = 3000
POLE_REACH_M = 1.0  # how far beyond a vehicle's diagonal a post beside it may stand
FIT_VOXEL_M = 0.1


def _diameter_at_least(points_xyz: np.ndarray) -> float:
    """A lower bound of the points' BEV diameter (m): their longest extent along 4 directions."""
    directions = np.deg2rad([0.0, 45.0, 90.0, 135.0])
    extents = np.ptp(points_xyz[:, :2] @ np.stack([np.cos(directions), np.sin(directions)]), axis=0)
    return float(extents.max())


def _truck(body_xyz: np.ndarray, ground_z: float, visible: Box3D, view: ScanView, config: LidarProposalConfig,
           oneclick: OneClickConfig, headings: Headings) -> tuple[Box3D, str, list[float]] | None:
    """(box, "Truck", visible length and width) of a cluster taller than a van that shows a
    truck's L or, end-on, its rear or front face; else None."""
    length, width = visible.size[:2]
    side = (config.truck_min_length_m <= length <= config.truck_max_length_m
            and config.truck_min_width_m <= width <= config.truck_max_width_m)
    if not side and not _end_on(visible, view, config, (config.truck_min_face_m, config.truck_max_face_m)):
        return None
    box, _ = fit_box(body_xyz, ground_z, oneclick.boxfit, view=view, cls="Truck",
                     across_view_m=None if side else length, headings=headings)
    return box, "Truck", _visible_lw(length, width)


def _end_on(visible: Box3D, view: ScanView, config: LidarProposalConfig,
            face_m: tuple[float, float] | None = None) -> bool:
    """Whether a visible box is a vehicle's rear or front face seen end-on: as long as a car
    (``face_m``: (shortest, longest), m) is wide, shallow, and across the line of sight."""
    length, width = visible.size[:2]
    shortest, longest = face_m or (config.end_on_min_face_m, config.end_on_max_face_m)
    if not (config.end_on and shortest <= length <= longest and width < config.min_width_m):
        return False
    ray, _ = sight_axes(np.asarray(visible.center[:2]) - np.asarray(view.sensor_xy))
    face = np.array([np.cos(visible.yaw), np.sin(visible.yaw)])
    return abs(float(face @ ray)) <= np.cos(np.deg2rad(config.end_on_min_angle_deg))


def beside(image_boxes: list[LabelRecord], lidar_boxes: list[LabelRecord], iou: float) -> list[LabelRecord]:
    """The image model's proposals, then the LiDAR's that overlap none of them by more than
    ``iou`` (BEV): where both box one object, the image's class evidence decides."""
    return image_boxes + [b for b in lidar_boxes if all(bev_iou(b.box, a.box) <= iou for a in image_boxes)]
