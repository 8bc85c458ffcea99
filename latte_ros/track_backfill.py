"""Offline: carry each track back over the frames before the tracker first saw it.

Online, a track starts at the first frame the image model proposed its object; in the
frames before, the object was often there already (a pedestrian the model missed at 30 m,
a car still half hidden), but nothing was proposed. Once a run is labelled, each track
measured in at least ``min_track_frames`` frames is predicted backwards from its first two
boxes, at constant velocity in the cloud's frame, and re-fitted on that earlier frame's points (as
the tracker re-fits a coasting track: ``tracking_refit``). It goes on, frame by frame, while
the re-fit finds the object's points and lands on no other box, up to ``max_frames``.

Short tracks are left alone: a false track carried back would only be more false boxes.
Added boxes have source ``backfill``; they are derived again from the other labels on
every run, so a resumed run gives the same result.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from latte_ros.boxfit import RIGID_CLASSES
from latte_ros.geometry import Box3D, bev_iou, resized_about_near_corner
from latte_ros.ground import GroundConfig
from latte_ros.labels import LabelRecord
from latte_ros.oneclick import PreparedFrame, prepare
from latte_ros.tracking_refit import RefitConfig, refit_uncovered

BACKFILL_SOURCE = "backfill"


@dataclass(frozen=True)
class BackfillConfig:
    # at most this many frames before a track's first box. The re-fit stops by itself where
    # the object's points end or another box stands; the cap bounds the drift of a false
    # track. 9 synthetic scenes, ops per object in view and over the whole scan: 5 frames
    # 3.209 and 8.799, 10: 3.154 and 7.899, 15: 3.124 and 7.737, 30: 3.124 and 7.689 (a
    # person the LiDAR proposed was then reported only 0.8 s after it started to move; now
    # 0.5 s). Without the LiDAR's person candidates, 5 -> 15: 3.243 -> 3.273 and 14.133 -> 13.854.
    max_frames: int = 15
    # tracks measured in fewer frames are not carried back. The frames a track was measured
    # in before it was reported count (``extra.hits`` of its first box): a walker the LiDAR
    # proposed is reported only once it has moved for 0.5 s, maybe 3 frames before a run
    # ends, and is no more likely false for that (9 synthetic scenes, whole scan 4.542 ->
    # 4.355 operations per object; nothing worse)
    min_track_frames: int = 5
    max_overlap_iou: float = 0.1  # a re-fit overlapping another box (BEV) is that object's
    near_m: float = 2.0          # a re-fit within this of another box of the frame is not made
    # a vehicle's carried box keeps its track's size (9 synthetic scenes, whole scan 4.997 ->
    # 4.965 operations per object: a truck's carried boxes had grown 0.7 m wide)
    keep_vehicle_size: bool = True
    refit: RefitConfig = field(default_factory=RefitConfig)

    def with_ground(self, ground: GroundConfig) -> "BackfillConfig":
        """This config with its re-fits' ground segmentation set (the graph's)."""
        oneclick = replace(self.refit.oneclick, ground=ground)
        return replace(self, refit=replace(self.refit, oneclick=oneclick))


def without_backfill(records_by_frame: dict[int, list[LabelRecord]]) -> dict[int, list[LabelRecord]]:
    return {frame: [r for r in records if r.source != BACKFILL_SOURCE] for frame, records in records_by_frame.items()}


def needed_frames(records_by_frame: dict[int, list[LabelRecord]], config: BackfillConfig = BackfillConfig()) -> set[int]:
    """The frames whose points a backfill may ask for."""
    return {first - k for first in _starts(records_by_frame, config).values()
            for k in range(1, config.max_frames + 1) if first - k in records_by_frame}


def _starts(records_by_frame, config: BackfillConfig) -> dict[int, int]:
    """Track id -> its first frame, for tracks measured long enough to carry back."""
    frames_of: dict[int, list[int]] = defaultdict(list)
    measured_before: dict[int, int] = {}
    for frame in sorted(records_by_frame):
        for record in records_by_frame[frame]:
            if record.track_id >= 0 and record.box is not None and record.source != BACKFILL_SOURCE:
                frames_of[record.track_id].append(frame)
                measured_before.setdefault(record.track_id, max(int(record.extra.get("hits", 1)) - 1, 0))
    return {track: frames[0] for track, frames in frames_of.items()
            if len(frames) + measured_before[track] >= config.min_track_frames and frames[0] + 1 in frames}


def backfill(records_by_frame: dict[int, list[LabelRecord]], points_of: Callable[[int], np.ndarray | None],
             config: BackfillConfig = BackfillConfig(), stamps: dict[int, int] | None = None
             ) -> dict[int, list[LabelRecord]]:
    """``records_by_frame`` plus the boxes carried back; ``points_of(frame)``: that frame's
    (N, 3) points in the cloud's frame (non-finite ones are dropped, as ``prepare`` does), or
    None when they cannot be had; ``stamps``:
    each frame's stamp (ns), for the added boxes."""
    out = without_backfill(records_by_frame)
    prepared: dict[int, PreparedFrame | None] = {}
    for track_id, first in sorted(_starts(out, config).items()):
        later = {r.track_id: r for r in out[first + 1]}[track_id]
        anchor = next(r for r in out[first] if r.track_id == track_id)
        step = np.subtract(later.box.center, anchor.box.center)
        for frame in range(first - 1, first - 1 - config.max_frames, -1):
            if frame not in out:
                break  # before the run, or a frame that could not be read
            if frame not in prepared:
                points = points_of(frame)
                prepared[frame] = prepare(points, config.refit.oneclick) if points is not None and len(points) else None
            carried = _carried(anchor, step, prepared[frame], out[frame], frame, int((stamps or {}).get(frame, 0)),
                               config)
            if carried is None:
                break
            out[frame].append(carried)
            anchor = carried  # the velocity stays the measured one: a re-fit's wobble does not steer it
    return out


def _carried(anchor: LabelRecord, step: np.ndarray, scan: PreparedFrame | None, others: list[LabelRecord],
             frame: int, stamp_ns: int, config: BackfillConfig) -> LabelRecord | None:
    """The anchor's box one ``step`` (m) back, re-fitted on ``scan``, or None."""
    if scan is None:
        return None
    guess = replace(anchor, box=Box3D(tuple(np.subtract(anchor.box.center, step)), anchor.box.size, anchor.box.yaw,
                                      anchor.box.frame_id))
    fitted = refit_uncovered([guess], scan.nonground_xyz, others, config.near_m, config.refit, scan.ground)
    if not fitted or any(bev_iou(fitted[0].box, other.box) > config.max_overlap_iou for other in others):
        return None
    box = fitted[0].box
    if anchor.cls in RIGID_CLASSES and config.keep_vehicle_size:
        # a re-fit grows to hold all the region took in (the ground, a neighbour); the track's
        # size stands, about the corner the LiDAR saw (as the tracker takes a re-fit)
        box = resized_about_near_corner(box, anchor.box.size, scan.sight.sensor_xyz[:2])
    extra = {"num_points": int(fitted[0].extra.get("num_points", 0))}
    if anchor.extra.get("lidar_only"):
        extra["lidar_only"] = True  # carried back from a track no camera has seen
    return LabelRecord(frame, anchor.cls, Box3D(box.center, box.size, box.yaw, anchor.box.frame_id),
                       anchor.track_id, anchor.score, BACKFILL_SOURCE, stamp_ns=stamp_ns, extra=extra)
