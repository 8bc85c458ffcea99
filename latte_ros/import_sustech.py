"""Labels a person corrected in SUSTechPOINTS, back into a run's label files (the inverse of
``export_sustech``), with what the person changed counted.

A box that comes back as it was exported keeps its record (source, score, ``extra``); a box
moved, resized, turned or re-classed, and a box the person drew, becomes a ``correction``,
the source the tracker gives a person's corrections; a box the person deleted is gone. The
tool's pitch and roll (its fit on a slope) are dropped: a label here is upright, yaw only.
Every label file is read and checked before any is written, so a malformed one changes
nothing. The run is then marked corrected (``corrected.json``): ``prelabel`` run again on it
does not redo its track consensus and backfill, which would undo a person's deletions.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from latte_ros.geometry import Box3D, wrap_angle
from latte_ros.label_spread import SpreadCounts, spread_corrections
from latte_ros.labels import LabelRecord, record_to_dict
from latte_ros.recording import LabelStore

CORRECTION_SOURCE = "correction"
SAME_M = 1e-4  # a box within this of its export (and its yaw within SAME_RAD) came back unchanged
SAME_RAD = 1e-4
UPRIGHT_RAD = math.radians(1.0)


class CorrectionsError(ValueError):
    """A label file that cannot be read back; nothing was written."""


@dataclass
class ImportResult:
    frames: int = 0
    kept: int = 0
    changed: int = 0
    reclassed: int = 0  # of the changed: a class changed
    added: int = 0
    deleted: int = 0
    tilted: int = 0  # boxes whose pitch or roll (> 1 deg) was dropped
    missing: list[int] = field(default_factory=list)  # done frames with no label file (not exported)
    scenes: list[str] = field(default_factory=list)
    spread: SpreadCounts | None = None  # the corrections carried to the frames with no label file

    @property
    def boxes_before(self) -> int:
        return self.kept + self.changed + self.deleted


def _number(obj: dict, *keys: str) -> float:
    value = obj
    for key in keys:
        if not isinstance(value, dict) or key not in value:
            raise ValueError(f"missing {'.'.join(keys)}")
        value = value[key]
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{'.'.join(keys)} is {value!r}")
    return number


def record_from_sustech(obj: dict, frame: int, track_id: int, frame_id: str = "") -> tuple[LabelRecord, bool]:
    """A SUSTechPOINTS label object as a record (source ``correction``; ``frame_id``: the
    box's frame), and whether the person tilted it (pitch or roll over 1 deg)."""
    center = tuple(_number(obj, "psr", "position", a) for a in "xyz")
    size = tuple(_number(obj, "psr", "scale", a) for a in "xyz")
    if min(size) <= 0:
        raise ValueError(f"scale {size} is not a box")
    tilt = max(abs(_number(obj, "psr", "rotation", a)) if "rotation" in obj["psr"] and a in obj["psr"]["rotation"]
               else 0.0 for a in "xy")
    box = Box3D(center, size, wrap_angle(_number(obj, "psr", "rotation", "z")), frame_id)
    cls = str(obj.get("obj_type") or "").strip()
    if not cls:
        raise ValueError("obj_type is empty")
    return LabelRecord(frame, cls, box, track_id=track_id, source=CORRECTION_SOURCE), tilt > UPRIGHT_RAD


def _unchanged(a: LabelRecord, b: LabelRecord) -> bool:
    return (a.cls == b.cls and all(abs(x - y) <= SAME_M for x, y in zip(a.box.center + a.box.size, b.box.center + b.box.size))
            and abs(wrap_angle(a.box.yaw - b.box.yaw)) <= SAME_RAD)


def scene_label_files(target: Path, scene: str) -> dict[str, Path]:
    """Frame name -> its label file, in the scene export wrote or in the scenes it split the
    run into (``scene_000``, ...; a source of unrelated snapshots: ``scene_<frame name>``)."""
    folders = [target / scene] + sorted(p for p in target.glob(f"{scene}_*") if p.is_dir())
    files: dict[str, Path] = {}
    for folder in folders:
        for path in sorted((folder / "label").glob("*.json")):
            files.setdefault(path.stem, path)
    return files


class _TrackIds:
    """Track ids of the boxes a person drew. A numeric obj_id is the object's track, as in the
    tool (a box copied to a frame the machine missed it in keeps its track); other names
    ("car7") get a new id each, the same across frames; a box without one gets its own."""

    def __init__(self, store: LabelStore, records: dict[int, list[LabelRecord]]) -> None:
        self.next = max([store.max_track_id, *(r.track_id for rs in records.values() for r in rs)]) + 1
        self.named: dict[str, int] = {}

    def of(self, obj_id: str, taken: set[int]) -> int:
        """The id for ``obj_id`` in a frame where ``taken`` ids are used already."""
        if obj_id.isdigit() and int(obj_id) not in taken:
            self.next = max(self.next, int(obj_id) + 1)
            return int(obj_id)
        if obj_id and not obj_id.isdigit() and self.named.get(obj_id, -1) not in taken | {-1}:
            return self.named[obj_id]
        track, self.next = self.next, self.next + 1
        if obj_id and not obj_id.isdigit() and obj_id not in self.named:
            self.named[obj_id] = track
        return track


def _obj_id(obj: dict) -> str:
    """The tool's object id as text ("" for none: null, missing, blank)."""
    value = obj.get("obj_id")
    return "" if value is None else str(value).strip()


def _frame_records(objects, frame: int, stamp_ns: int, before: list[LabelRecord], ids: _TrackIds,
                   result: ImportResult) -> list[LabelRecord]:
    left = {id(r): r for r in before if r.box is not None}
    frame_id = next((r.box.frame_id for r in left.values() if r.box.frame_id), "")
    objects = [(_obj_id(obj), obj) for obj in objects]
    matches = {}
    for k, (obj_id, _) in enumerate(objects):  # first, the boxes that came back under their track's id
        match = next((r for r in left.values() if obj_id and str(r.track_id) == obj_id), None)
        if match is not None:
            matches[k] = left.pop(id(match))
    taken = {r.track_id for r in matches.values()}
    out = []
    for k, (obj_id, obj) in enumerate(objects):
        match = matches.get(k)
        track_id = match.track_id if match else ids.of(obj_id, taken)
        taken.add(track_id)
        record, tilted = record_from_sustech(obj, frame, track_id, frame_id)
        record = replace(record, stamp_ns=stamp_ns)
        result.tilted += tilted
        if match is not None:
            if _unchanged(record, match):
                out.append(match)
                result.kept += 1
                continue
            result.changed += 1
            result.reclassed += record.cls != match.cls
            # what was proposed, for the team's statistics
            record = replace(record, extra={"machine": record_to_dict(match, with_extra=False)})
        else:
            result.added += 1
        out.append(record)
    result.deleted += len(left)
    return out


def import_sustechpoints(store: LabelStore, target: str | Path, scene: str, spread: bool = True) -> ImportResult:
    """Read every done frame's label file under ``target`` (as export wrote them), carry the
    corrections to the frames export left out (``--every``; ``label_spread``) unless not
    ``spread``, then rewrite the label files of the frames that changed, the KITTI tracking
    file and the labels bag; returns what the person changed."""
    target = Path(target)
    current = store.by_frame()
    ids = _TrackIds(store, current)
    result = ImportResult()
    corrected: dict[int, list[LabelRecord]] = {}
    files = scene_label_files(target, scene)
    for frame in sorted(current):
        path = files.get(store.stem(frame))
        if path is None:
            result.missing.append(frame)
            continue
        try:
            objects = json.loads(path.read_text())
            if isinstance(objects, dict):  # newer versions wrap the list: {"objs": [...], ...}
                objects = objects.get("objs", [])
            if not isinstance(objects, list) or not all(isinstance(o, dict) for o in objects):
                raise ValueError("expected a list of label objects")
            corrected[frame] = _frame_records(objects, frame, store.done[frame], current[frame], ids, result)
        except (ValueError, TypeError) as error:
            raise CorrectionsError(f"{path}: {error}; nothing was imported") from error
        scene_name = path.parent.parent.name
        if scene_name not in result.scenes:
            result.scenes.append(scene_name)
    if not corrected:
        scenes = sorted(p.parent.name for p in target.glob("*/label") if p.is_dir())
        raise CorrectionsError(f"no label file of {store.root}'s frames under {target} (scene {scene!r}; "
                               f"scenes there: {', '.join(scenes) or 'none'}; name one with --scene)")
    result.frames = len(corrected)
    if spread and result.missing:
        carried, result.spread = spread_corrections(current, corrected, store.sensor_xy, store.done)
        corrected.update(carried)
    for frame, records in corrected.items():
        if records != current[frame] or len(records) != len(current[frame]):
            store.write_label_files(frame, records)
    store.write_tracking()
    store.mark_corrected({"from": str(target.resolve()), **asdict(result)})
    store.write_labels_bag()
    return result

