"""Tracking mode of ``latte-ros evaluate``: how well the tracker carries boxes to the next frame.

Labels-only (KITTI tracking): every GT box of a frame is fed to the tracker as the
annotator's accepted box (optionally with noise); before the next frame is fed, the
tracker's prediction for it is compared with that frame's GT box of the same object. The
baseline is the authors' public code: the box stays where it was last seen (constant
position). Per class: mean/median predicted centre error, the baseline's, their ratio and
the share of propagated boxes with BEV IoU >= 0.7.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from latte_ros.evaluation import EVALUATED_CLASSES, ClassSummary, InstanceResult, operations_to_fix, report
from latte_ros.geometry import Box3D, bev_iou, iou_3d
from latte_ros.labels import LabelRecord
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.oneclick import prepare
from latte_ros.tracking import BoxTracker, TrackerConfig
from latte_ros.tracking_refit import RefitConfig, refit


@dataclass
class GtHistory:
    """Per GT object: the tracker's track fed with it last, and its last GT box."""

    track_of: dict[int, int] = field(default_factory=dict)
    last_box: dict[int, Box3D] = field(default_factory=dict)
    switches: int = 0


def noisy(record: LabelRecord, std_m: float, yaw_std_rad: float, rng: np.random.Generator) -> LabelRecord:
    if std_m <= 0 and yaw_std_rad <= 0:
        return record
    box = record.box
    dx, dy = rng.normal(0.0, std_m, 2) if std_m > 0 else (0.0, 0.0)
    yaw = box.yaw + (rng.normal(0.0, yaw_std_rad) if yaw_std_rad > 0 else 0.0)
    return record.with_box(Box3D((box.center[0] + dx, box.center[1] + dy, box.center[2]), box.size, yaw))


def propagated_result(frame: int, truth: LabelRecord, predicted: Box3D, baseline: Box3D, seconds: float,
                      track_key: tuple) -> InstanceResult:
    error = float(np.hypot(*np.subtract(predicted.center[:2], truth.box.center[:2])))
    baseline_error = float(np.hypot(*np.subtract(baseline.center[:2], truth.box.center[:2])))
    return InstanceResult(frame, truth.cls, bev_iou(predicted, truth.box), iou_3d(predicted, truth.box),
                          operations_to_fix(predicted, truth.box), seconds, True,
                          center_error_m=error, baseline_error_m=baseline_error, track_key=track_key)


def evaluate_sequence(frames: list[tuple[int, int, list[LabelRecord], np.ndarray | None]], sequence: str,
                      per_class: dict[str, ClassSummary], config: TrackerConfig = TrackerConfig(),
                      noise_std_m: float = 0.0, noise_yaw_rad: float = 0.0, seed: int = 0) -> GtHistory:
    """Run one sequence: ``frames`` are (frame index, stamp_ns, GT records, T_world_from_lidar or
    None) in time order; with poses the tracker works in the world frame."""
    tracker = BoxTracker(config)
    history = GtHistory()
    rng = np.random.default_rng(seed)
    for index, stamp, records, pose in frames:
        gt = [r for r in records if r.box is not None and r.cls in EVALUATED_CLASSES and r.track_id >= 0]
        start = time.perf_counter()
        predictions = {p.track_id: p.box for p in tracker.predict(stamp, pose)}
        seconds = (time.perf_counter() - start) / max(len(predictions), 1)
        for truth in gt:
            track = history.track_of.get(truth.track_id)
            if track in predictions:
                per_class.setdefault(truth.cls, ClassSummary()).results.append(propagated_result(
                    index, truth, predictions[track], history.last_box[truth.track_id], seconds,
                    (sequence, truth.track_id)))
        measured = [noisy(LabelRecord(index, r.cls, r.box, source="gt", stamp_ns=stamp), noise_std_m,
                          noise_yaw_rad, rng) for r in gt]
        step = tracker.step(stamp, measured, pose)
        for truth, track in zip(gt, step.assigned):
            previous = history.track_of.get(truth.track_id)
            if previous is not None and previous != track:
                history.switches += 1
            history.track_of[truth.track_id] = track
            history.last_box[truth.track_id] = truth.box
    return history


def evaluate_tracking(sequences: dict[str, object], config: TrackerConfig = TrackerConfig(),
                      noise_std_m: float = 0.0, noise_yaw_rad: float = 0.0, max_frames: int = -1,
                      name: str = "", use_poses: bool = True) -> dict:
    """``sequences``: name -> dataset (frames with GT and stamps). Labels alone suffice."""
    per_class: dict[str, ClassSummary] = {}
    frames_total = switches = 0
    for seq_name, dataset in sequences.items():
        count = len(dataset) if max_frames < 0 else min(len(dataset), max_frames)
        frames = [(k, f.stamp_ns, f.gt, f.extra.get("T_world_from_lidar") if use_poses else None)
                  for k, f in ((k, _labels_only(dataset, k)) for k in range(count))]
        frames_total += len(frames)
        switches += evaluate_sequence(frames, seq_name, per_class, config, noise_std_m, noise_yaw_rad,
                                      seed=len(per_class)).switches
    result = report("tracking", name or ",".join(sequences), frames_total, per_class)
    result["id_switches"] = switches
    return result


def _labels_only(dataset, index: int):
    """A frame without reading its cloud or image when the dataset can skip them."""
    frame_labels = getattr(dataset, "frame_labels", None)
    return frame_labels(index) if frame_labels else dataset[index]


def evaluate_full_loop(dataset, config: TrackerConfig = TrackerConfig(), refit_config: RefitConfig = RefitConfig(),
                       max_frames: int = -1, min_points: int = 10) -> dict:
    """Propagate, re-fit, accept, on a sequence with points: each visible GT object's tracked
    box is predicted, re-fitted on the new cloud and shown to a simulated person, who accepts
    it when it needs no operation (see ``operations_to_fix``) and otherwise corrects it (the
    correction is the GT box); objects without a track are labelled by the person. The
    baseline re-fits at the old position, as the authors' public code does."""
    tracker = BoxTracker(config)
    per_class: dict[str, ClassSummary] = {}
    track_of: dict[int, int] = {}
    last_label: dict[int, LabelRecord] = {}
    accepted = baseline_accepted = 0
    frames = 0
    for frame in dataset:
        if 0 <= max_frames <= frames:
            break
        frames += 1
        prepared = prepare(xyz_array(frame.points, np.float64))
        nonground = prepared.nonground_xyz
        pose = frame.extra.get("T_world_from_lidar")  # with it, tracks live in the world frame
        predictions = {p.track_id: p for p in tracker.predict(frame.stamp_ns, pose)}
        measurements, truths = [], []
        for truth in frame.gt:
            if truth.box is None or truth.cls not in EVALUATED_CLASSES:
                continue
            if truth.box.contains(prepared.points_xyz).sum() < min_points:
                continue
            prediction = predictions.get(track_of.get(truth.track_id, -1))
            label = replace(truth, source="correction", track_id=-1, stamp_ns=frame.stamp_ns)
            if prediction is not None:
                start = time.perf_counter()
                proposal = refit(prediction, nonground, prepared.ground, refit_config) or prediction
                seconds = time.perf_counter() - start
                old = last_label[truth.track_id]
                baseline = refit(old, nonground, prepared.ground, refit_config) or old
                per_class.setdefault(truth.cls, ClassSummary()).results.append(propagated_result(
                    frame.index, truth, proposal.box, old.box, seconds, (dataset.name, truth.track_id)))
                baseline_accepted += operations_to_fix(baseline.box, truth.box) == 0
                if operations_to_fix(proposal.box, truth.box) == 0:
                    accepted += 1
                    label = replace(proposal, source="accepted", stamp_ns=frame.stamp_ns)
                else:
                    label = replace(label, track_id=prediction.track_id)
            measurements.append(label)
            truths.append(truth)
        step = tracker.step(frame.stamp_ns, measurements, pose)
        for truth, label, track in zip(truths, measurements, step.assigned):
            track_of[truth.track_id] = track
            last_label[truth.track_id] = replace(label, track_id=track)
    result = report("tracking_full_loop", getattr(dataset, "name", str(dataset)), frames, per_class)
    propagated = sum(len(s.results) for s in per_class.values())
    result["accepted_share"] = accepted / propagated if propagated else None
    result["baseline_accepted_share"] = baseline_accepted / propagated if propagated else None
    return result
