"""A person's corrections of some frames (keyframes) carried to the machine's boxes of the
frames between them, track by track: what a team corrects at 2 frames a second then holds at
the LiDAR's 10.

For a machine box of track T in a frame that was not corrected, the nearest corrected frames
before and after it that had T's box decide:
- both deleted it (or the only one there is did): the box is deleted too (a false track);
- else the nearest one that kept it gives what the person changed there: the class; the size,
  for a vehicle or a cyclist (one size throughout: a walker's box follows the stride), resized
  about the box's corner nearest the sensor (the part the LiDAR saw); the heading, where the
  person turned the box about (the machine took its rear for its front, which a track keeps).
  A box the person left as it was changes nothing between: it tells nothing new.
An object the person drew in two keyframes in a row, where the machine had no box of it, gets
a box in each frame between, interpolated (centre and heading; the size of the nearer
keyframe), unless a box there already covers it. In the LiDAR's frame, a straight line between
keyframes half a second apart is off by millimetres for a turning ego (20 m out at 6 deg/s).
A person's moves are not carried: the machine's position errors change from frame to frame
(carrying them took the 9 synthetic scenes' operations per object between keyframes from 1.62
to 2.73). Boxes a person made (``correction``, ``click``, ...) and the frames the person
corrected are left as they are.
"""

from __future__ import annotations

from bisect import bisect_left
from dataclasses import dataclass, replace

import numpy as np

from latte_ros.boxfit import RIGID_CLASSES
from latte_ros.geometry import Box3D, bev_iou, resized_about_near_corner, wrap_angle
from latte_ros.labels import LabelRecord, record_to_dict
from latte_ros.track_backfill import BACKFILL_SOURCE
from latte_ros.track_consensus import TRACKER_SOURCES
from latte_ros.tracking import MACHINE_SOURCES

MACHINE_MADE = TRACKER_SOURCES + MACHINE_SOURCES + (BACKFILL_SOURCE,)  # every box no person made
ONE_SIZE_CLASSES = RIGID_CLASSES + ("Cyclist",)
TURNED_ABOUT_RAD = np.radians(150.0)
INTERPOLATED_SOURCE = "interpolated"
COVERED_IOU = 0.3  # a box between that overlaps an interpolated one this much is the same object


@dataclass(frozen=True)
class Outcome:
    """What a person did to a machine box of a keyframe: deleted it (``record`` None), or
    left or made it ``record``; ``machine`` is the box as it was."""

    machine: LabelRecord
    record: LabelRecord | None

    @property
    def reclassed(self) -> bool:
        return self.record.cls != self.machine.cls

    @property
    def resized(self) -> bool:
        return not np.allclose(self.record.box.size, self.machine.box.size)

    @property
    def turned_about(self) -> bool:
        """The person reversed the box's heading."""
        return abs(wrap_angle(self.record.box.yaw - self.machine.box.yaw)) > TURNED_ABOUT_RAD


@dataclass
class SpreadCounts:
    deleted: int = 0
    reclassed: int = 0
    resized: int = 0
    turned: int = 0
    interpolated: int = 0


def outcomes(before: dict[int, list[LabelRecord]], after: dict[int, list[LabelRecord]]) -> dict[int, dict[int, Outcome]]:
    """track id -> keyframe -> what the person did to that track's machine box there."""
    out: dict[int, dict[int, Outcome]] = {}
    for frame, records in after.items():
        by_track = {r.track_id: r for r in records}
        for machine in before.get(frame, []):
            if machine.track_id >= 0 and machine.box is not None and machine.source in MACHINE_MADE:
                out.setdefault(machine.track_id, {})[frame] = Outcome(machine, by_track.get(machine.track_id))
    return out


def _neighbours(keyframes: list[int], frame: int) -> list[int]:
    k = bisect_left(keyframes, frame)
    return [keyframes[j] for j in (k - 1, k) if 0 <= j < len(keyframes)]


def spread_record(record: LabelRecord, frame: int, by_keyframe: dict[int, Outcome],
                  sensor_xy: tuple[float, float], counts: SpreadCounts) -> LabelRecord | None:
    """``record`` (track T's machine box in an uncorrected ``frame``) as T's corrections in
    the keyframes ``by_keyframe`` make it; None: deleted."""
    near = _neighbours(sorted(by_keyframe), frame)
    if not near or all(by_keyframe[k].record is None for k in near):
        counts.deleted += bool(near)
        return None if near else record
    kept = sorted((k for k in near if by_keyframe[k].record is not None), key=lambda k: abs(k - frame))
    nearest = by_keyframe[kept[0]]
    # what the person changed there is carried; a box left as it was tells nothing new
    box, cls = record.box, nearest.record.cls if nearest.reclassed else record.cls
    if nearest.turned_about:
        box = Box3D(box.center, box.size, wrap_angle(box.yaw + np.pi), box.frame_id)
        counts.turned += 1
    if cls in ONE_SIZE_CLASSES and nearest.resized and not np.allclose(box.size, nearest.record.box.size):
        box = resized_about_near_corner(box, nearest.record.box.size, sensor_xy)
        counts.resized += 1
    counts.reclassed += cls != record.cls
    if box == record.box and cls == record.cls:
        return record
    spread = {"from_keyframe": kept[0], "machine": record_to_dict(record, with_extra=False)}
    return replace(record, cls=cls, box=box, extra={**record.extra, "spread": spread})


def spread_corrections(before: dict[int, list[LabelRecord]], after: dict[int, list[LabelRecord]],
                       sensor_xy: tuple[float, float] = (0.0, 0.0), stamps: dict[int, int] | None = None
                       ) -> tuple[dict[int, list[LabelRecord]], SpreadCounts]:
    """The frames of ``before`` (the machine's labels) that ``after`` (the corrected keyframes)
    lacks, with the keyframes' corrections carried over (``stamps``: frame -> its stamp, for
    the boxes made); (frame -> records of the frames that changed, counts). Boxes an earlier
    spread interpolated are made again from these keyframes."""
    by_track, drawn, keyframes = outcomes(before, after), drawn_tracks(before, after), sorted(after)
    counts = SpreadCounts()
    changed: dict[int, list[LabelRecord]] = {}
    for frame in sorted(set(before) - set(after)):
        records = []
        for record in (r for r in before[frame] if r.source != INTERPOLATED_SOURCE):
            keyed = by_track.get(record.track_id) if record.source in MACHINE_MADE and record.box is not None else None
            records.append(spread_record(record, frame, keyed, sensor_xy, counts) if keyed else record)
        records = [r for r in records if r is not None]
        records += _interpolated(frame, (stamps or {}).get(frame, 0), records, drawn, keyframes, counts)
        if records != before[frame] or len(records) != len(before[frame]):
            changed[frame] = records
    return changed, counts


def drawn_tracks(before: dict[int, list[LabelRecord]], after: dict[int, list[LabelRecord]]) -> dict[int, dict[int, LabelRecord]]:
    """track id -> keyframe -> the box a person drew there, of an object the machine had no box of."""
    out: dict[int, dict[int, LabelRecord]] = {}
    for frame, records in after.items():
        machine = {r.track_id for r in before.get(frame, []) if r.source in MACHINE_MADE}
        for record in records:
            if record.track_id >= 0 and record.box is not None and record.source not in MACHINE_MADE \
                    and record.track_id not in machine:
                out.setdefault(record.track_id, {})[frame] = record
    return out


def _interpolated(frame: int, stamp_ns: int, records: list[LabelRecord], drawn: dict[int, dict[int, LabelRecord]],
                  keyframes: list[int], counts: SpreadCounts) -> list[LabelRecord]:
    """Boxes in ``frame`` of the objects drawn in both keyframes around it, where none of
    ``records`` has them or covers them."""
    near = _neighbours(keyframes, frame)
    if len(near) != 2:
        return []
    first, last = near
    share = (frame - first) / (last - first)
    out = []
    for track_id, by_keyframe in drawn.items():
        if first not in by_keyframe or last not in by_keyframe or any(r.track_id == track_id for r in records):
            continue
        a, b = by_keyframe[first], by_keyframe[last]
        center = tuple(float(x + share * (y - x)) for x, y in zip(a.box.center, b.box.center))
        yaw = wrap_angle(a.box.yaw + share * wrap_angle(b.box.yaw - a.box.yaw))
        box = Box3D(center, (a if share <= 0.5 else b).box.size, yaw, a.box.frame_id)
        if any(r.box is not None and bev_iou(r.box, box) > COVERED_IOU for r in records + out):
            continue
        cls = (a if share <= 0.5 else b).cls
        out.append(LabelRecord(frame, cls, box, track_id=track_id, score=1.0, source=INTERPOLATED_SOURCE,
                               stamp_ns=stamp_ns,
                               extra={"between_keyframes": [first, last]}))
        counts.interpolated += 1
    return out
