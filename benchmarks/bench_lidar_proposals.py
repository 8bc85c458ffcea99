"""What the LiDAR's own proposals are worth: off, vehicles only, and vehicles and the moving
people (``LidarProposalConfig.people``), in the same run.

1. The 9 synthetic scenes pre-labelled in process (the graph's stages, then the track
   consensus and backfill), scored two ways: in the camera's view (as KITTI counts) and over
   the whole scan (as a team labelling all around the LiDAR counts: 61 % of the objects with
   10 or more points lie outside a front camera's view).
2. The real kitti_raw drive, in the camera's view: how many of the LiDAR's vehicle proposals
   box a vehicle YOLOX's fusion proposals box too, and how many the default proposes there,
   on objects YOLOX did not detect (needs ../shared).

Run: .venv/bin/python benchmarks/bench_lidar_proposals.py [--scenes s7 s13] [--frames 30]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_keyframe_spread import SCENES  # noqa: E402

from latte_ros.datasets.kitti import KittiRaw  # noqa: E402
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig  # noqa: E402
from latte_ros.evaluation_fusion import evaluate_boxes  # noqa: E402
from latte_ros.fusion import FusionConfig, frame_proposals, label_points, project  # noqa: E402
from latte_ros.geometry import bev_iou  # noqa: E402
from latte_ros.ground import ground_under  # noqa: E402
from latte_ros.lidar_proposals import LidarProposalConfig, lidar_proposals  # noqa: E402
from latte_ros.msgs_util.pointcloud2 import xyz_array  # noqa: E402
from latte_ros.occlusion import ScanView  # noqa: E402
from latte_ros.oneclick import prepare  # noqa: E402
from latte_ros.pipeline import PipelineConfig, PrelabelPipeline  # noqa: E402
from latte_ros.segmentation import open_model  # noqa: E402
from latte_ros.track_backfill import backfill  # noqa: E402
from latte_ros.track_consensus import apply_consensus  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"


SETTINGS = {"off": LidarProposalConfig(where="off"), "vehicles": LidarProposalConfig(people=False),
            "vehicles+people": LidarProposalConfig()}


def final_labels(dataset, lidar: LidarProposalConfig) -> tuple[dict, float]:
    """(frame -> the labels prelabel writes, seconds in the pipeline per frame)."""
    pipeline = PrelabelPipeline(open_model("synthetic"), PipelineConfig(fusion=FusionConfig(lidar=lidar)))
    frames = list(dataset)
    start = time.perf_counter()
    per_frame = {frame.index: pipeline.run_frame(frame) for frame in frames}
    seconds = (time.perf_counter() - start) / len(frames)
    clouds = {f.index: xyz_array(f.points, np.float64) for f in frames}
    return backfill(apply_consensus(per_frame), lambda k: clouds[k][np.all(np.isfinite(clouds[k]), axis=1)]), seconds


def synthetic_scenes(names: list[str], frames: int) -> None:
    if not names:
        return
    sums = np.zeros((len(SETTINGS), 2))
    for name in names:
        dataset = Synthetic(SyntheticConfig(frames=frames, **SCENES[name]))
        cells = []
        for k, (setting, lidar) in enumerate(SETTINGS.items()):
            labels, seconds = final_labels(dataset, lidar)
            scores = []
            for j, full_scan in enumerate((False, True)):
                overall = evaluate_boxes(dataset, labels, "prelabel", full_scan=full_scan)["overall"]
                sums[k, j] += overall["ops_per_instance"]
                scores.append(f"{overall['ops_per_instance']:.3f} (P {overall['precision']:.3f} "
                              f"R {overall['recall']:.3f})")
            cells.append(f"{setting}: in view {scores[0]}, whole scan {scores[1]} {seconds * 1e3:.0f} ms/frame")
        print(f"{name:6s} " + " | ".join(cells), flush=True)
    for j, where in enumerate(("in view", "whole scan")):
        figures = ", ".join(f"{setting} {sums[k, j]:.3f} ({sums[k, j] / sums[0, j]:.2f}x)"
                            for k, setting in enumerate(SETTINGS))
        print(f"sum over {len(names)} scenes, ops per object {where}: {figures}")


def kitti_raw_agreement() -> None:
    yolox, raw = SHARED / "models" / "yolox_nano" / "yolox_nano.onnx", SHARED / "data" / "kitti_raw_2011_09_26"
    if not (yolox.is_file() and raw.is_dir()):
        print(f"kitti_raw: skipped ({yolox} or {raw} absent)")
        return
    model = open_model(str(yolox))
    agree = total = outside = undetected = 0
    for frame in KittiRaw(raw):
        prepared = prepare(xyz_array(frame.points, np.float64))
        nonground = prepared.nonground_xyz
        under = ground_under(nonground, prepared.ground.height_above_ground(nonground))
        height, width = frame.image.shape[:2]
        projection = project(nonground, frame.calib, width, height)
        labels = label_points(nonground, model(frame.image), projection)
        image_boxes = frame_proposals(nonground, labels, FusionConfig(lidar=LidarProposalConfig(where="off")),
                                      ground_under_points=under, ground_xyz=prepared.ground_xyz)
        view = ScanView(nonground, ground_xyz=prepared.ground_xyz)
        # the default: in the camera's view, vehicles YOLOX saw but did not detect
        defaults = frame_proposals(nonground, labels, ground_under_points=under, ground_xyz=prepared.ground_xyz)
        undetected += sum(r.extra.get("lidar_only", False) and not r.extra.get("moving_only")
                          and projection.visible[r.box.contains(nonground)].mean() > 0.5 for r in defaults)
        for record in lidar_proposals(nonground, under, view, LidarProposalConfig(where="everywhere", people=False)):
            if projection.visible[record.box.contains(nonground)].mean() <= 0.5:
                outside += 1
                continue
            total += 1
            agree += max((bev_iou(record.box, b.box) for b in image_boxes), default=0.0) > 0.3
    print(f"kitti_raw ({len(KittiRaw(raw))} frames): of the LiDAR's {total} vehicle proposals in the camera's view "
          f"{agree} box a vehicle YOLOX's fusion boxes too ({agree / max(total, 1):.2f}); {outside} more outside its view "
          f"({outside / len(KittiRaw(raw)):.1f} a frame); by default {undetected} in its view under a box YOLOX "
          f"scored too low or another vehicle's")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenes", nargs="*", default=list(SCENES))
    parser.add_argument("--frames", type=int, default=30)
    options = parser.parse_args()
    kitti_raw_agreement()
    synthetic_scenes(options.scenes, options.frames)


if __name__ == "__main__":
    main()
