"""Scan odometry for sources without poses: how far it drifts, what it costs, what it gives.

1. Drift against the synthetic ego's exact poses (30 frames, 10 Hz), for latte_ros's
   ``ScanOdometry`` (KISS-ICP on the non-ground points) and for KISS-ICP as it ships (every
   point, its default config, no deskew), in the same run; the time is the registration's
   alone (the ground segmentation is the pipeline's first stage anyway).
2. The real KITTI raw drive (no OXTS in ../shared, so no ground truth): the median gap from
   its last scan, put in the first one's frame by each estimate, to the first scan's points.
3. What the tracker makes of it: operations per object of the pre-labelling pipeline (image
   model ``synthetic``, track consensus and backfill) with the exact poses, with the frames
   stripped of their poses and scan odometry on, and stripped with none.
Run: .venv/bin/python benchmarks/bench_scan_odometry.py [--skip-prelabel]
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from kiss_icp.config import load_config
from kiss_icp.kiss_icp import KissICP
from scipy.spatial import cKDTree

from latte_ros.datasets import open_dataset
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.evaluation_fusion import evaluate_boxes
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.odometry import ScanOdometry
from latte_ros.oneclick import prepare
from latte_ros.pipeline import PipelineConfig, PrelabelPipeline
from latte_ros.segmentation import open_model
from latte_ros.track_backfill import backfill
from latte_ros.track_consensus import apply_consensus

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
SCENES = {"drive 8 m/s": dict(seed=7, ego_speed_mps=8.0),
          "turn 8 m/s 6 deg/s": dict(seed=7, ego_speed_mps=8.0, ego_yaw_rate_dps=6.0),
          "d21 10 m/s -4 deg/s": dict(seed=21, ego_speed_mps=10.0, ego_yaw_rate_dps=-4.0),
          "standing (s7)": dict(seed=7)}


class ShippedKiss:
    """KISS-ICP as its README runs it, on every point of the scan."""

    def __init__(self) -> None:
        config = load_config(None)
        config.data.deskew = False
        self.icp = KissICP(config)

    def register(self, xyz: np.ndarray, stamp_ns: int) -> np.ndarray:
        self.icp.register_frame(xyz, np.zeros(0))
        return self.icp.last_pose.copy()


def _scans(dataset) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(stamp, finite xyz, non-ground mask) per frame."""
    out = []
    for frame in dataset:
        prepared = prepare(xyz_array(frame.points, np.float64))
        out.append((frame.stamp_ns, prepared.points_xyz, ~prepared.ground.ground))
    return out


def _estimators() -> list[tuple[str, object, bool]]:
    """(label, a fresh estimator, whether it registers the non-ground points only)."""
    return [("latte_ros (non-ground)", ScanOdometry(), True), ("KISS-ICP shipped (all)", ShippedKiss(), False)]


def _run(estimator, scans, nonground_only: bool) -> tuple[list[np.ndarray], float]:
    poses, seconds = [], 0.0
    for stamp, xyz, nonground in scans:
        start = time.perf_counter()
        poses.append(estimator.register(xyz[nonground] if nonground_only else xyz, stamp))
        seconds += time.perf_counter() - start
    return poses, seconds * 1e3 / len(scans)


def _yaw_deg(T: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(T[1, 0], T[0, 0])))


def drift(name: str, config: dict) -> None:
    scene = Synthetic(SyntheticConfig(frames=30, **config))
    scans = _scans(scene)
    T_first = np.linalg.inv(scene.sampler.ego_poses[0])
    exact = [T_first @ scene.sampler.ego_poses[k] for k in range(len(scans))]
    travel_m = sum(np.linalg.norm(b[:3, 3] - a[:3, 3]) for a, b in zip(exact, exact[1:]))
    for label, estimator, nonground_only in _estimators():
        poses, ms = _run(estimator, scans, nonground_only)
        errors = [np.linalg.inv(e) @ p for e, p in zip(exact, poses)]
        worst_m = max(np.linalg.norm(error[:3, 3]) for error in errors)
        worst_deg = max(abs(_yaw_deg(error)) for error in errors)
        print(f"{name:<20} {label:<23} travel {travel_m:5.1f} m  worst error {worst_m:.3f} m, {worst_deg:.3f} deg  "
              f"end {np.linalg.norm(errors[-1][:3, 3]):.3f} m  {ms:5.1f} ms/scan", flush=True)


def kitti_raw_gap() -> None:
    path = SHARED / "kitti_raw_2011_09_26"
    if not path.is_dir():
        print(f"kitti_raw: {path} absent, skipped")
        return
    scans = _scans(open_dataset(path))
    first = cKDTree(scans[0][1][scans[0][2]])
    _, xyz, nonground = scans[-1]
    last = xyz[nonground]
    last = last[np.linalg.norm(last[:, :2], axis=1) < 30.0]

    def gap_m(T: np.ndarray) -> float:
        return float(np.median(first.query(last @ T[:3, :3].T + T[:3, 3])[0]))

    print(f"kitti_raw (20 scans) no pose: median gap last->first scan {gap_m(np.eye(4)):.3f} m")
    for label, estimator, nonground_only in _estimators():
        poses, ms = _run(estimator, scans, nonground_only)
        print(f"kitti_raw (20 scans) {label:<23} travel {np.linalg.norm(poses[-1][:3, 3]):.2f} m  "
              f"median gap {gap_m(poses[-1]):.3f} m  {ms:5.1f} ms/scan", flush=True)


def prelabel_ops(name: str, config: dict) -> None:
    scene = Synthetic(SyntheticConfig(frames=30, **config))
    frames = list(scene)
    points = {f.index: xyz_array(f.points, np.float64) for f in frames}

    def finite(k: int) -> np.ndarray:
        return points[k][np.all(np.isfinite(points[k]), axis=1)]

    figures = []
    for label, strip, scan in (("exact poses", False, False), ("scan odometry", True, True), ("no poses", True, False)):
        pipeline = PrelabelPipeline(open_model("synthetic"), PipelineConfig(scan_odometry=scan))
        per_frame = {f.index: pipeline.run_frame(replace(f, extra={}) if strip else f) for f in frames}
        labels = backfill(apply_consensus(per_frame), finite)
        view = evaluate_boxes(scene, labels, "prelabel")["overall"]["ops_per_instance"]
        full = evaluate_boxes(scene, labels, "prelabel", full_scan=True)["overall"]["ops_per_instance"]
        figures.append(f"{label} {view:.3f} / {full:.3f}")
    print(f"{name:<20} ops per object in view / whole scan: " + ", ".join(figures), flush=True)


def main() -> None:
    for name, config in SCENES.items():
        drift(name, config)
    kitti_raw_gap()
    if "--skip-prelabel" not in sys.argv:
        for name, config in list(SCENES.items())[:3]:
            prelabel_ops(name, config)


if __name__ == "__main__":
    main()
