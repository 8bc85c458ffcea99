"""``latte-ros evaluate DATA --mode oneclick|tracking|fusion [--model M] [--json OUT]``."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from latte_ros.datasets import DatasetError, Frame, open_dataset
from latte_ros.evaluation import evaluate_oneclick, format_table, fusion_summary
from latte_ros.io_util import write_text_atomic

POSE = "T_world_from_lidar"


class Evaluated:
    """The dataset as evaluated: a frame that cannot be read is named on stderr as it is left
    out (never silently), and with ``sensor_frame`` frames come without the LiDAR's pose
    (``--sensor-frame``, to measure what tracking in the world frame is worth)."""

    def __init__(self, dataset, sensor_frame: bool = False, stream=None) -> None:
        self.dataset = dataset
        self.sensor_frame = sensor_frame
        self.stream = stream or sys.stderr
        if sensor_frame:
            self.has_poses = False

    def __getattr__(self, name: str):
        return getattr(self.dataset, name)

    def __len__(self) -> int:
        return len(self.dataset)

    def _checked(self, frame: Frame) -> Frame:
        if frame.error:
            print(f"latte-ros evaluate: frame {frame.index} is unreadable and left out: {frame.error}",
                  file=self.stream)
        if self.sensor_frame:
            frame = replace(frame, extra={k: v for k, v in frame.extra.items() if k != POSE})
        return frame

    def __getitem__(self, index: int) -> Frame:
        return self._checked(self.dataset[index])

    def frame_labels(self, index: int) -> Frame:
        read = getattr(self.dataset, "frame_labels", self.dataset.__getitem__)
        return self._checked(read(index))

    def __iter__(self):
        return (self._checked(frame) for frame in self.dataset)


def open_evaluated(data: str, options: argparse.Namespace, **dataset_options):
    """The dataset to evaluate: a synthetic scene with the ego driving as asked, and
    without poses under ``--sensor-frame``; unreadable frames are named as they are left out."""
    if data == "synthetic":
        dataset_options.update(ego_speed_mps=options.ego_speed, ego_yaw_rate_dps=options.ego_yaw_rate)
    return Evaluated(open_dataset(data, **dataset_options), options.sensor_frame)


def tracking_sequences(data: str, options: argparse.Namespace) -> dict[str, object]:
    """Every KITTI tracking sequence of a folder (or the ones asked for), else the one dataset."""
    from latte_ros.datasets.kitti import KittiTracking

    path = Path(data)
    base = path / "training" if (path / "training").is_dir() else path
    if data != "synthetic" and (base / "label_02").is_dir():
        names = options.sequence or KittiTracking.sequences(path)
        return {name: open_evaluated(data, options, sequence=name) for name in names}
    dataset = open_evaluated(data, options)
    return {getattr(dataset, "name", data): dataset}


def _tracking_report(options: argparse.Namespace) -> dict:
    from latte_ros.evaluation_tracking import evaluate_full_loop, evaluate_tracking

    sequences = tracking_sequences(options.data, options)
    report = evaluate_tracking(sequences, noise_std_m=options.noise, max_frames=options.frames,
                               name=options.data)
    with_points = {name: ds for name, ds in sequences.items() if getattr(ds, "has_points", False)}
    if with_points:
        # the full loop (propagate, re-fit, accept) needs clouds
        name, dataset = next(iter(with_points.items()))
        report["full_loop"] = evaluate_full_loop(dataset, max_frames=options.frames)
    return report


def _fusion_report(options: argparse.Namespace) -> dict:
    from latte_ros.evaluation_fusion import evaluate_fusion
    from latte_ros.segmentation import open_model

    if not options.model:
        raise DatasetError("--mode fusion needs --model (an ONNX file, or 'synthetic')")
    model = open_model(options.model, options.model_format, options.tiles, options.labels)
    return evaluate_fusion(open_evaluated(options.data, options), model, max_frames=options.frames)


def _table(options: argparse.Namespace) -> int:
    from latte_ros.evaluation_table import evaluate_table, format_table_modes
    from latte_ros.segmentation import open_model

    try:
        model = open_model(options.model, options.model_format, options.tiles, options.labels) if options.model else None
        table = evaluate_table(open_evaluated(options.data, options), model, max_frames=options.frames)
    except (DatasetError, FileNotFoundError, ValueError) as error:
        print(f"latte-ros evaluate: {error}", file=sys.stderr)
        return 2
    print(format_table_modes(table))
    if options.json:
        write_text_atomic(options.json, json.dumps(table, indent=2) + "\n")
        print(f"wrote {options.json}")
    return 0


def run_evaluate(options: argparse.Namespace) -> int:
    if options.mode == "table":
        return _table(options)
    try:
        if options.mode == "tracking":
            report = _tracking_report(options)
        elif options.mode == "fusion":
            report = _fusion_report(options)
        else:
            dataset = open_evaluated(options.data, options)
            if not getattr(dataset, "has_gt", False):
                print(f"latte-ros evaluate: {dataset.name} has no ground truth to evaluate against", file=sys.stderr)
                return 2
            report = evaluate_oneclick(dataset, max_frames=options.frames, use_gt_class=options.class_given)
    except (DatasetError, FileNotFoundError, ValueError) as error:
        print(f"latte-ros evaluate: {error}", file=sys.stderr)
        return 2
    print(format_table(report))
    if report["mode"] == "fusion":
        print(fusion_summary(report))
    if "full_loop" in report:
        loop = report["full_loop"]
        print(format_table(loop))
        print(f"propagated boxes accepted without adjusting: {loop['accepted_share']:.3f} "
              f"(re-fit at the old position: {loop['baseline_accepted_share']:.3f})")
    if options.json:
        write_text_atomic(options.json, json.dumps(report, indent=2) + "\n")
        print(f"wrote {options.json}")
    return 0
