"""Evaluation against ground truth: the simulated annotator of ``latte-ros evaluate``.

One-click mode: for every GT object of an evaluated class with at least ``min_points``
LiDAR points, the click lands on the non-ground point inside the GT box nearest (BEV) to
the box centre; the fitted box is compared with GT (BEV and 3D IoU), and the operations a
person still needs are counted with the paper's rules (see ``operations_to_fix``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from latte_ros.cluster import ClickError
from latte_ros.geometry import Box3D, bev_iou, iou_3d, yaw_difference_mod_pi
from latte_ros.labels import LabelRecord
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.occlusion import ScanView
from latte_ros.oneclick import OneClickConfig, annotate_click, prepare

EVALUATED_CLASSES = ("Car", "Van", "Truck", "Pedestrian", "Cyclist")
BASELINE_OPERATIONS = 4  # a manual box: locate, two scales, rotate


def operations_to_fix(proposal: Box3D, truth: Box3D) -> int:
    """Translate if the centre is > 0.2 m off, one scale per dimension > 10 % off, rotate if
    yaw is > 10 degrees off (modulo 180)."""
    ops = int(np.hypot(*(np.subtract(proposal.center[:2], truth.center[:2]))) > 0.2)
    ops += sum(abs(p - t) > 0.1 * t for p, t in zip(proposal.size, truth.size))
    ops += int(np.rad2deg(yaw_difference_mod_pi(proposal.yaw, truth.yaw)) > 10.0)
    return ops


@dataclass
class InstanceResult:
    frame: int
    cls: str
    bev_iou: float
    iou_3d: float
    ops: int
    seconds: float
    detected: bool
    center_error_m: float | None = None    # tracking: propagated box vs GT
    baseline_error_m: float | None = None  # tracking: constant-position baseline vs GT
    track_key: tuple | None = None         # tracking: which GT trajectory
    proposed_cls: str | None = None        # detecting modes: the matched box's class


@dataclass
class ClassSummary:
    results: list[InstanceResult] = field(default_factory=list)

    def as_dict(self) -> dict:
        r = self.results
        if not r:
            return {"instances": 0}
        bev = np.array([x.bev_iou for x in r])
        iou3 = np.array([x.iou_3d for x in r])
        return {"instances": len(r), "mean_bev_iou": float(bev.mean()), "mean_iou_3d": float(iou3.mean()),
                "iou_ge_0_7": float((bev >= 0.7).mean()), "iou_ge_0_5": float((bev >= 0.5).mean()),
                "precision": None, "recall": None,
                "ops_per_instance": float(np.mean([x.ops for x in r])),
                "seconds_per_instance": float(np.mean([x.seconds for x in r])), **self._tracking_keys(),
                **self._class_keys()}

    def _class_keys(self) -> dict:
        """Matched boxes of another class (a van boxed right but called a car): free in the
        operations count, which counts geometry, but a fix an annotator still makes."""
        named = [x for x in self.results if x.proposed_cls is not None]
        if not named:
            return {}
        return {"class_error_rate": float(np.mean([x.proposed_cls != x.cls for x in named]))}

    def _tracking_keys(self) -> dict:
        tracked = [x for x in self.results if x.center_error_m is not None]
        if not tracked:
            return {}
        error = np.array([x.center_error_m for x in tracked])
        baseline = np.array([x.baseline_error_m for x in tracked])
        return {"tracks": len({x.track_key for x in tracked}), "predictions": len(tracked),
                "pred_center_error_m": float(error.mean()), "pred_center_error_median_m": float(np.median(error)),
                "baseline_center_error_m": float(baseline.mean()),
                "error_ratio": float(error.mean() / baseline.mean()) if baseline.mean() > 0 else None}


def click_point_for(truth: Box3D, nonground_xyz: np.ndarray) -> np.ndarray | None:
    """The simulated click: the non-ground point inside the box nearest (BEV) to its centre."""
    inside = nonground_xyz[truth.contains(nonground_xyz)]
    if len(inside) == 0:
        return None
    bev = np.hypot(inside[:, 0] - truth.center[0], inside[:, 1] - truth.center[1])
    return inside[int(np.argmin(bev))]


def evaluate_click(record: LabelRecord, frame_index: int, nonground_xyz: np.ndarray, ground,
                   config: OneClickConfig = OneClickConfig(), cls: str | None = None,
                   view: ScanView | None = None) -> InstanceResult:
    """Simulate one click on a GT object and score the fitted box (a miss costs the baseline);
    ``view``: the frame's ``PreparedFrame.view``, made once per frame as the ground is."""
    click = click_point_for(record.box, nonground_xyz)
    start = time.perf_counter()
    result = None
    if click is not None:
        try:
            result = annotate_click(nonground_xyz, click, ground, config, cls=cls, view=view)
        except ClickError:
            result = None
    seconds = time.perf_counter() - start
    if result is None:
        return InstanceResult(frame_index, record.cls, 0.0, 0.0, BASELINE_OPERATIONS, seconds, False)
    return InstanceResult(frame_index, record.cls, bev_iou(result.box, record.box), iou_3d(result.box, record.box),
                          1 + operations_to_fix(result.box, record.box), seconds, True,  # the click is one op
                          proposed_cls=result.cls)


def report(mode: str, dataset_name: str, frames: int, per_class: dict[str, ClassSummary]) -> dict:
    """The JSON layout shared by every evaluation mode."""
    overall = ClassSummary([r for s in per_class.values() for r in s.results])
    return {"mode": mode, "dataset": dataset_name, "frames": frames,
            "classes": {cls: per_class[cls].as_dict() for cls in sorted(per_class)},
            "overall": overall.as_dict()}


def evaluate_oneclick(dataset, config: OneClickConfig = OneClickConfig(), max_frames: int = -1,
                      min_points: int = 10, use_gt_class: bool = False) -> dict:
    per_class: dict[str, ClassSummary] = {}
    frames = 0
    for frame in dataset:
        if 0 <= max_frames <= frames:
            break
        frames += 1
        if len(frame.points) == 0:
            continue
        prepared = prepare(xyz_array(frame.points, np.float64), config)
        for record in frame.gt:
            if record.box is None or record.cls not in EVALUATED_CLASSES:
                continue
            if record.box.contains(prepared.points_xyz).sum() < min_points:
                continue
            result = evaluate_click(record, frame.index, prepared.nonground_xyz, prepared.ground, config,
                                    cls=record.cls if use_gt_class else None, view=prepared.view)
            per_class.setdefault(record.cls, ClassSummary()).results.append(result)
    result = report("oneclick", getattr(dataset, "name", str(dataset)), frames, per_class)
    result["class_given"] = use_gt_class  # the annotator chose the class, or the box's shape guessed it
    return result


TABLE_KEYS = {
    "tracking": ("tracks", "predictions", "pred_center_error_m", "pred_center_error_median_m",
                 "baseline_center_error_m", "error_ratio", "iou_ge_0_7"),
}
DEFAULT_TABLE_KEYS = ("instances", "mean_bev_iou", "mean_iou_3d", "iou_ge_0_7", "iou_ge_0_5", "ops_per_instance",
                      "seconds_per_instance")


def format_table(report: dict) -> str:
    keys = TABLE_KEYS.get(report["mode"], DEFAULT_TABLE_KEYS)
    width = max(len(k) for k in keys) + 2
    header = f"{'class':<12}" + "".join(f"{k:>{width}}" for k in keys)
    lines = [f"{report['mode']} on {report['dataset']} ({report['frames']} frames)", header]
    rows = list(report["classes"].items()) + [("overall", report["overall"])]
    for name, values in rows:
        cells = []
        for key in keys:
            value = values.get(key)
            cells.append(f"{str(value):>{width}}" if isinstance(value, int) or value is None
                         else f"{value:>{width}.3f}")
        lines.append(f"{name:<12}" + "".join(cells))
    return "\n".join(lines)


def fusion_summary(report: dict) -> str:
    rows = [f"{cls:<12} precision {_fmt(v.get('precision'))} recall {_fmt(v.get('recall'))} "
            f"mean matched BEV IoU {_fmt(v.get('mean_matched_bev_iou'))} false proposals {v.get('false_proposals', 0)}"
            + (f" wrong class {_fmt(v['class_error_rate'])}" if "class_error_rate" in v else "")
            for cls, v in [*report["classes"].items(), ("overall", report["overall"])]]
    points = report.get("point_label_accuracy", {})
    if points.get("points_inside"):
        rows.append(f"point labels: inside GT {_fmt(points['inside_gt'])} ({points['points_inside']} points), "
                    f"outside GT {_fmt(points['outside_gt'])} ({points['points_outside']} points)")
    timing = report.get("seconds_per_frame")
    if timing:
        rows.append(f"per frame: model {timing['model_s'] * 1e3:.1f} ms, projection + labels + proposals "
                    f"{timing['fusion_s'] * 1e3:.1f} ms ({report['model']})")
    return "\n".join(rows)


def _fmt(value) -> str:
    return "  n/a" if value is None else f"{value:.3f}"
