"""Sensor fusion: an image model's labels moved onto the LiDAR points, box proposals, crops.

Points are projected with the camera calibration (KITTI's, or CameraInfo plus the LiDAR to
camera extrinsic); points behind the camera or outside the image get no label. A mask
labels the points it covers; a detector without masks labels the points of the object's
cluster in its 2D box's frustum (the frustum also holds what is behind and in front of the
object: of the clusters covering the box best, the nearest is the object). Semantic maps
label points by pixel, and instances are the 3D clusters of each class. Every instance's
points become a proposal box through the one-click box fit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from latte_ros.calibration import Calibration
from latte_ros.boxfit import SIZE_STD, TYPICAL_SIZE, Headings, fit_box, visible_box
from latte_ros.cluster import euclidean_clusters, euclidean_labels, shrink_along_ray
from latte_ros.geometry import Box3D, bev_iou, image_box_area, image_box_intersection, sight_axes
from latte_ros.labels import LabelRecord
from latte_ros.lidar_proposals import LidarProposalConfig, beside, lidar_proposals
from latte_ros.occlusion import ScanView
from latte_ros.oneclick import OneClickConfig, footprint
from latte_ros.poles import without_poles
from latte_ros.segmentation import Detection, ImageLabels

LABEL_CLASSES = ("Car", "Van", "Truck", "Pedestrian", "Cyclist", "Tram")  # point label = index + 1
VEHICLE_CLASSES = ("Car", "Van", "Truck", "Tram")
# Any view of a vehicle shows at least about its width: a longest visible side below this is
# unlikely for the class (m).
MIN_VISIBLE_M = {"Car": 1.2, "Van": 1.4, "Truck": 1.8}
# The tallest pedestrian in KITTI tracking 0000-0010 is 1.96 m, the tallest cyclist 1.86 m;
# the margin covers the box bottom's ground estimate.
MAX_PERSON_HEIGHT_M = 2.2
# a person's box runs from the ground to the top of its points: below this it is a bollard,
# a hydrant or a bin (the lowest in KITTI tracking 0000-0010: a 1.50 m pedestrian)
MIN_PERSON_HEIGHT_M = 1.0
# a LiDAR object the image painted only a few person pixels on may be a person when it is
# no wider than a cyclist is long (m)
GLIMPSE_MAX_FOOTPRINT_M = 1.5
# a box shows a whole person when its lowest point is this near the ground (m)
PERSON_MAX_LIFT_M = 0.4
# a person-class instance that is a small share of its LiDAR object may be a person beside
# the rest of it: this share of its points lie within half the class's length plus this
# reach (m) of their median, and nothing of the object rises this far over its top
PERSON_BODY_SHARE = 0.7
PERSON_REACH_M = 0.2
# a person's points span at least their shoulders or stride; a pole's, its diameter (m)
POLE_MAX_WIDTH_M = 0.3
KIND = {"Car": "vehicle", "Van": "vehicle", "Truck": "vehicle", "Tram": "vehicle", "Pedestrian": "person",
        "Cyclist": "person"}


@dataclass(frozen=True)
class FusionConfig:
    min_depth_m: float = 0.5
    box_shrink: float = 0.1          # per side, of a 2D box before its frustum is taken (edges bleed)
    cluster_eps_m: float = 0.6
    blob_radial_scale: float = 0.3   # semantic: gaps along the ray within one image blob count this much
    min_instance_points: int = 10
    cover_share: float = 0.95         # clusters covering at least this share of the best one compete on depth
    mask_depth_gap_m: float = 2.0    # mask points this far behind the instance's median depth are background
    max_size_ratio: float = 2.0      # a proposal larger than this times its class's typical size is dropped
    vote_floor: float = 0.02         # image evidence for a class no pixel voted for
    proposal_overlap_iou: float = 0.1  # proposals overlapping more than this (BEV) are one object
    min_semantic_confidence: float = 0.8  # mean pixel probability a semantic instance needs,
    min_semantic_objectness: float = 0.93  # or mean probability of being any object (van or truck?);
    # a person-class instance short of both is kept only if its box shows a whole person (the
    # model is unsure at the image's edge and of people half hidden)
    # A semantic instance holding less than this share of its LiDAR object's points is a patch
    # the model painted on a wall, a pole or a hedge; one holding more becomes the whole object
    # (a model paints half a truck).
    min_component_share: float = 0.3
    adopt_component: bool = True
    min_glimpse_points: int = 2
    oneclick: OneClickConfig = field(default_factory=OneClickConfig)
    lidar: LidarProposalConfig = field(default_factory=LidarProposalConfig)  # vehicles where no image looks


@dataclass
class PointLabels:
    """Per point: ``label`` (0 background, else LABEL_CLASSES index + 1), ``instance`` (-1
    none) and ``score``; ``instances`` holds each instance's point indices, class and score;
    ``judged``: the points the image model passed a verdict on (None: all of them)."""

    label: np.ndarray
    instance: np.ndarray
    score: np.ndarray
    instances: list["Instance"]
    judged: np.ndarray | None = None


@dataclass
class Instance:
    """One object's points, its class, score, and the image's class evidence (vote shares)."""

    members: np.ndarray
    cls: str
    score: float
    votes: dict[str, float]
    # kept only if its box shows a whole person: named by a few person pixels only
    # (``_person_glimpses``), or a person beside a hedge (``_person_beside``)
    whole_person: bool = False
    # how wide the whole object looks across the line of sight (m): its detection box's angle
    # at its points' range; None without a box, or for a box the image's edge cuts
    across_view_m: float | None = None


@dataclass
class Projection:
    uv: np.ndarray       # (N, 2) pixels
    depth: np.ndarray    # (N,) metres along the optical axis
    visible: np.ndarray  # (N,) in front of the camera and inside the image
    width: int = 0       # the image's, pixels
    height: int = 0
    min_depth_m: float = 0.5
    focal_px: float = 0.0   # the camera's horizontal focal length and principal point (pixels);
    centre_px: float = 0.0  # focal 0: unknown


def project(points_xyz: np.ndarray, calib: Calibration, width: int, height: int,
            min_depth_m: float = 0.5) -> Projection:
    uv, depth = calib.project_lidar(points_xyz[:, :3])
    return Projection(uv, depth, calib.in_image(uv, depth, width, height, min_depth_m), width, height, min_depth_m,
                      float(calib.K[0, 0]), float(calib.K[0, 2]))


def label_points(points_xyz: np.ndarray, image_labels: ImageLabels, projection: Projection,
                 config: FusionConfig = FusionConfig()) -> PointLabels:
    count = len(points_xyz)
    labels = PointLabels(np.zeros(count, np.uint8), np.full(count, -1, np.int32), np.zeros(count, np.float32), [])
    if image_labels.class_map is not None:
        _label_semantic(points_xyz, image_labels, projection, labels, config)
    # surest first: a point claimed by one detection is not another's
    for detection in sorted(image_labels.detections, key=lambda d: -d.score):
        members = _detection_points(points_xyz, detection, projection, labels.instance < 0, config)
        if len(members) >= config.min_instance_points:
            _claim(labels, members, detection.cls, detection.score)
            labels.instances[-1].across_view_m = _across_view(detection.box_xyxy, members, projection)
    labels.judged = judged_points(image_labels, projection, labels)
    return labels


def judged_points(image_labels: ImageLabels, projection: Projection, labels: PointLabels) -> np.ndarray:
    """The points an image model passed a verdict on. A per-pixel model judges every point in
    the camera's view: what it calls background (a hedge, a wall) is not an object. A
    detector judges the points of the objects it detected, and those in view where it saw no
    vehicle at all, not even below its score threshold (``ImageLabels.weak_detections``).
    What is left are the points under a vehicle's box that no detection claimed: a car it
    scored too low, or one hidden behind the truck whose box it is. On the real KITTI frames:
    of the LiDAR's vehicles in view that YOLOX-nano did not detect, the 10 on kitti_raw (each
    a car, by eye) lie under such boxes (scored 0.14 to 0.86), the 2 on kitti_object (a
    glass facade, a hedge) under none scored 0.1 or more."""
    if image_labels.class_map is not None:
        return projection.visible.copy()
    under_vehicle = np.zeros(len(projection.visible), dtype=bool)
    for detection in (*image_labels.detections, *image_labels.weak_detections):
        if detection.cls in VEHICLE_CLASSES:
            under_vehicle |= _in_image_box(projection.uv, detection.box_xyxy)
    return (labels.instance >= 0) | (projection.visible & ~under_vehicle)


def _across_view(box_xyxy: np.ndarray, members: np.ndarray, projection: Projection,
                 edge_px: float = 2.0) -> float | None:
    """How wide (m) an object whose detection box is ``box_xyxy`` looks across the line of
    sight: the box's horizontal angle at the median range of the object's points
    (``members``) from the camera, in its horizontal plane (the cloud's frame need not be
    centred on the camera, nor on the LiDAR)."""
    x0, _, x1, _ = box_xyxy
    if projection.focal_px <= 0 or x0 <= edge_px or x1 >= projection.width - 1 - edge_px:
        return None  # the image's edge cuts the box: the object may go on past it
    angle = np.arctan((x1 - projection.centre_px) / projection.focal_px) - np.arctan(
        (x0 - projection.centre_px) / projection.focal_px)
    lateral = (projection.uv[members, 0] - projection.centre_px) / projection.focal_px  # x / z, camera frame
    return float(angle * np.median(projection.depth[members] * np.hypot(1.0, lateral)))


def _claim(labels: PointLabels, members: np.ndarray, cls: str, score: float,
           votes: dict[str, float] | None = None, whole_person: bool = False) -> None:
    labels.label[members] = LABEL_CLASSES.index(cls) + 1 if cls in LABEL_CLASSES else 0
    labels.instance[members] = len(labels.instances)
    labels.score[members] = score
    labels.instances.append(Instance(members, cls, score, votes or {cls: 1.0}, whole_person))


def _detection_points(points_xyz: np.ndarray, detection: Detection, projection: Projection, unclaimed: np.ndarray,
                      config: FusionConfig) -> np.ndarray:
    """The points of a detected object (``unclaimed``: not yet another's)."""
    u, v = projection.uv[:, 0], projection.uv[:, 1]
    free = projection.visible & unclaimed
    if detection.mask is not None:
        height, width = detection.mask.shape
        inside = free.copy()
        inside[free] = detection.mask[np.clip(v[free].astype(int), 0, height - 1),
                                      np.clip(u[free].astype(int), 0, width - 1)]
        members = np.flatnonzero(inside)
        if len(members) == 0:
            return members
        median = np.median(projection.depth[members])
        return members[projection.depth[members] <= median + config.mask_depth_gap_m]
    x0, y0, x1, y1 = detection.box_xyxy
    dx, dy = config.box_shrink * (x1 - x0), config.box_shrink * (y1 - y0)
    frustum = np.flatnonzero(free & _in_image_box(projection.uv, (x0 + dx, y0 + dy, x1 - dx, y1 - dy)))
    if len(frustum) < config.min_instance_points:
        return np.zeros(0, dtype=np.int64)
    clusters = euclidean_clusters(points_xyz[frustum], eps_m=config.cluster_eps_m,
                                  min_points=config.min_instance_points)
    if not clusters:
        return np.zeros(0, dtype=np.int64)
    cover = np.array([_box_cover(projection.uv[frustum[c]], detection.box_xyxy) for c in clusters])
    depth = np.array([np.median(projection.depth[frustum[c]]) for c in clusters])
    contenders = np.flatnonzero(cover >= config.cover_share * cover.max())
    chosen = frustum[clusters[contenders[np.argmin(depth[contenders])]]]
    # the shrunk box keeps background out but cuts a person's arms and feet: the object is
    # the chosen points' connected component among the free points of the whole box
    in_box = free & _in_image_box(projection.uv, detection.box_xyxy)
    beyond = _beyond_edges(detection.box_xyxy, projection) & unclaimed
    whole = np.flatnonzero(in_box | beyond)
    component = euclidean_labels(points_xyz[whole], eps_m=config.cluster_eps_m)
    members = whole[np.isin(component, component[np.isin(whole, chosen)])]
    # a car cut by the image's edge goes on beyond it; a wall it touches does not
    in_view = members[in_box[members]]
    return members if _within_class_length(points_xyz[members], detection.cls, config.max_size_ratio) else in_view


def _beyond_edges(box_xyxy: np.ndarray, projection: Projection, edge_px: float = 2.0) -> np.ndarray:
    """Points in front of the camera beyond the image edges a 2D box touches (none when it
    touches none): where an object the image cuts goes on (a car beside the ego)."""
    if not projection.width or not projection.height:
        return np.zeros(len(projection.depth), dtype=bool)
    x0, y0, x1, y1 = box_xyxy
    u, v = projection.uv[:, 0], projection.uv[:, 1]
    beyond = np.zeros(len(u), dtype=bool)
    for touches, past in ((x0 <= edge_px, u < 0), (x1 >= projection.width - 1 - edge_px, u >= projection.width),
                          (y0 <= edge_px, v < 0), (y1 >= projection.height - 1 - edge_px, v >= projection.height)):
        if touches:
            beyond |= past
    return beyond & (projection.depth > projection.min_depth_m) & ~projection.visible


def _in_image_box(uv: np.ndarray, box_xyxy) -> np.ndarray:
    """Which pixels ``uv`` (N, 2) lie in the box (x0, y0, x1, y1), edges included."""
    x0, y0, x1, y1 = box_xyxy
    return (uv[:, 0] >= x0) & (uv[:, 0] <= x1) & (uv[:, 1] >= y0) & (uv[:, 1] <= y1)


def _box_cover(uv: np.ndarray, box: np.ndarray) -> float:
    """IoU of the points' pixel bounding box with the detection box."""
    seen = (*uv.min(axis=0), *uv.max(axis=0))
    inter = image_box_intersection(seen, box)
    union = image_box_area(seen) + image_box_area(box) - inter
    return inter / union if union > 0 else 0.0


def _label_semantic(points_xyz: np.ndarray, image_labels: ImageLabels, projection: Projection,
                    labels: PointLabels, config: FusionConfig) -> None:
    """An instance is the points of one connected blob of object pixels that are also close
    in 3D, gaps along the ray counting ``blob_radial_scale`` (a blob over two cars one behind
    the other is two instances; a truck's side seen at a grazing angle, whose beam columns
    lie metres apart, is one). It is named by its points' score-weighted vote (a pixel model
    confuses classes within one object), then checked against its LiDAR object (the
    eps-connected components it touches among all points in the image's columns): a small
    share of them is a painted patch of a wall or a pole and is dropped; a large share is
    completed to the whole object, unless another instance lies on it too."""
    visible = np.flatnonzero(projection.visible)
    height, width = image_labels.class_map.shape
    u = np.clip(projection.uv[visible, 0].astype(int), 0, width - 1)
    v = np.clip(projection.uv[visible, 1].astype(int), 0, height - 1)
    pixel_class, pixel_score = image_labels.class_map[v, u], image_labels.score_map[v, u]
    objectness = image_labels.object_map if image_labels.object_map is not None else image_labels.score_map
    pixel_objectness = objectness[v, u]
    _, blob_map = cv2.connectedComponents((image_labels.class_map >= 0).astype(np.uint8), connectivity=8)
    on_object = pixel_class >= 0
    members_all, classes, scores = visible[on_object], pixel_class[on_object], pixel_score[on_object]
    object_scores = pixel_objectness[on_object]
    blob = blob_map[v[on_object], u[on_object]]
    # A LiDAR object extends beyond the image. Its share is counted within the image's columns,
    # so a pole's top above the image counts and a van leaving the view at the side is judged
    # by its part in view; what an instance adopts is the whole object.
    in_front = projection.depth > config.min_depth_m
    component_of, object_size = _components(points_xyz, np.flatnonzero(in_front), config.cluster_eps_m)
    in_columns = in_front & (projection.uv[:, 0] >= 0) & (projection.uv[:, 0] < width)
    component_size = np.bincount(component_of[in_columns], minlength=int(component_of.max(initial=-1)) + 1)
    instances = []  # (members, components)
    for blob_id in np.unique(blob):
        in_blob = np.flatnonzero(blob == blob_id)
        blob_xyz = points_xyz[members_all[in_blob], :3]
        ray = blob_xyz.mean(axis=0)
        for cluster in euclidean_clusters(shrink_along_ray(blob_xyz, ray, config.blob_radial_scale),
                                          eps_m=config.cluster_eps_m, min_points=config.min_instance_points):
            cluster = in_blob[cluster]
            for part, components in _split_by_kind(cluster, component_of[members_all[cluster]], classes[cluster],
                                                   image_labels.classes, config.min_instance_points):
                instances.extend(_split_vehicles(points_xyz, members_all, part, components,
                                                 component_of[members_all[part]], classes[part], image_labels.classes))
    votes = [_vote(classes[cluster], scores[cluster], image_labels.classes) for cluster, _ in instances]
    large = [len(cluster) >= config.min_component_share * component_size[c].sum() for cluster, c in instances]
    claims = _claims([c for _, c in instances], [image_labels.classes[w] for w, _ in votes], large,
                     len(component_size))
    for (cluster, components), (winner, shares) in zip(instances, votes):
        if KIND.get(image_labels.classes[winner]) == "person" and len(components) > 1:
            cluster, components = _main_object(cluster, component_of[members_all[cluster]])
            winner, shares = _vote(classes[cluster], scores[cluster], image_labels.classes)
        members = members_all[cluster]
        standing = None
        if len(cluster) < config.min_component_share * component_size[components].sum():
            # a small share of its LiDAR object: a patch painted on it, or a person beside it
            standing = _person_beside(points_xyz, members, component_of, components,
                                      image_labels.classes[winner], config.min_instance_points)
            if standing is None:
                continue
        confidence = float(np.mean(scores[cluster]))
        unsure = confidence < config.min_semantic_confidence and \
            float(np.mean(object_scores[cluster])) < config.min_semantic_objectness
        if unsure and KIND.get(image_labels.classes[winner]) != "person":
            continue  # a patch of wall or hedge the model was unsure about
        if standing is not None:
            _claim(labels, standing, image_labels.classes[winner], confidence, shares, whole_person=True)
            continue
        if config.adopt_component and np.all(claims[components] == 1):
            members = _adopted(points_xyz, np.isin(component_of, components), in_columns, members,
                               image_labels.classes[winner], config.max_size_ratio)
        _claim(labels, members, image_labels.classes[winner], confidence, shares, whole_person=unsure)
    for glimpse, whole in _person_glimpses(points_xyz, instances, members_all, classes, component_of, object_size,
                                           image_labels.classes, config):
        winner, shares = _vote(classes[glimpse], scores[glimpse], image_labels.classes)
        _claim(labels, whole, image_labels.classes[winner], float(np.mean(scores[glimpse])), shares, whole_person=True)


def _claims(components: list[np.ndarray], classes: list[str], large: list[bool], count: int) -> np.ndarray:
    """Per LiDAR object, how many of the instances (their ``components``, class and whether
    they are a ``large`` share of them) are objects on it: all but a small patch of the same
    class as a large instance on it, which is paint spilt on that object (17 points on a
    passing car's roof), not a second one that would forbid adopting it whole."""
    claims = np.zeros(count, np.int64)
    for index, (mine, cls) in enumerate(zip(components, classes)):
        spilt = not large[index] and any(
            large[other] and classes[other] == cls and np.intersect1d(mine, components[other]).size
            for other in range(len(components)))
        if not spilt:
            np.add.at(claims, mine, 1)
    return claims


def _main_object(cluster: np.ndarray, cluster_components: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(members, component) of a person-class instance's LiDAR object holding most of it: a
    person is one object, and a blob that also covers a pole or a sign a metre beside them
    (one blob in the image, gaps along the ray counting little) is not theirs."""
    components, counts = np.unique(cluster_components, return_counts=True)
    main = components[np.argmax(counts)]
    return cluster[cluster_components == main], np.array([main])


def _vote(classes: np.ndarray, scores: np.ndarray, class_names: tuple[str, ...]) -> tuple[int, dict[str, float]]:
    """(winning class index, each class's share) of points' score-weighted class votes."""
    votes = np.bincount(classes, weights=scores, minlength=len(class_names))
    return int(np.argmax(votes)), {c: float(v / votes.sum()) for c, v in zip(class_names, votes)}


def _person_glimpses(points_xyz: np.ndarray, instances: list, members_all: np.ndarray, classes: np.ndarray,
                     component_of: np.ndarray, object_size: np.ndarray, class_names: tuple[str, ...],
                     config: FusionConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    """(its person-labelled points as indices into ``members_all``, its points) for each
    LiDAR object no instance holds, of a person's footprint, of which the image model labelled
    only a few points as a person (a dark pedestrian against a dark wall, painted by its head
    alone): too few for an instance, but the LiDAR object may be the person. ``proposals``
    keeps it only when its box shows a whole person (``_whole_person``)."""
    if config.min_glimpse_points <= 0:
        return []
    taken = np.zeros(len(members_all), bool)
    for cluster, _ in instances:
        taken[cluster] = True
    person = np.flatnonzero(np.array([KIND.get(name) == "person" for name in class_names])[classes] & ~taken)
    claimed = {int(c) for _, comps in instances for c in comps}
    person_component = component_of[members_all[person]]
    out = []
    for component in np.unique(person_component):
        if component < 0 or int(component) in claimed or object_size[component] < config.min_instance_points:
            continue
        glimpse = person[person_component == component]
        if len(glimpse) < config.min_glimpse_points:
            continue
        whole = np.flatnonzero(component_of == component)
        if np.ptp(points_xyz[whole, :2], axis=0).max() > GLIMPSE_MAX_FOOTPRINT_M:
            continue
        out.append((glimpse, whole))
    return out


def _whole_person(cluster_xyz: np.ndarray, box: Box3D, cls: str, view: ScanView) -> bool:
    """Whether a person's box holds a LiDAR object seen from its feet to its top, or down to
    where something in front hides the rest (a walker behind a parked car), and as tall as
    one (within 2 std of the class's height): a pole cut by the highest beam, a tree's crown
    (nothing under it) or a bush is not a person."""
    if KIND.get(cls) != "person" or view.top_cut(cluster_xyz):
        return False
    if box.size[2] < TYPICAL_SIZE[cls][2] - 2.0 * SIZE_STD[cls][2]:
        return False
    lowest = float(cluster_xyz[:, 2].min())
    return lowest - box.bottom_z <= PERSON_MAX_LIFT_M or _hidden_below(cluster_xyz, box, lowest, view)


def _hidden_below(cluster_xyz: np.ndarray, box: Box3D, lowest_z: float, view: ScanView) -> bool:
    """Whether something nearer than an object stands in front of the space under its lowest
    point (``lowest_z``): across the line of sight as wide as its box, from the ground up."""
    sensor = np.asarray(view.sensor_xy)
    ray, across = sight_axes(np.asarray(box.center[:2]) - sensor)
    nearest = float((cluster_xyz[:, :2] - sensor).dot(ray).min())
    side = (box.bev_corners() - sensor) @ across
    start, end = (sensor + nearest * ray + offset * across for offset in (side.min(), side.max()))
    return view.hidden_in_front(start, end, box.bottom_z, lowest_z - PERSON_REACH_M)


def _person_beside(points_xyz: np.ndarray, members: np.ndarray, component_of: np.ndarray, components: np.ndarray,
                   cls: str, min_points: int) -> np.ndarray | None:
    """The points of a person-class instance that stand as a person beside the rest of their
    LiDAR object (the ``components``; a walker brushing a hedge is one object with it), or None.
    They stand so when most of them lie within the class's footprint of their median (the
    model's paint bleeds onto the hedge) and nothing of the object stands over them (a
    person-sized patch painted on a wall has the wall above it). ``proposals`` then keeps
    them only if their box shows a whole person (``_whole_person``)."""
    if KIND.get(cls) != "person" or cls not in TYPICAL_SIZE:
        return None
    xy = points_xyz[members, :2]
    near = np.hypot(*(xy - np.median(xy, axis=0)).T) <= 0.5 * TYPICAL_SIZE[cls][0] + PERSON_REACH_M
    body = members[near]
    if len(body) < max(min_points, PERSON_BODY_SHARE * len(members)):
        return None
    low, high = points_xyz[body, :2].min(axis=0) - 0.1, points_xyz[body, :2].max(axis=0) + 0.1
    rest = points_xyz[np.setdiff1d(np.flatnonzero(np.isin(component_of, components)), body)]
    over = np.all((rest[:, :2] >= low) & (rest[:, :2] <= high), axis=1) & \
        (rest[:, 2] > points_xyz[body, 2].max() + PERSON_REACH_M)
    return None if over.any() else body


def _pole(cluster_xyz: np.ndarray, view: ScanView) -> bool:
    """Whether a person-class cluster is a pole: its top beyond the highest beam (near the
    sensor a person's head is still under it) and no wider than ``POLE_MAX_WIDTH_M`` across."""
    return float(np.ptp(cluster_xyz[:, :2], axis=0).max()) <= POLE_MAX_WIDTH_M and view.top_cut(cluster_xyz)


def _split_by_kind(cluster: np.ndarray, cluster_components: np.ndarray, cluster_classes: np.ndarray,
                   class_names: tuple[str, ...], min_points: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(members, components) of one semantic instance, split where its LiDAR objects are of
    different kinds by their pixels' majority: a cyclist 2 m behind a car is one blob whose
    gap along the ray counts little, but two objects (one kind's objects stay one instance:
    a truck's side seen at a grazing angle falls into columns metres apart)."""
    components = np.unique(cluster_components)
    if len(components) < 2:
        return [(cluster, components)]
    kind_of = {}
    for component in components:
        on = cluster_components == component
        majority = class_names[int(np.bincount(cluster_classes[on]).argmax())]
        kind_of[int(component)] = KIND.get(majority, majority)
    groups = {}
    for component, kind in kind_of.items():
        groups.setdefault(kind, []).append(component)
    parts = [np.isin(cluster_components, group) for group in groups.values()]
    if len(parts) < 2 or min(int(part.sum()) for part in parts) < min_points:
        return [(cluster, components)]
    return [(cluster[part], np.array(group)) for part, group in zip(parts, groups.values())]


VEHICLE_OF_ITS_OWN_M = 2.5  # a vehicle instance's LiDAR object this long (BEV) is a vehicle by itself


def _split_vehicles(points_xyz: np.ndarray, members_all: np.ndarray, cluster: np.ndarray, components: np.ndarray,
                    cluster_components: np.ndarray, cluster_classes: np.ndarray,
                    class_names: tuple[str, ...]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(members, components) of one vehicle-kind semantic instance, one per LiDAR object in it
    as long as a vehicle (``VEHICLE_OF_ITS_OWN_M``) when there are two or more: the cars parked
    in a row along the road, seen down it, are one image blob whose gaps along the ray count
    little, and were one 10 m "Truck". The smaller objects in it (a mirror, a wheel, a column
    of a side seen at a grazing angle) go with the nearest long one; a truck's side seen at a
    grazing angle, columns metres apart with at most one long stretch, stays one instance."""
    majority = class_names[int(np.bincount(cluster_classes).argmax())]
    if KIND.get(majority) != "vehicle" or len(components) < 2:
        return [(cluster, components)]
    xy = points_xyz[members_all[cluster], :2]
    on = {int(c): cluster_components == c for c in components}
    long = [c for c, mask in on.items() if mask.sum() >= 2 and _main_extent(xy[mask]) >= VEHICLE_OF_ITS_OWN_M]
    if len(long) < 2:
        return [(cluster, components)]
    centres = np.array([xy[on[c]].mean(axis=0) for c in long])
    groups: dict[int, list[int]] = {c: [c] for c in long}
    for c, mask in on.items():
        if c not in groups:
            nearest = long[int(np.argmin(np.hypot(*(centres - xy[mask].mean(axis=0)).T)))]
            groups[nearest].append(c)
    return [(cluster[np.isin(cluster_components, group)], np.array(group)) for group in groups.values()]


def _main_extent(points_xy: np.ndarray) -> float:
    """The points' extent along their main axis (BEV, m)."""
    xy = points_xy - points_xy.mean(axis=0)
    main_axis = np.linalg.eigh(np.cov(xy.T))[1][:, -1]
    return float(np.ptp(xy @ main_axis))


def _adopted(points_xyz: np.ndarray, whole: np.ndarray, in_columns: np.ndarray, members: np.ndarray, cls: str,
             max_ratio: float) -> np.ndarray:
    """The points an instance of ``cls`` (``members``) takes of its LiDAR object (mask
    ``whole``): all of it when it is no longer than the class allows; else a vehicle takes
    its part in the image's columns (a car touching a hedge beyond the edge) and a person
    keeps its own points (a person by a wall is no building)."""
    if _within_class_length(points_xyz[whole], cls, max_ratio):
        return np.flatnonzero(whole)
    return members if KIND.get(cls) == "person" else np.flatnonzero(whole & in_columns)


def _within_class_length(points_xyz: np.ndarray, cls: str, max_ratio: float) -> bool:
    """Whether the points' extent along their main axis (BEV, m) is at most ``max_ratio``
    times the class's typical length (any extent for a class without one)."""
    typical = TYPICAL_SIZE.get(cls)
    if typical is None or len(points_xyz) < 2:
        return True
    return _main_extent(points_xyz[:, :2]) <= max_ratio * typical[0]


def _components(points_xyz: np.ndarray, among: np.ndarray, eps_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(component id per point, -1 for points not ``among``; point count per component) of
    the eps-connected components of the points ``among``: the LiDAR objects, whatever the
    image says."""
    component_of = np.full(len(points_xyz), -1, dtype=np.int64)
    component_of[among] = euclidean_labels(points_xyz[among], eps_m=eps_m)
    return component_of, np.bincount(component_of[among])


def frame_proposals(points_xyz: np.ndarray, point_labels: PointLabels | None,
                    config: FusionConfig = FusionConfig(), stamp_ns: int = 0,
                    ground_under_points: np.ndarray | None = None,
                    ground_xyz: np.ndarray | None = None) -> list[LabelRecord]:
    """A frame's proposals: the image model's (``point_labels``: its labels of the points;
    None: no model or no image), and the LiDAR's vehicles beside them (``config.lidar``)
    where the model passed no verdict (``PointLabels.judged``)."""
    view = ScanView(points_xyz, config.oneclick.sight, ground_xyz)
    image, judged = [], None
    if point_labels is not None:
        image = proposals(points_xyz, point_labels, None, stamp_ns, config, ground_under_points, ground_xyz, view)
        judged = point_labels.judged if point_labels.judged is not None else np.ones(len(points_xyz), bool)
    lidar = lidar_proposals(points_xyz, ground_under_points, view, config.lidar, config.oneclick, judged, stamp_ns,
                            first_id=len(point_labels.instances) if point_labels is not None else 0)
    return beside(image, lidar, config.proposal_overlap_iou)


def proposals(points_xyz: np.ndarray, point_labels: PointLabels, ground=None, stamp_ns: int = 0,
              config: FusionConfig = FusionConfig(), ground_under_points: np.ndarray | None = None,
              ground_xyz: np.ndarray | None = None, view: ScanView | None = None) -> list[LabelRecord]:
    """One box per labelled instance, fitted like a click's; its class weighs the image's
    evidence with what the points' extent allows (see ``most_likely_class``), and the
    instance's points in ``point_labels`` are relabelled with it. The ground is ``ground``
    (as ``oneclick.fit_cluster`` takes it) or ``ground_under_points``, the ground below each
    point (``ground.ground_under``), of which an instance uses its own points'.
    ``ground_xyz``: the scan's ground returns, which show where rays passed an object's end
    (``occlusion``); ``view``: the scan's lines of sight, where the caller made them. Each
    instance's footprint is found once for both of its fits."""
    out = []
    grounded = ground is not None or ground_under_points is not None
    view = view if view is not None else ScanView(points_xyz, config.oneclick.sight, ground_xyz)
    for index, instance in enumerate(point_labels.instances):
        members, score = instance.members, instance.score
        if len(members) < config.min_instance_points:
            continue
        cluster = points_xyz[members, :3]
        local_ground = ground_under_points[members] if ground_under_points is not None else ground
        try:
            body, ground_z = footprint(cluster, local_ground, config.oneclick)
            if KIND.get(max(instance.votes, key=instance.votes.get)) == "vehicle":
                body = body[without_poles(body)]  # a post the car passes, painted with it
            headings = Headings()  # both fits search the same points: once
            seen = visible_box(body, ground_z, config.oneclick.boxfit, headings)
            cls = most_likely_class(instance.votes, seen.size, config.vote_floor)
            box, _ = fit_box(body, ground_z, config.oneclick.boxfit, cls=cls, view=view,
                             across_view_m=instance.across_view_m, headings=headings)
            instance.cls = cls  # the points carry the class their box was given
            point_labels.label[members] = LABEL_CLASSES.index(cls) + 1 if cls in LABEL_CLASSES else 0
        except ValueError:
            continue
        if not plausible(box, cls, config.max_size_ratio, grounded=grounded):
            continue  # a pole or a wall the image model took for a person or a car
        if KIND.get(cls) == "person" and _pole(cluster, view):
            continue  # a pole near the sensor the model took for a rider
        if instance.whole_person and not (grounded and _whole_person(cluster, box, cls, view)):
            continue  # a pole's cut top, a tree's crown or a bush with person pixels on it
        # what the points showed of its length and width, before completion to the class's size
        visible_lw = [round(float(v), 3) for v in seen.size[:2]]
        out.append(LabelRecord(frame=-1, cls=cls, box=box, track_id=index, score=score, source="proposal",
                               stamp_ns=stamp_ns, extra={"num_points": int(len(members)), "visible_lw": visible_lw}))
    return suppress_overlaps(out, config.proposal_overlap_iou)


def suppress_overlaps(records: list[LabelRecord], iou: float) -> list[LabelRecord]:
    """Of proposals overlapping in BEV (one object split into two instances), the one with
    more points stays."""
    order = sorted(range(len(records)), key=lambda k: -records[k].extra.get("num_points", 0))
    kept: list[int] = []
    for k in order:
        if all(bev_iou(records[k].box, records[j].box) <= iou for j in kept):
            kept.append(k)
    return [records[k] for k in sorted(kept)]


def most_likely_class(votes: dict[str, float], visible_lwh: tuple[float, float, float], floor: float) -> str:
    """argmax over classes of log(image vote share, floored) + log N(size | class): an extent
    larger than the class's typical one, or a height off it, costs; a smaller one does not
    (a partial view), unless it is smaller than any view of the class (a 0.6 m "car"). A
    detector's one confident class stands unless the size rules it out (an 8 m "car" is a
    truck); a semantic model's spread votes let the size decide. (A height cut by the top
    beam, counted a partial view, measured worse: vans the model calls trucks become them.)"""
    length, width = sorted(visible_lwh[:2], reverse=True)
    best, best_score = max(votes, key=votes.get), -np.inf
    # one confident class (a detector's) may only move within its kind: a vehicle's size, not a
    # person's stray points, decides between car, van and truck
    kinds = [KIND.get(best)] if len(votes) == 1 else list(set(KIND.values()))
    for cls in set(votes) | {c for c in SIZE_STD if c in TYPICAL_SIZE and KIND.get(c) in kinds}:
        if cls not in TYPICAL_SIZE:
            continue
        (tl, tw, th), (sl, sw, sh) = TYPICAL_SIZE[cls], SIZE_STD[cls]
        penalty = (max(0.0, length - tl) / sl) ** 2 + (max(0.0, width - tw) / sw) ** 2 + \
                  ((visible_lwh[2] - th) / sh) ** 2 + (max(0.0, MIN_VISIBLE_M.get(cls, 0.0) - length) / sw) ** 2
        score = np.log(max(votes.get(cls, 0.0), floor)) - 0.5 * penalty
        if score > best_score:
            best, best_score = cls, score
    return best


def plausible(box: Box3D, cls: str, max_ratio: float, grounded: bool = True) -> bool:
    """No dimension more than ``max_ratio`` times the class's typical one, and no person
    taller than ``MAX_PERSON_HEIGHT_M`` (a pole or a sign painted as one) or, when the box
    stands on the known ground (``grounded``), lower than ``MIN_PERSON_HEIGHT_M`` (without
    the ground a box starts at its lowest point, and a person behind a car is its upper half)."""
    typical = TYPICAL_SIZE.get(cls)
    if KIND.get(cls) == "person" and (box.size[2] > MAX_PERSON_HEIGHT_M
                                      or grounded and box.size[2] < MIN_PERSON_HEIGHT_M):
        return False
    return typical is None or all(s <= max_ratio * max(t, 1.0) for s, t in zip(box.size, typical))


def crop_for_box(box: Box3D, points_xyz: np.ndarray, image: np.ndarray, calib: Calibration,
                 margin: float = 0.15) -> tuple[np.ndarray, tuple[int, int, int, int]] | None:
    """The image patch of a box (the paper's visual confirmation): the pixel extent of its
    points (its corners when it holds fewer than 3), grown by ``margin`` per side, or None
    when the box is not in view."""
    height, width = image.shape[:2]
    inside = points_xyz[box.contains(points_xyz[:, :3])] if len(points_xyz) else np.zeros((0, 3))
    source = inside[:, :3] if len(inside) >= 3 else box.corners()
    uv, depth = calib.project_lidar(source)
    uv = uv[depth > 0.1]
    if len(uv) == 0:
        return None
    (u0, v0), (u1, v1) = uv.min(axis=0), uv.max(axis=0)
    du, dv = margin * max(u1 - u0, 4.0), margin * max(v1 - v0, 4.0)
    x0, y0 = int(max(0, np.floor(u0 - du))), int(max(0, np.floor(v0 - dv)))
    x1, y1 = int(min(width, np.ceil(u1 + du))), int(min(height, np.ceil(v1 + dv)))
    if x1 <= x0 or y1 <= y0:
        return None
    return image[y0:y1, x0:x1].copy(), (x0, y0, x1, y1)


def overlay(image: np.ndarray, projection: Projection, point_labels: PointLabels) -> np.ndarray:
    """The image with every projected point drawn in its class colour (background grey)."""
    from latte_ros.msgs_util.markers import class_colour

    out = image.copy()
    colours = np.array([(128, 128, 128)] + [tuple(int(255 * c) for c in class_colour(n)) for n in LABEL_CLASSES],
                       dtype=np.uint8)
    visible = np.flatnonzero(projection.visible)
    u = projection.uv[visible, 0].astype(int)
    v = projection.uv[visible, 1].astype(int)
    colour = colours[point_labels.label[visible]]
    for du in (0, 1):
        for dv in (0, 1):
            out[np.clip(v + dv, 0, out.shape[0] - 1), np.clip(u + du, 0, out.shape[1] - 1)] = colour
    return out
