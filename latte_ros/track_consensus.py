"""Offline: one class and one size per track, from every frame it was measured in.

Online, a track's class and size are what the frames so far showed: a car first seen end-on
is given the class's typical length, a cyclist half hidden behind a car shrinks to a
walker's box. Once a whole sequence is labelled, each track takes its majority class and,
per dimension, the median size of its measured boxes of that class weighted by the points
each was fitted to (a close, full view outweighs a far glimpse; a box of another class was
completed to that class's size). Every box of a vehicle track is then
resized about its corner nearest the sensor, the part of the object the LiDAR saw, and every
box of a person track about its centre (a person's box holds the swing of arms and legs
around the points: a walker boxed a cyclist for a few frames, resized about the corner, was
set off 0.3-0.5 m); the bottom stays. On the 9 synthetic scenes, about the centre instead of
the corner: operations per object in the camera's view 3.124 -> 3.051, over the whole scan
5.481 -> 5.424.

Boxes a person made (any source but the machine's) are never changed. A box's machine
original is kept in its ``extra["online"]``, and the consensus is always computed from the
originals, so running it again (a resumed run) gives the same labels.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, replace

import numpy as np

from latte_ros.boxfit import RIGID_CLASSES, SIZE_STD, TYPICAL_SIZE
from latte_ros.geometry import Box3D, resized_about_centre, resized_about_near_corner
from latte_ros.labels import LabelRecord
from latte_ros.tracking import MACHINE_SOURCES

TRACKER_SOURCES = ("tracker", "predicted")  # the tracker's own boxes: measured, coasting
ONLINE_KEY = "online"


@dataclass(frozen=True)
class ConsensusConfig:
    size: bool = True
    cls: bool = True
    sensor_xy: tuple[float, float] = (0.0, 0.0)  # where the LiDAR is in each box's frame, m
    unknown_points_weight: float = 1.0           # a measured box whose point count is not known
    # a track whose consensus length or width is more than this many of its class's std above
    # the typical size is taken for a merge with a neighbour: its boxes keep their own sizes
    max_size_std: float = 2.0
    # a track measured in fewer frames than this by anything but its own re-fits is dropped:
    # one proposal followed by re-fits of its own prediction is what a false proposal on a
    # hedge or a patch of ground becomes (on the 9 synthetic scenes such tracks gave 36 false
    # boxes and 1 true one); 0 keeps every track
    min_confirmed_frames: int = 2
    # a pedestrian track whose median speed (m/s, world frame) is above this is a rider whose
    # bicycle the scan barely shows (far off, or behind a parked car): a cyclist's box. Only
    # where the tracks were tracked in a world frame (``world_frame``): in a moving sensor's
    # frame a walker's speed holds the sensor's
    rider_min_speed_mps: float = 3.0
    world_frame: bool = True
    rider_min_frames: int = 5  # measured frames with a speed, to tell


@dataclass(frozen=True)
class TrackShape:
    cls: str
    size_lwh: tuple[float, float, float] | None  # None: keep each box's own size
    about_centre: bool = False  # resized about the box's centre (a person's), not its corner nearest the sensor


def online(record: LabelRecord) -> LabelRecord:
    """The record as the tracker made it (before any consensus)."""
    original = record.extra.get(ONLINE_KEY)
    if not original:
        return record
    box = record.box
    restored = Box3D(tuple(original["center"]), tuple(original["size"]), float(original["yaw"]),
                     box.frame_id if box is not None else "")
    extra = {k: v for k, v in record.extra.items() if k != ONLINE_KEY}
    return replace(record, cls=str(original["class"]), box=restored, extra=extra)


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, 0.5 * cumulative[-1])])


def track_shapes(records: list[LabelRecord], config: ConsensusConfig = ConsensusConfig()) -> dict[int, TrackShape]:
    """Per track id, its class and size; ``records``: machine-made, online originals."""
    by_track: dict[int, list[LabelRecord]] = defaultdict(list)
    for record in records:
        if record.track_id >= 0 and record.box is not None and record.source in TRACKER_SOURCES:
            by_track[record.track_id].append(record)
    shapes = {}
    for track_id, members in by_track.items():
        measured = [r for r in members if r.source == "tracker"] or members
        votes = Counter(r.cls for r in measured)
        cls = votes.most_common(1)[0][0]
        # a box of another class was completed to that class's size where its object was not
        # seen (a tall car's frames as a van: 2.2 m high), so only the majority's boxes size it
        size = _median_size([r for r in measured if r.cls == cls], config) if config.size else None
        if cls == "Pedestrian" and _rides(measured, config):
            length, width, _ = TYPICAL_SIZE["Cyclist"]  # about its centre: the rider sits mid-bicycle
            shapes[track_id] = TrackShape("Cyclist", (length, width, size[2]) if size else None, about_centre=True)
            continue
        if size is not None and not _plausible(cls, size, config.max_size_std):
            size = None
        shapes[track_id] = TrackShape(cls, size, about_centre=cls not in RIGID_CLASSES)
    return shapes


def _median_size(measured: list[LabelRecord], config: ConsensusConfig) -> tuple[float, float, float]:
    """Per dimension, the median of the boxes' sizes weighted by the points each was fitted to."""
    sizes = np.array([r.box.size for r in measured])
    weights = np.array([float(r.extra.get("num_points") or config.unknown_points_weight) for r in measured])
    return tuple(_weighted_median(sizes[:, k], weights) for k in range(3))


def _rides(measured: list[LabelRecord], config: ConsensusConfig) -> bool:
    """Whether a pedestrian track moves faster than a walker or a jogger goes: a rider whose
    bicycle the scan barely shows (far off, or behind a parked car). On the 9 synthetic
    scenes: turn's cyclist 37-45 m off, boxed a pedestrian in 18 frames, whole scan
    operations per object 5.590 -> 5.481 (turn's cyclists 2.10 -> 1.12 each)."""
    speeds = [float(r.extra["speed_mps"]) for r in measured if r.extra.get("speed_mps") is not None]
    return (config.world_frame and len(speeds) >= config.rider_min_frames
            and float(np.median(speeds)) > config.rider_min_speed_mps)


def _plausible(cls: str, size_lwh: tuple[float, float, float], max_std: float) -> bool:
    if cls not in TYPICAL_SIZE or cls not in SIZE_STD:
        return True
    return all(size <= typical + max_std * std
               for size, typical, std in zip(size_lwh[:2], TYPICAL_SIZE[cls][:2], SIZE_STD[cls][:2]))


def _same_kind(a: str, b: str) -> bool:
    return (a in RIGID_CLASSES) == (b in RIGID_CLASSES)


def apply_consensus(records_by_frame: dict[int, list[LabelRecord]],
                    config: ConsensusConfig = ConsensusConfig()) -> dict[int, list[LabelRecord]]:
    """Every frame's records with each machine track's consensus class and size, without the
    boxes of tracks too weakly confirmed (``weak_tracks``)."""
    originals = {frame: [online(r) for r in records] for frame, records in records_by_frame.items()}
    every = [r for records in originals.values() for r in records]
    shapes = track_shapes(every, config)
    weak = weak_tracks(every, config.min_confirmed_frames)
    return {frame: [_consolidated(r, shapes.get(r.track_id), config) for r in records
                    if not (r.track_id in weak and r.source in TRACKER_SOURCES)]
            for frame, records in originals.items()}


def weak_tracks(records: list[LabelRecord], min_confirmed_frames: int) -> set[int]:
    """Ids of the machine tracks measured in fewer than ``min_confirmed_frames`` frames by
    anything but their own re-fits (the tracker's ``measured_by``); a track whose boxes do not
    say (older label files), or that a person's box or click measured, is kept."""
    confirmed: Counter = Counter()
    told, human = set(), set()
    for record in records:
        if record.track_id < 0:
            continue
        if record.source not in TRACKER_SOURCES:
            human.add(record.track_id)
        measured_by = record.extra.get("measured_by")
        if record.source == "tracker" and measured_by is not None:
            told.add(record.track_id)
            confirmed[record.track_id] += measured_by != "refit"
            if measured_by not in MACHINE_SOURCES:
                human.add(record.track_id)  # measured by a click or a correction
    return {t for t in told - human if confirmed[t] < min_confirmed_frames}


def _consolidated(record: LabelRecord, shape: TrackShape | None, config: ConsensusConfig) -> LabelRecord:
    if shape is None or record.source not in TRACKER_SOURCES or record.box is None:
        return record
    cls = shape.cls if config.cls and _same_kind(shape.cls, record.cls) else record.cls
    box = record.box
    if shape.size_lwh is not None and not np.allclose(shape.size_lwh, box.size, rtol=0.0, atol=1e-6):
        box = (resized_about_centre(box, shape.size_lwh) if shape.about_centre
               else resized_about_near_corner(box, shape.size_lwh, config.sensor_xy))
    if cls != record.cls and not _plausible(cls, box.size, config.max_size_std):
        cls = record.cls  # an 8 m box the track's majority calls a car stays the truck it looks like
    if cls == record.cls and box == record.box:
        return record
    original = {"class": record.cls, "center": list(record.box.center), "size": list(record.box.size),
                "yaw": record.box.yaw}
    return replace(record, cls=cls, box=box, extra={**record.extra, ONLINE_KEY: original})
