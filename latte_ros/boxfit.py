"""Box estimation from a cluster: search-based L-shape fitting (Zhang et al. 2017) or PCA,
then a full 3D box (bottom from the local ground, top from the cluster).

The heading sweep covers [0, pi/2) at ``heading_resolution_deg``; for each heading the
points are projected on the two edge directions and scored by the chosen criterion
(``area``, ``closeness`` or ``variance``). Length runs along the longer side. Seen from one
side a car shows only part of its extent, so ``complete_extent`` grows a too-small box
away from the sensor to the class's typical size (the hidden side is never seen).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from latte_ros.geometry import Box3D, sight_axes, wrap_angle
from latte_ros.occlusion import ScanView, Sight
from latte_ros.quantiles import median
from latte_ros.sampling import azimuth_step_rad, outline, silhouette_edges, top_edge_z

# Typical (length, width, height) in metres (KITTI means) for completion and classing.
TYPICAL_SIZE: dict[str, tuple[float, float, float]] = {
    "Car": (3.9, 1.6, 1.53), "Van": (5.1, 1.9, 2.2), "Truck": (10.0, 2.6, 3.3),
    "Pedestrian": (0.8, 0.6, 1.75), "Cyclist": (1.76, 0.6, 1.74),
}
# Spread of each class's (length, width, height), m: how far a visible extent may exceed the
# typical size (a partial view is smaller, never larger), how far a height may stray, and how
# much shorter than typical a face seen to end may be (more is a part of something hidden).
SIZE_STD = {"Car": (0.5, 0.2, 0.2), "Van": (0.7, 0.25, 0.25), "Truck": (3.0, 0.35, 0.5),
            "Pedestrian": (0.3, 0.2, 0.2), "Cyclist": (0.3, 0.2, 0.2), "Tram": (5.0, 0.4, 0.5)}
SEEN_END_MAX_STD = 2.0
# a face ends where the sensor saw through the stretch right past its last point, however
# little is missing (a narrow car's 0.15 m short of the typical width); whatever stands in
# front of the continuation farther on (a pole 2 m along) does not make it go on
END_PROBE_M = 1.0
RIGID_CLASSES = ("Car", "Van", "Truck")
MIN_OUTLINE_POINTS = 5  # fewer facing points do not shape an L
PERSON_CLASSES = ("Pedestrian", "Cyclist")
# a re-fitted pedestrian's points lie within this of their middle (m): half a stride and an
# arm (9 synthetic scenes: 0.45 m 3.317 ops/object, 0.6 m 3.347)
PERSON_RADIUS_M = 0.45
# a person-class's growth beyond its points along the ray, over the even split (0: even,
# 0.5: all of it beyond); measured on the synthetic one-click set: cyclists 0.816 -> 0.847
# mean BEV IoU at 0.5, pedestrians best at 0 (0.653; 0.517 at 0.5)
FAR_SHARE_ALONG_RAY = {"Cyclist": 0.5}
# a vehicle's rear or front seen face-on is at most this much wider than its box (m): mirrors
FACE_WIDTH_MARGIN_M = 0.4
RIGID_MIN_HEIGHT_SHARE = 0.9  # of the typical height: the lowest a rigid class's box is made
# An object at least this tall (m) whose top is above the highest beam is not a car. KITTI
# tracking's labels (0000-0010): car heights 1.52 +- 0.13 m, van 2.15 +- 0.32, cars 8x as
# many; the chance that a car is taller than 1.7 m (8 %), times the 8, is below a van's (92 %)
TOP_CUT_NOT_CAR_M = 1.7


@dataclass(frozen=True)
class BoxFitConfig:
    method: str = "lshape"            # "lshape" or "pca"
    criterion: str = "closeness"      # "area", "closeness" or "variance"
    heading_resolution_deg: float = 1.0
    closeness_min_distance_m: float = 0.01
    max_search_points: int = 1500     # above this the heading search runs on one point per cell
    search_cell_m: float = 0.05
    prior_yaw_window_deg: float = 15.0  # a re-fit with a prior heading may turn this far from it
    min_size_m: tuple[float, float, float] = (0.2, 0.2, 0.2)
    complete_extent: bool = True
    # A vehicle seen face-on (within ``face_on_max_deg`` of straight at its rear or front) gets
    # the heading that makes its outline (one point per ``outline_bin_m`` across the line of
    # sight) symmetric, where that turns it at most ``face_on_max_turn_deg`` (see ``vehicle_heading``)
    face_on_symmetry: bool = True
    face_on_max_deg: float = 15.0
    face_on_max_turn_deg: float = 20.0
    outline_bin_m: float = 0.1
    face_on_depth_m: float = 0.3      # outline points deeper behind the face's middle are its sides
    face_on_residual_m: float = 0.05  # points farther off the face's parabola are a side's past a corner
    # classes whose L-shape search runs on their outline (the points facing the sensor, one per
    # ``outline_bin_m``): see ``class_heading``
    outline_heading_classes: tuple[str, ...] = ("Truck",)


@dataclass
class Headings:
    """The headings (rad) the fits of one cluster found, for another fit of the same points
    with the same heading settings (a proposal's visible box, then its box): the searches
    are most of a fit's time. ``found``: ("lshape",) -> the L-shape search's, (class,
    sensor x, sensor y) -> ``class_heading``'s."""

    found: dict[tuple, float] = field(default_factory=dict)


def _searched(headings: Headings | None, key: tuple, search: Callable[[], float]) -> float:
    """``search()``, or what it gave an earlier fit that shares ``headings``."""
    if headings is None:
        return search()
    if key not in headings.found:
        headings.found[key] = search()
    return headings.found[key]


def _criterion_scores(c1: np.ndarray, c2: np.ndarray, criterion: str, d0: float) -> np.ndarray:
    """Scores (higher is better) per heading; c1, c2 are (headings, points) projections."""
    min1, max1 = c1.min(axis=1, keepdims=True), c1.max(axis=1, keepdims=True)
    min2, max2 = c2.min(axis=1, keepdims=True), c2.max(axis=1, keepdims=True)
    if criterion == "area":
        return -((max1 - min1) * (max2 - min2)).ravel()
    d1 = np.minimum(max1 - c1, c1 - min1)
    d2 = np.minimum(max2 - c2, c2 - min2)
    if criterion == "closeness":
        return (1.0 / np.maximum(np.minimum(d1, d2), d0)).sum(axis=1)
    if criterion == "variance":
        on_first = d1 < d2
        count1, count2 = on_first.sum(axis=1), (~on_first).sum(axis=1)
        e1 = np.where(on_first, d1, 0.0)
        e2 = np.where(~on_first, d2, 0.0)
        var1 = (e1 ** 2).sum(1) / np.maximum(count1, 1) - (e1.sum(1) / np.maximum(count1, 1)) ** 2
        var2 = (e2 ** 2).sum(1) / np.maximum(count2, 1) - (e2.sum(1) / np.maximum(count2, 1)) ** 2
        return -(var1 + var2)
    raise ValueError(f"unknown L-shape criterion {criterion!r} (area, closeness, variance)")


def lshape_heading(points_xy: np.ndarray, config: BoxFitConfig = BoxFitConfig()) -> float:
    """Best rectangle heading in [0, pi/2)."""
    thetas = np.deg2rad(np.arange(0.0, 90.0, config.heading_resolution_deg))
    e1 = np.stack([np.cos(thetas), np.sin(thetas)], axis=1)
    e2 = np.stack([-np.sin(thetas), np.cos(thetas)], axis=1)
    if len(points_xy) > config.max_search_points:
        # a dense cluster: one point per BEV cell keeps the outline, and the search cost bounded
        cells = np.floor(points_xy / config.search_cell_m).astype(np.int64)
        _, keep = np.unique(cells[:, 0] * 1_000_003 + cells[:, 1], return_index=True)
        points_xy = points_xy[keep]
    centred = points_xy - points_xy.mean(axis=0)
    scores = _criterion_scores(e1 @ centred.T, e2 @ centred.T, config.criterion, config.closeness_min_distance_m)
    return float(thetas[int(np.argmax(scores))])


def vehicle_heading(points_xy: np.ndarray, width_m: float, sensor_xy=(0.0, 0.0),
                    config: BoxFitConfig = BoxFitConfig(), closest: float | None = None) -> float:
    """Best rectangle heading in [0, pi/2) for a vehicle at most ``width_m`` wide.
    ``closest``: ``lshape_heading`` of the points, where it is known.

    Seen face-on, a car shows its rear (or front) alone, and that face is curved: a bumper
    is an arc, its corners round off into the sides. The L-shape search then lays an edge
    along one end of the arc (kitti_raw: the car 9 m ahead 8-14 degrees off). The face is
    mirror-symmetric about the car's axis: across it the outline is a parabola with no
    slope (``_symmetric_heading``; 0-2 degrees off there). That heading is kept where it
    sees the car within ``face_on_max_deg`` of face-on and turns the search's at most
    ``face_on_max_turn_deg``: seen obliquely the outline is an L, which the search fits. A
    face wider than ``width_m`` is a side, and a side is not symmetric (a truck's cab, a
    tanker's frame and wheels at one end)."""
    closest = lshape_heading(points_xy, config) if closest is None else closest
    if not config.face_on_symmetry:
        return closest
    facing = outline(points_xy, sensor_xy, config.outline_bin_m)
    if len(facing) < MIN_OUTLINE_POINTS:
        return closest
    ray, _ = sight_axes(facing.mean(axis=0) - np.asarray(sensor_xy, dtype=float))
    theta: float | None = closest
    for _ in range(3):  # the slope at one heading is nearly the turn to the next
        theta = _symmetric_heading(facing, ray, theta, width_m, config)
        if theta is None:
            return closest
    turn = wrap_angle(4.0 * (theta - closest)) / 4.0  # headings repeat every pi/2
    face_on = _off_face_on(_depth_axis(theta, ray), ray) <= np.deg2rad(config.face_on_max_deg)
    return theta if face_on and abs(turn) <= np.deg2rad(config.face_on_max_turn_deg) else closest


def _depth_axis(theta: float, ray: np.ndarray) -> np.ndarray:
    """The box axis (heading ``theta`` or across it) nearer the line of sight ``ray``, away from the sensor."""
    axes = np.array([[np.cos(theta), np.sin(theta)], [-np.sin(theta), np.cos(theta)]])
    depth = axes[int(np.argmax(np.abs(axes @ ray)))]
    return depth if depth @ ray >= 0 else -depth


def _off_face_on(depth: np.ndarray, ray: np.ndarray) -> float:
    """Angle (rad) between a face's normal ``depth`` and the line of sight ``ray`` (unit vectors)."""
    return float(np.arccos(np.clip(depth @ ray, -1.0, 1.0)))


def _symmetric_heading(facing: np.ndarray, ray: np.ndarray, theta: float, width_m: float,
                       config: BoxFitConfig) -> float | None:
    """The heading that takes the slope out of a parabola fitted to the face across the line
    of sight, starting from ``theta``; None where that sees the car more than
    ``face_on_max_deg`` off face-on, or a face wider than ``width_m``, or too little. Outline points
    deeper than ``face_on_depth_m`` behind the face's middle are the sides seen past it; a
    side's first points past a sharp corner stand off the parabola by more than
    ``face_on_residual_m`` and the fit is made again without them; where they are half the
    face, it is no curve."""
    depth = _depth_axis(theta, ray)
    if _off_face_on(depth, ray) > np.deg2rad(config.face_on_max_deg):
        return None
    across = np.array([-depth[1], depth[0]])
    centred = facing - facing.mean(axis=0)
    a, b = centred @ across, centred @ depth
    face = np.abs(b - median(b)) < config.face_on_depth_m
    if face.sum() < 5 or not 1e-6 < np.ptp(a[face]) <= width_m:
        return None
    a, b = a[face], b[face]
    parabola = np.polyfit(a, b, 2)
    kept = np.abs(b - np.polyval(parabola, a)) < config.face_on_residual_m
    if kept.sum() < max(5, 0.5 * len(a)):
        return None  # no clean curve: the outline of foliage, or of points scattered through a volume
    if not kept.all():
        parabola = np.polyfit(a[kept], b[kept], 2)
    turned = across + parabola[1] * depth
    return float(np.arctan2(turned[1], turned[0]) % (np.pi / 2))


def class_heading(points_xy: np.ndarray, cls: str, sensor_xy=(0.0, 0.0), config: BoxFitConfig = BoxFitConfig(),
                  closest: float | None = None, width_m: float | None = None) -> float:
    """Best rectangle heading in [0, pi/2) for an object of class ``cls``; ``closest``: the
    L-shape search's, where it is known; ``width_m``: a vehicle's width, if not the class's.

    A vehicle's comes from its outline (``vehicle_heading``). A cyclist's points are a
    bicycle (1.8 m long, a frame and wheels a hand wide) under a rider: their principal axis
    is its heading, where the L-shape search lays an edge along the rider's shoulders
    (synthetic one-click cyclists 0.844/0.722 -> 0.865/0.825 mean BEV IoU, seeds 7/13). A
    pedestrian's points are widest across the shoulders, not along the stride, and the
    L-shape search fits them better (0.662 -> 0.557 on their principal axis). A truck's points
    fill its footprint (a tanker's belly, pipes and frame, a load, a trailer's underside seen
    from beside it), where the L-shape criteria look for a contour: on its outline the search
    finds a tanker's heading beside the sensor on kitti_raw (41 degrees off on all its points).
    A car's roof and hood show the search its faces better than the outline does (9 synthetic
    scenes: 3.243 -> 3.359 operations per object in view with every vehicle's on the outline)."""
    if cls in RIGID_CLASSES:
        width = TYPICAL_SIZE[cls][1] if width_m is None else width_m
        if cls in config.outline_heading_classes:
            facing = outline(points_xy, sensor_xy, config.outline_bin_m)
            closest = lshape_heading(facing, config) if len(facing) >= MIN_OUTLINE_POINTS else closest
        return vehicle_heading(points_xy, width + FACE_WIDTH_MARGIN_M, sensor_xy, config, closest)
    if cls == "Cyclist":
        return pca_heading(points_xy)
    return lshape_heading(points_xy, config) if closest is None else closest


def pca_heading(points_xy: np.ndarray) -> float:
    centred = points_xy - points_xy.mean(axis=0)
    _, vectors = np.linalg.eigh(centred.T @ centred)
    major = vectors[:, -1]
    return float(np.arctan2(major[1], major[0]) % (np.pi / 2))


def _rectangle(points_xy: np.ndarray, theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(axes 2x2 as rows, mins, maxs) of the rectangle with edges along theta, theta+pi/2."""
    axes = np.array([[np.cos(theta), np.sin(theta)], [-np.sin(theta), np.cos(theta)]])
    projected = points_xy @ axes.T
    return axes, projected.min(axis=0), projected.max(axis=0)


def _sampling_corrected(points_xyz: np.ndarray, axes: np.ndarray, mins: np.ndarray, maxs: np.ndarray,
                        sensor_xyz) -> tuple[np.ndarray, np.ndarray]:
    """[mins, maxs] holding the object's silhouette edges: half an azimuth step past the
    points at its extreme bearings, where the rays between the last that hit and the next
    that missed crossed it (``sampling``)."""
    step = azimuth_step_rad(points_xyz, sensor_xyz)
    if step is None:
        return mins, maxs
    edges = silhouette_edges(points_xyz[:, :2], np.asarray(sensor_xyz, dtype=float)[:2], step) @ axes.T
    return np.minimum(mins, edges.min(axis=0)), np.maximum(maxs, edges.max(axis=0))


def _upper_share(points_xyz: np.ndarray, axes: np.ndarray, mins: np.ndarray, maxs: np.ndarray,
                 z_bottom: float, z_top: float) -> float:
    """Extent of the upper third of the points over the full extent, along the longer side."""
    longer = int(np.argmax(maxs - mins))
    full = float(maxs[longer] - mins[longer])
    upper = points_xyz[points_xyz[:, 2] >= z_top - (z_top - z_bottom) / 3.0]
    if full <= 0 or len(upper) < 2:
        return 0.0
    along = upper[:, :2] @ axes[longer]
    return float(np.ptp(along)) / full


def _complete(axes, mins, maxs, cls: str, sensor_xy, view: ScanView | None = None,
              z_span: tuple[float, float] = (-np.inf, np.inf), across_view_m: float | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """Grow each extent to the class's typical one on the side the sensor cannot see.

    A rigid body shows its near faces, so all that is missing lies beyond them; with the
    scan's ``view``, a face the sensor looks along and saw end in free space is not grown
    (a van is not made a truck's length), and ``z_span`` bounds what could hide it. A
    pedestrian's box holds the swing of arms and legs around the points, so it grows evenly.
    A bicycle is seen on its near side: along the ray most of what is missing lies beyond
    (``FAR_SHARE_ALONG_RAY``), across it the growth is even. ``across_view_m``: how wide the
    whole object looks across the line of sight (an image detection's width at its range)."""
    target_lw = TYPICAL_SIZE[cls][:2]
    rigid = cls in RIGID_CLASSES
    mins, maxs = mins.copy(), maxs.copy()
    sensor = axes @ np.asarray(sensor_xy)
    extent = maxs - mins
    order = np.argsort(-extent)  # longer axis gets the length target
    if rigid and extent[order[0]] <= 1.25 * target_lw[1]:
        order = _length_axis_first(axes, mins, maxs, order, cls, sensor, view, z_span, across_view_m)
    ray = 0.5 * (mins + maxs) - sensor
    along_ray = np.abs(ray) / max(float(np.linalg.norm(ray)), 1e-9)
    for axis, target, spread in zip(order, target_lw, SIZE_STD[cls][:2]):
        far_share = 1.0 if rigid else 0.5 + FAR_SHARE_ALONG_RAY.get(cls, 0.0) * float(along_ray[axis])
        low, high = _grow_extent(mins[axis], maxs[axis], target, sensor[axis], far_share)
        # a face seen to end far short of the class's size is a part of it showing past
        # something the sight lines missed; the class's size is the better guess then
        plausible = maxs[axis] - mins[axis] >= target - SEEN_END_MAX_STD * spread
        if rigid and view is not None and _ends_in_sight(axes, mins, maxs, axis, (low, high), sensor, view, z_span):
            # seen to end on its far side: what is missing is on the near side, if something
            # in front hides the face's end there (a car's rear behind the truck beside it)
            near = _grow_extent(mins[axis], maxs[axis], target, sensor[axis], 0.0)
            if _hidden_past_end(axes, mins, maxs, axis, near, sensor, view, z_span):
                low, high = near
            elif plausible:
                continue
        mins[axis], maxs[axis] = low, high
    return mins, maxs


def _length_axis_first(axes, mins, maxs, order, cls: str, sensor, view: ScanView | None,
                       z_span: tuple[float, float], across_view_m: float | None = None) -> np.ndarray:
    """The axes (length first) of a rigid cluster with no side longer than a width: the side
    nearer the typical width is the width (the rear or front), the other a glimpse of the
    length. Both sides near a width (a car's rear face and its roof seen from behind) make
    that a coin toss, and so does a glimpse of a car through a gap, whose sides say nothing.
    The image settles it when it saw how wide the object looks (``across_view_m``): a car
    seen from behind looks a width wide, side on a length. The scan settles it when it saw
    free space where one choice's length would go on and not where the other's would."""
    width = TYPICAL_SIZE[cls][1]
    extent = maxs - mins
    nearer = order[::-1] if abs(extent[order[0]] - width) < abs(extent[order[1]] - width) else order
    if across_view_m is not None and across_view_m > 0:
        nearer = min((order, order[::-1]), key=lambda candidate: abs(np.log(
            _across_ray(mins, maxs, candidate, cls, sensor) / across_view_m)))
    if view is None:
        return nearer

    def length_seen_to_end(candidate: np.ndarray) -> bool:
        axis = candidate[0]
        grown = _grow_extent(mins[axis], maxs[axis], TYPICAL_SIZE[cls][0], sensor[axis], 1.0)
        return _ends_in_sight(axes, mins, maxs, axis, grown, sensor, view, z_span)

    other = nearer[::-1]
    return other if length_seen_to_end(nearer) and not length_seen_to_end(other) else nearer


def _across_ray(mins, maxs, order, cls: str, sensor) -> float:
    """How wide (m) a box of the class's typical length along ``order[0]`` and width along
    ``order[1]`` (box axes), centred on this one, looks across the line of sight."""
    _, across = sight_axes(0.5 * (mins + maxs) - sensor)
    size = np.empty(2)
    size[order[0]], size[order[1]] = TYPICAL_SIZE[cls][:2]
    return float(np.abs(across) @ size)


def _ends_in_sight(axes, mins, maxs, axis: int, grown: tuple[float, float], sensor, view: ScanView,
                   z_span: tuple[float, float]) -> bool:
    """Whether the sensor saw free space where a rigid box's face would go on when grown
    along ``axis`` to ``grown``."""
    segment = _past_end(mins, maxs, axis, grown, sensor)
    return segment is not None and view.sight(*(segment @ axes), *z_span) is Sight.FREE


def _hidden_past_end(axes, mins, maxs, axis: int, grown: tuple[float, float], sensor, view: ScanView,
                     z_span: tuple[float, float]) -> bool:
    """Whether something in front of the face hides where it would go on when grown so."""
    segment = _past_end(mins, maxs, axis, grown, sensor)
    return segment is not None and view.hidden_in_front(*(segment @ axes), *z_span)


def _past_end(mins, maxs, axis: int, grown: tuple[float, float], sensor) -> np.ndarray | None:
    """The first ``END_PROBE_M`` (2 x 2, box axes) past the end of a rigid box's near face, on
    the side ``grown`` (the box grown along ``axis``) extends it to; None where that cannot
    be seen: only a face the sensor looks along (outside the box's slab across the other
    axis) shows it, and growth straight away from the sensor is hidden."""
    other = 1 - axis
    if mins[other] <= sensor[other] <= maxs[other]:
        return None
    near = mins[other] if sensor[other] < mins[other] else maxs[other]
    if grown[1] > maxs[axis]:
        along = (maxs[axis], maxs[axis] + END_PROBE_M)
    elif grown[0] < mins[axis]:
        along = (mins[axis], mins[axis] - END_PROBE_M)
    else:
        return None
    ends = np.zeros((2, 2))
    ends[:, axis], ends[:, other] = along, near
    return ends  # local (u, v); @ axes gives the sensor-frame xy of its two ends


def _grow_extent(low: float, high: float, target: float, sensor: float, far_share: float) -> tuple[float, float]:
    """[low, high] grown to ``target``, ``far_share`` of the growth on the side away from the sensor."""
    missing = target - (high - low)
    if missing <= 0:
        return low, high
    far, near = far_share * missing, (1.0 - far_share) * missing
    return (low - near, high + far) if sensor < 0.5 * (low + high) else (low - far, high + near)


def fit_box_to_prior(points_xyz: np.ndarray, prior: Box3D, ground_z: float | None = None,
                     config: BoxFitConfig = BoxFitConfig(), cls: str = "Car", sensor_xy=(0.0, 0.0)) -> Box3D:
    """An object's box from a prior of known size (a tracked car's prediction).

    The heading is re-searched within ``prior_yaw_window_deg`` of the prior's; the box then
    moves only as far as it must to hold the points, so a partial or occluded view (only a
    cabin seen behind another car) keeps a good prediction instead of dragging it onto the
    visible face. The heading is searched as ``class_heading`` does for ``cls``, a vehicle's
    on its outline as seen from ``sensor_xy``. A vehicle's box grows to hold its points (its
    earlier views may have been partial); a person's keeps the prior's size (grown, it would
    swallow the wall beside them a little more every frame), and a pedestrian's (a class
    with no growth along the ray) is centred on the person nearest the prior
    (``_person_centre``): it holds the swing of arms and legs all round them."""
    rigid = cls in RIGID_CLASSES
    points = np.asarray(points_xyz, dtype=float)[:, :3]
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) == 0:
        raise ValueError("cannot fit a box to an empty cluster")
    yaw = prior.yaw
    if len(points) >= 3 and np.ptp(points[:, :2], axis=0).max() > 1e-6:
        theta = class_heading(points[:, :2], cls, sensor_xy, config, width_m=prior.size[1])
        candidates = theta + np.arange(4) * np.pi / 2
        best = float(candidates[np.argmin([abs(wrap_angle(c - prior.yaw)) for c in candidates])])
        if abs(wrap_angle(best - prior.yaw)) <= np.deg2rad(config.prior_yaw_window_deg):
            yaw = best
    axes, mins, maxs = _rectangle(points[:, :2], yaw)
    centre = axes @ np.asarray(prior.center[:2])
    half = 0.5 * np.asarray(prior.size[:2])
    # the smallest move that puts [mins, maxs] inside [centre - half, centre + half]
    centre = np.where(maxs - mins >= 2 * half, 0.5 * (mins + maxs), np.clip(centre, maxs - half, mins + half))
    if not rigid and cls not in FAR_SHARE_ALONG_RAY:
        centre = axes @ _person_centre(points[:, :2], np.asarray(prior.center[:2], dtype=float), sensor_xy)
    centre_xy = axes.T @ centre
    z_bottom = prior.bottom_z if ground_z is None or not np.isfinite(ground_z) else float(ground_z)
    size = (max(prior.size[0], maxs[0] - mins[0]), max(prior.size[1], maxs[1] - mins[1]), prior.size[2]) \
        if rigid else tuple(prior.size)
    return Box3D((float(centre_xy[0]), float(centre_xy[1]), z_bottom + size[2] / 2), size, float(wrap_angle(yaw)))


def _person_centre(points_xy: np.ndarray, start_xy: np.ndarray, sensor_xy=(0.0, 0.0),
                   reach_m: float = PERSON_RADIUS_M, steps: int = 5) -> np.ndarray:
    """The middle of the person among ``points_xy`` nearest ``start_xy`` (the track's
    prediction): the points within ``reach_m`` of it, re-centred a few times, so a wall or a
    bush the re-fit's region took in is left aside. Across the line of sight their median,
    along it the middle of their depth (they are all on the near side, and a median would
    sit in front of the body), the line of sight running from ``sensor_xy``."""
    centre = start_xy
    for _ in range(steps):
        near = points_xy[np.hypot(*(points_xy - centre).T) <= reach_m]
        if not len(near):
            break
        along, across = sight_axes(np.median(near, axis=0) - np.asarray(sensor_xy, dtype=float))
        depth = near @ along
        centre = along * 0.5 * (depth.min() + depth.max()) + across * float(np.median(near @ across))
    return centre


def _likely_top(points_xyz: np.ndarray, z_top: float, sensor_xyz, config: BoxFitConfig) -> float:
    """Where an object's top most probably is, for guessing its class: between the highest
    beam that hit it and the next, which passed over (``top_edge_z``). A 16-beam LiDAR's
    beams are 0.5 m apart 15 m out, so a van's points can show a car's height."""
    if not config.complete_extent or len(points_xyz) < 3:
        return z_top
    sampled = top_edge_z(points_xyz, sensor_xyz)
    return z_top if sampled is None else max(z_top, sampled)


def guess_class(size_lwh: tuple[float, float, float], upper_share: float = 0.0, top_cut: bool = False) -> str:
    """Class from the visible extent (used when nobody said what was clicked).

    ``upper_share``: extent of the points in the upper third over the full extent, along the
    longer side. A rider's torso is narrow over the bike; a car's rear seen end-on (the same
    1.8 x 0.6 m footprint) is as wide at the roof as at the bumper. ``top_cut``: the top lies
    above the highest beam (``ScanView.top_cut``), so the object is taller than it looks: a
    van beside the sensor shows 1.9 m of its 2.3, and a car that tall is out of reach of the
    class (``TOP_CUT_NOT_CAR_M``)."""
    length, width, height = size_lwh
    if length < 1.3 and width < 1.3 and height > 1.0:
        return "Pedestrian"
    if length < 2.3 and width < 1.2 and height > 1.2 and upper_share < 0.6:
        return "Cyclist"
    if length > 6.5 or height > 2.8 or width > 2.3:
        return "Truck"
    if height > 1.95 or top_cut and height >= TOP_CUT_NOT_CAR_M:
        return "Van"
    return "Car"


def visible_box(points_xyz: np.ndarray, ground_z: float | None, config: BoxFitConfig = BoxFitConfig(),
                headings: Headings | None = None) -> Box3D:
    """The box the points alone show, fitted as a vehicle's and not completed to any class's
    size: its length and width are what the LiDAR saw of the object (a proposal's
    ``visible_lw``, the extent its class and plausibility are judged by)."""
    return fit_box(points_xyz, ground_z, replace(config, complete_extent=False), cls="Car", headings=headings)[0]


def fit_box(points_xyz: np.ndarray, ground_z: float | None = None, config: BoxFitConfig = BoxFitConfig(),
            prior_yaw: float | None = None, cls: str | None = None,
            sensor_xy: tuple[float, float] = (0.0, 0.0), view: ScanView | None = None,
            across_view_m: float | None = None, headings: Headings | None = None) -> tuple[Box3D, str]:
    """(box, class) of a cluster. ``ground_z``: local ground height under the cluster (m);
    ``view``: the scan around it, to tell a face's true end from a hidden one (its sensor
    position then overrides ``sensor_xy``); ``across_view_m``: how wide the whole object
    looks across the line of sight, where an image saw it (m), to tell a car's rear from
    its side when the points show too little of either; ``headings``: what earlier fits of
    these points (with these heading settings) found, taken and added to."""
    if view is not None:
        sensor_xy = view.sensor_xy
    points = np.asarray(points_xyz, dtype=float)[:, :3]
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) == 0:
        raise ValueError("cannot fit a box to an empty cluster")
    xy = points[:, :2]
    spread = np.ptp(xy, axis=0) if len(points) > 1 else np.zeros(2)
    if len(points) < 3 or np.max(spread) < 1e-6:
        theta = 0.0 if prior_yaw is None else float(prior_yaw)
    elif config.method == "pca":
        theta = pca_heading(xy)
    elif config.method == "lshape":
        theta = _searched(headings, ("lshape",), lambda: lshape_heading(xy, config))
    else:
        raise ValueError(f"unknown box fit method {config.method!r} (lshape, pca)")
    axes, mins, maxs = _rectangle(xy, theta)
    sensor_xyz = view.sensor if view is not None else (*sensor_xy, 0.0)
    z_top = float(points[:, 2].max())
    z_bottom = float(points[:, 2].min()) if ground_z is None or not np.isfinite(ground_z) else min(
        float(ground_z), float(points[:, 2].min()))
    top_cut = view is not None and view.top_cut(points)  # the top above the highest beam: taller than seen
    label = cls
    if not label:
        visible = (*(maxs - mins), _likely_top(points, z_top, sensor_xyz, config) - z_bottom)
        label = guess_class(tuple(sorted(visible[:2], reverse=True)) + (visible[2],),
                            _upper_share(points, axes, mins, maxs, z_bottom, z_top), top_cut)
    if config.method == "lshape" and label in TYPICAL_SIZE and len(points) >= 3 and np.max(spread) >= 1e-6:
        closest = theta
        theta = _searched(headings, (label, float(sensor_xy[0]), float(sensor_xy[1])),
                          lambda: class_heading(xy, label, sensor_xy, config, closest=closest))
        axes, mins, maxs = _rectangle(xy, theta)
    if config.complete_extent and len(points) >= 3:
        mins, maxs = _sampling_corrected(points, axes, mins, maxs, sensor_xyz)
        if label in TYPICAL_SIZE:
            mins, maxs = _complete(axes, mins, maxs, label, sensor_xy, view, (z_bottom, z_top), across_view_m)
    extent = np.maximum(maxs - mins, config.min_size_m[:2])
    centre_xy = axes.T @ (0.5 * (mins + maxs))
    # length along the longer side
    if extent[1] > extent[0]:
        length, width, yaw = extent[1], extent[0], theta + np.pi / 2
    else:
        length, width, yaw = extent[0], extent[1], theta
    if prior_yaw is not None:
        # choose among yaw + k*pi/2 equivalents keeping length along the longer side: yaw or yaw+pi
        if abs(wrap_angle(yaw + np.pi - prior_yaw)) < abs(wrap_angle(yaw - prior_yaw)):
            yaw += np.pi
    height = max(z_top - z_bottom, config.min_size_m[2])
    if config.complete_extent and label in RIGID_CLASSES:
        # a roof above the top beam or hidden behind another object is still there; above the
        # top beam nothing of its height was seen, so it is the class's
        share = 1.0 if top_cut else RIGID_MIN_HEIGHT_SHARE
        height = max(height, share * TYPICAL_SIZE[label][2])
    box = Box3D((float(centre_xy[0]), float(centre_xy[1]), z_bottom + height / 2), (float(length), float(width),
                float(height)), float(wrap_angle(yaw)))
    return box, label
