"""Fusion mode of ``latte-ros evaluate``: the image model's proposals against GT.

GT objects count when at least ``min_points`` of their LiDAR points are in the camera view;
a proposal on a GT object that does not count (fewer points, another class) is ignored, and
so is one whose image box lies mostly in a KITTI DontCare region (unlabelled objects, as
KITTI's own evaluation treats them).
A proposal matches a GT object at BEV IoU >= 0.5 (Hungarian, one to one) when their classes
are compatible (COCO has no van: a Car proposal may be a Van). Per class: precision,
recall, mean IoU of matches; operations a person still needs (a matched proposal's fixes, a
missed object's manual box, a false proposal's delete). Point-label accuracy: points inside
GT boxes (grown by 0.2 m) with the right class, points outside with background.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
from scipy.optimize import linear_sum_assignment

from latte_ros.evaluation import (BASELINE_OPERATIONS, EVALUATED_CLASSES, ClassSummary, InstanceResult,
                                  operations_to_fix, report)
from latte_ros.fusion import LABEL_CLASSES, FusionConfig, label_points, project, proposals
from latte_ros.geometry import bev_iou, image_box_area, image_box_intersection, iou_3d
from latte_ros.labels import LabelRecord, image_box
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.oneclick import prepare

COMPATIBLE = {"Van": {"Van", "Car", "Truck"}, "Truck": {"Truck", "Van"}}
MATCH_IOU = 0.5
IGNORE_IOU = 0.1
IGNORE_IMAGE_SHARE = 0.5  # of a proposal's image box inside a DontCare region
POINT_MARGIN_M = 0.2


def compatible(gt_cls: str, proposal_cls: str) -> bool:
    return proposal_cls in COMPATIBLE.get(gt_cls, {gt_cls})


def match(gt_boxes: list, proposal_records: list) -> list[tuple[int, int, float]]:
    """(gt index, proposal index, BEV IoU) pairs, one to one, IoU >= MATCH_IOU, compatible."""
    if not gt_boxes or not proposal_records:
        return []
    iou = np.array([[bev_iou(p.box, g.box) if compatible(g.cls, p.cls) else 0.0 for p in proposal_records]
                    for g in gt_boxes])
    rows, cols = linear_sum_assignment(-iou)
    return [(r, c, float(iou[r, c])) for r, c in zip(rows, cols) if iou[r, c] >= MATCH_IOU]


class FusionTally:
    """Counts across frames for precision/recall and point-label accuracy."""

    def __init__(self) -> None:
        self.false: dict[str, int] = {}
        self.inside_right = self.inside_total = self.outside_right = self.outside_total = 0

    def add_points(self, point_label: np.ndarray, visible: np.ndarray, gt_records: list, nonground_xyz) -> None:
        inside_any = np.zeros(len(nonground_xyz), dtype=bool)
        for record in gt_records:
            # a GT box drawn tight on the surface leaves half its face points outside by range noise
            inside = record.box.contains(nonground_xyz, margin_m=POINT_MARGIN_M) & visible
            inside_any |= inside
            names = np.array(("",) + LABEL_CLASSES)[point_label[inside]]
            self.inside_right += int(sum(compatible(record.cls, n) for n in names))
            self.inside_total += int(inside.sum())
        outside = visible & ~inside_any
        self.outside_right += int((point_label[outside] == 0).sum())
        self.outside_total += int(outside.sum())


def counted_gt(frame, points_xyz: np.ndarray, min_points: int = 10, min_depth_m: float = 0.5,
               full_scan: bool = False):
    """(GT records that count: evaluated class, >= min_points points in the camera view when
    there is a camera (``full_scan``: in the whole cloud, as a team labelling all around
    counts them), else in the cloud; the other GT records, whose proposals are ignored:
    boxes that do not count, and DontCare image regions)."""
    if frame.image is not None and frame.calib is not None and not full_scan:
        height, width = frame.image.shape[:2]
        seen = project(points_xyz, frame.calib, width, height, min_depth_m).visible
    else:
        seen = np.ones(len(points_xyz), dtype=bool)
    counts = [r.box is not None and r.cls in EVALUATED_CLASSES
              and (r.box.contains(points_xyz) & seen).sum() >= min_points for r in frame.gt]
    return ([r for r, keep in zip(frame.gt, counts) if keep],
            [r for r, keep in zip(frame.gt, counts) if not keep and (r.box is not None or r.bbox_2d is not None)])


def _ignored(proposal: LabelRecord, ignored: list, calib) -> bool:
    """On a GT box that does not count, or mostly inside a DontCare image region."""
    if any(r.box is not None and bev_iou(proposal.box, r.box) > IGNORE_IOU for r in ignored):
        return True
    regions = [r.bbox_2d for r in ignored if r.box is None and r.bbox_2d is not None]
    seen = image_box(proposal.box, calib) if regions and calib is not None else None
    if seen is None:
        return False
    area = image_box_area(seen)
    return area > 0 and any(image_box_intersection(seen, region) >= IGNORE_IMAGE_SHARE * area for region in regions)


def _outside(proposal: LabelRecord, calib, view_size: tuple[int, int] | None) -> bool:
    """Whether a box's centre lies outside the camera's view (``view_size``: the image's)."""
    if view_size is None or calib is None:
        return False
    return not bool(project(np.array([proposal.box.center]), calib, *view_size).visible[0])


def score_boxes(frame_index: int, gt: list, ignored: list, boxes: list, per_class: dict[str, ClassSummary],
                tally: FusionTally, seconds_per_box: float = 0.0,
                miss_ops: Callable[[LabelRecord], int] = lambda truth: BASELINE_OPERATIONS, calib=None,
                view_size: tuple[int, int] | None = None) -> None:
    """Match one frame's machine boxes to its GT and add the results (a miss costs
    ``miss_ops``, by default a manual box; a false box a delete; boxes on ignored GT count
    neither way; ``calib`` places boxes in the image for DontCare regions). ``view_size``:
    the image's (width, height) where GT counts in the camera's view alone, so a box
    outside it, where nothing is counted, counts neither way either."""
    pairs = match(gt, boxes)
    matched_gt = {g: (p, iou) for g, p, iou in pairs}
    matched_boxes = {p for _, p, _ in pairs}
    for g, record in enumerate(gt):
        summary = per_class.setdefault(record.cls, ClassSummary())
        if g in matched_gt:
            proposal = boxes[matched_gt[g][0]]
            summary.results.append(InstanceResult(frame_index, record.cls, matched_gt[g][1],
                                                  iou_3d(proposal.box, record.box),
                                                  operations_to_fix(proposal.box, record.box), seconds_per_box, True,
                                                  proposed_cls=proposal.cls))
        else:
            summary.results.append(InstanceResult(frame_index, record.cls, 0.0, 0.0, miss_ops(record),
                                                  seconds_per_box, False))
    for p, proposal in enumerate(boxes):
        if p in matched_boxes or _ignored(proposal, ignored, calib) or _outside(proposal, calib, view_size):
            continue  # matched, or on an object GT has but does not count: not false
        tally.false[proposal.cls] = tally.false.get(proposal.cls, 0) + 1


def evaluate_boxes(dataset, boxes_by_frame: dict[int, list], mode: str, min_points: int = 10,
                   full_scan: bool = False) -> dict:
    """Machine boxes already made (a pre-labelling run's labels, by frame index) against GT
    (``full_scan``: all of it, not only what the camera sees)."""
    per_class: dict[str, ClassSummary] = {}
    tally = FusionTally()
    frames = 0
    for index in sorted(boxes_by_frame):
        frame = dataset[index]
        frames += 1
        points = xyz_array(frame.points, np.float64)
        points = points[np.all(np.isfinite(points), axis=1)]
        gt, ignored = counted_gt(frame, points, min_points, full_scan=full_scan)
        in_view = frame.image is not None and frame.calib is not None and not full_scan
        score_boxes(index, gt, ignored, boxes_by_frame[index], per_class, tally, calib=frame.calib,
                    view_size=(frame.image.shape[1], frame.image.shape[0]) if in_view else None)
    result = report(mode, getattr(dataset, "name", str(dataset)), frames, per_class)
    _add_detection_keys(result, per_class, tally)
    return result


def evaluate_fusion(dataset, model, config: FusionConfig = FusionConfig(), max_frames: int = -1,
                    min_points: int = 10) -> dict:
    per_class: dict[str, ClassSummary] = {}
    tally = FusionTally()
    frames = 0
    timings = {"model_s": 0.0, "fusion_s": 0.0}
    for frame in dataset:
        if 0 <= max_frames <= frames:
            break
        if frame.image is None or frame.calib is None or len(frame.points) == 0:
            continue
        frames += 1
        prepared = prepare(xyz_array(frame.points, np.float64))
        nonground = prepared.nonground_xyz
        height, width = frame.image.shape[:2]
        start = time.perf_counter()
        image_labels = model(frame.image)
        timings["model_s"] += time.perf_counter() - start
        start = time.perf_counter()
        projection = project(nonground, frame.calib, width, height, config.min_depth_m)
        point_labels = label_points(nonground, image_labels, projection, config)
        boxes = proposals(nonground, point_labels, prepared.ground, frame.stamp_ns, config,
                          ground_xyz=prepared.ground_xyz)
        seconds = time.perf_counter() - start
        timings["fusion_s"] += seconds
        gt, ignored = counted_gt(frame, prepared.points_xyz, min_points, config.min_depth_m)
        tally.add_points(point_labels.label, projection.visible, gt, nonground)
        score_boxes(frame.index, gt, ignored, boxes, per_class, tally, seconds / max(len(boxes), 1), calib=frame.calib)
    result = report("fusion", getattr(dataset, "name", str(dataset)), frames, per_class)
    _add_detection_keys(result, per_class, tally)
    result["model"] = getattr(model, "name", "")
    result["seconds_per_frame"] = {k: v / max(frames, 1) for k, v in timings.items()}
    return result


def _add_detection_keys(result: dict, per_class: dict[str, ClassSummary], tally: FusionTally) -> None:
    """Precision, recall, mean matched IoU and deletes for false proposals, per class and overall."""
    total_tp = total_gt = total_false = 0
    for cls, summary in per_class.items():
        entry = result["classes"][cls]
        tp = sum(r.detected for r in summary.results)
        false = tally.false.get(cls, 0)
        proposed = tp + false
        entry["precision"] = tp / proposed if proposed else None
        entry["recall"] = tp / len(summary.results) if summary.results else None
        matched = [r.bev_iou for r in summary.results if r.detected]
        entry["mean_matched_bev_iou"] = float(np.mean(matched)) if matched else None
        entry["false_proposals"] = false
        entry["ops_per_instance"] = (sum(r.ops for r in summary.results) + false) / max(len(summary.results), 1)
        total_tp, total_gt, total_false = total_tp + tp, total_gt + len(summary.results), total_false + false
    unmatched_classes = sum(v for k, v in tally.false.items() if k not in per_class)
    total_false += unmatched_classes
    overall = result["overall"]
    overall["precision"] = total_tp / (total_tp + total_false) if total_tp + total_false else None
    overall["recall"] = total_tp / total_gt if total_gt else None
    all_ops = sum(r.ops for s in per_class.values() for r in s.results) + total_false
    overall["ops_per_instance"] = all_ops / max(total_gt, 1)
    overall["false_proposals"] = total_false
    result["point_label_accuracy"] = {
        "inside_gt": tally.inside_right / tally.inside_total if tally.inside_total else None,
        "outside_gt": tally.outside_right / tally.outside_total if tally.outside_total else None,
        "points_inside": tally.inside_total, "points_outside": tally.outside_total}
