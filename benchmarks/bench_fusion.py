"""Per-frame time of each fusion stage on the real kitti_raw drive (120k-point scans,
1242x375 images): projection, inference (whole image and 4 tiles), point labels, proposals.
With YOLOX-nano from ../shared/models when present; the shipped synthetic segmenter on
synthetic frames always.
Run: .venv/bin/python benchmarks/bench_fusion.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from latte_ros.datasets.kitti import KittiRaw
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.fusion import label_points, project, proposals
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.oneclick import prepare
from latte_ros.segmentation import open_model

SHARED = Path(__file__).resolve().parents[2] / "shared"


def stage_times(frames, model) -> dict[str, float]:
    totals = {"projection": 0.0, "inference": 0.0, "point labels": 0.0, "proposals": 0.0}
    for frame in frames:
        prepared = prepare(xyz_array(frame.points, np.float64))
        nonground = prepared.nonground_xyz
        height, width = frame.image.shape[:2]
        start = time.perf_counter()
        projection = project(nonground, frame.calib, width, height)
        t1 = time.perf_counter()
        labels = model(frame.image)
        t2 = time.perf_counter()
        point_labels = label_points(nonground, labels, projection)
        t3 = time.perf_counter()
        proposals(nonground, point_labels, prepared.ground, ground_xyz=prepared.ground_xyz)
        t4 = time.perf_counter()
        for key, value in zip(totals, (t1 - start, t2 - t1, t3 - t2, t4 - t3)):
            totals[key] += value
    return {k: v / len(frames) * 1e3 for k, v in totals.items()}


def report(name: str, times: dict[str, float]) -> None:
    cells = "  ".join(f"{k} {v:6.1f} ms" for k, v in times.items())
    print(f"{name:<34} {cells}  total {sum(times.values()):6.1f} ms")


def main() -> None:
    yolox = SHARED / "models" / "yolox_nano" / "yolox_nano.onnx"
    raw = SHARED / "data" / "kitti_raw_2011_09_26"
    if yolox.is_file() and raw.is_dir():
        frames = list(KittiRaw(raw))[:10]
        whole = open_model(str(yolox), tiles=0, threads=2)
        tiled = open_model(str(yolox), threads=2)
        stage_times(frames[:1], whole)  # warm-up
        report("YOLOX-nano whole image (2 threads)", stage_times(frames, whole))
        tiled_times = stage_times(frames, tiled)
        report("YOLOX-nano 4 tiles (2 threads)", tiled_times)
    else:
        print(f"YOLOX-nano or kitti_raw not found under {SHARED}: skipped")
    synthetic = list(Synthetic(SyntheticConfig(frames=5, seed=11)))
    report("synthetic segmenter (1 thread)", stage_times(synthetic, open_model("synthetic")))


if __name__ == "__main__":
    main()
