"""Table mode of ``latte-ros evaluate``: the paper's Table I/II by a simulated annotator.

Every mode labels the same GT objects (evaluated classes, >= 10 points in view) frame by
frame and counts the person's operations (``evaluation.operations_to_fix``):
- ``baseline``: every object drawn by hand, 4 operations (locate, two scales, rotate);
- ``fusion``: the image model's proposals; a proposal is fixed, a miss drawn (4), a false
  proposal deleted (1);
- ``oneclick``: one click per object plus the fixes of its box;
- ``tracking``: the previous frame's final boxes carried by the tracker and re-fitted on the
  cloud; an object without a carried box is drawn (4), a carried box on nothing deleted (1);
- ``full``: carried boxes and fusion proposals together (proposals fill what tracks miss);
  an object neither covers gets a click (1 + fixes); false boxes are deleted.
The person's final boxes (GT) feed the tracker as corrections, as in the tool.
"""

from __future__ import annotations

import time

import numpy as np

from latte_ros.datasets.base import is_sequence
from latte_ros.evaluation import BASELINE_OPERATIONS, ClassSummary, InstanceResult, evaluate_click, report
from latte_ros.evaluation_fusion import FusionTally, _add_detection_keys, counted_gt, score_boxes
from latte_ros.fusion import label_points, project, proposals
from latte_ros.geometry import bev_iou
from latte_ros.labels import LabelRecord
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.oneclick import prepare
from latte_ros.tracking import BoxTracker, TrackerConfig
from latte_ros.tracking_refit import refit

MODES = ("baseline", "fusion", "oneclick", "tracking", "full")
DETECTING_MODES = ("fusion", "tracking", "full")  # the others propose nothing: precision/recall null


class ModeTally:
    def __init__(self) -> None:
        self.per_class: dict[str, ClassSummary] = {}
        self.tally = FusionTally()

    def result(self, mode: str, name: str, frames: int) -> dict:
        out = report(mode, name, frames, self.per_class)
        if mode in DETECTING_MODES:
            _add_detection_keys(out, self.per_class, self.tally)
        return out


def _carried(tracker: BoxTracker, stamp: int, nonground: np.ndarray, ground,
             T_world_from_lidar: np.ndarray | None) -> list[LabelRecord]:
    carried = []
    for prediction in tracker.predict(stamp, T_world_from_lidar):
        fitted = refit(prediction, nonground, ground)
        carried.append(fitted or prediction)
    return carried


def evaluate_table(dataset, model=None, max_frames: int = -1, min_points: int = 10) -> dict:
    tallies = {mode: ModeTally() for mode in MODES}
    # a KITTI object split's frames are unrelated: nothing is carried from one to the next
    config = TrackerConfig(independent_frames=not is_sequence(dataset))
    trackers = {"tracking": BoxTracker(config), "full": BoxTracker(config)}
    frames = 0
    for frame in dataset:
        if 0 <= max_frames <= frames:
            break
        if len(frame.points) == 0:
            continue
        frames += 1
        prepared = prepare(xyz_array(frame.points, np.float64))
        nonground = prepared.nonground_xyz
        gt, ignored = counted_gt(frame, prepared.points_xyz, min_points)
        for truth in gt:
            tallies["baseline"].per_class.setdefault(truth.cls, ClassSummary()).results.append(
                InstanceResult(frame.index, truth.cls, 0.0, 0.0, BASELINE_OPERATIONS, 0.0, False))
            result = evaluate_click(truth, frame.index, nonground, prepared.ground, view=prepared.view)
            tallies["oneclick"].per_class.setdefault(truth.cls, ClassSummary()).results.append(result)
        fused: list[LabelRecord] = []
        if model is not None and frame.image is not None and frame.calib is not None:
            start = time.perf_counter()
            height, width = frame.image.shape[:2]
            projection = project(nonground, frame.calib, width, height)
            fused = proposals(nonground, label_points(nonground, model(frame.image), projection), prepared.ground,
                              frame.stamp_ns, ground_xyz=prepared.ground_xyz)
            seconds = (time.perf_counter() - start) / max(len(gt), 1)
            score_boxes(frame.index, gt, ignored, fused, tallies["fusion"].per_class, tallies["fusion"].tally, seconds,
                        calib=frame.calib)
        pose = frame.extra.get("T_world_from_lidar")  # with it, tracks live in the world frame
        for mode, tracker in trackers.items():
            start = time.perf_counter()
            carried = _carried(tracker, frame.stamp_ns, nonground, prepared.ground, pose)
            if mode == "full":  # proposals fill in where no carried box is
                carried = carried + [p for p in fused if all(bev_iou(p.box, c.box) <= 0.1 for c in carried)]
            seconds = (time.perf_counter() - start) / max(len(gt), 1)
            # full mode: an object no machine box covers gets a click, not a hand-drawn box
            miss_ops = (lambda truth: BASELINE_OPERATIONS) if mode == "tracking" else (
                lambda truth: evaluate_click(truth, frame.index, nonground, prepared.ground, view=prepared.view).ops)
            score_boxes(frame.index, gt, ignored, carried, tallies[mode].per_class, tallies[mode].tally, seconds,
                        miss_ops, calib=frame.calib)
            tracker.step(frame.stamp_ns, [LabelRecord(frame.index, r.cls, r.box, source="correction",
                                                      stamp_ns=frame.stamp_ns) for r in gt], pose)
    name = getattr(dataset, "name", str(dataset))
    table = {"mode": "table", "dataset": name, "frames": frames,
             "model": getattr(model, "name", None)}
    for mode in MODES:
        if mode == "fusion" and model is None:
            table[mode] = None  # no model: fusion is off
            continue
        table[mode] = tallies[mode].result(mode, name, frames)
    return table


def format_table_modes(table: dict) -> str:
    """The paper's table: one row per mode."""
    lines = [f"table on {table['dataset']} ({table['frames']} frames; model {table['model'] or 'none'})",
             f"{'mode':<10}{'instances':>10}{'ops/inst':>10}{'IoU':>8}{'precision':>11}{'recall':>8}"
             f"{'machine s/inst':>16}"]
    for mode in MODES:
        entry = table.get(mode)
        if entry is None:
            lines.append(f"{mode:<10}{'(no model: fusion off)':>40}")
            continue
        o = entry["overall"]
        iou = _weighted_iou(entry) if mode != "baseline" else None
        lines.append(f"{mode:<10}{o.get('instances', 0):>10}{o.get('ops_per_instance', 0):>10.2f}"
                     f"{_cell(iou, 8)}{_cell(o.get('precision'), 11)}{_cell(o.get('recall'), 8)}"
                     f"{o.get('seconds_per_instance', 0):>16.4f}")
    return "\n".join(lines)


def _weighted_iou(entry: dict) -> float | None:
    """Mean BEV IoU of the machine boxes that matched (oneclick: of every click's box)."""
    if entry["mode"] == "oneclick":
        return entry["overall"].get("mean_bev_iou")
    total = count = 0.0
    for values in entry["classes"].values():
        n = values.get("instances", 0) * (values.get("recall") or 0)
        if values.get("mean_matched_bev_iou") is not None:
            total += values["mean_matched_bev_iou"] * n
            count += n
    return total / count if count else None


def _cell(value, width: int) -> str:
    return f"{'n/a':>{width}}" if value is None else f"{value:>{width}.3f}"
