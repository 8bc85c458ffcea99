"""Ground removal beside its peers, and click-to-box latency, on real 120k-point KITTI scans.

Ground, for latte_ros and, when installed (`.venv/bin/pip install -r requirements-bench.txt`),
Patchwork++ (pypatchworkpp) and linefit, all in this process on the same scans:
- ms per scan on the kitti_raw scans and the speed ratio of each peer to latte_ros;
- precision / recall / F1 against the synthetic scene's exact per-point labels, as a 64-, 32-
  and 16-beam LiDAR sees it;
- share of KITTI object GT-box points (more than 0.2 m above the box bottom) kept as non-ground.
Click: p50/p95 of the core (cluster + box fit) over every GT object; the DDS round trip of the
ClickToBox service is in bench_click_dds.py.
Run: .venv/bin/python benchmarks/bench_oneclick.py
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from latte_ros.datasets.kitti import KittiObject, KittiRaw
from latte_ros.datasets.synthetic import CLASS_IDS, Synthetic, SyntheticConfig
from latte_ros.evaluation import click_point_for
from latte_ros.ground import segment_ground
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.oneclick import annotate_click, prepare

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
GroundMethod = Callable[[np.ndarray], np.ndarray]  # (N, 3) float64 -> (N,) bool ground mask


def ground_methods() -> dict[str, GroundMethod]:
    methods: dict[str, GroundMethod] = {"latte_ros": lambda xyz: segment_ground(xyz).ground}
    try:
        import pypatchworkpp

        patchwork = pypatchworkpp.patchworkpp(pypatchworkpp.Parameters())

        def patchwork_ground(xyz: np.ndarray) -> np.ndarray:
            patchwork.estimateGround(np.hstack([xyz, np.zeros((len(xyz), 1))]))
            mask = np.zeros(len(xyz), dtype=bool)
            mask[np.asarray(patchwork.getGroundIndices())] = True
            return mask
        methods["Patchwork++"] = patchwork_ground
    except ImportError:
        print("Patchwork++: not installed (pip install -r requirements-bench.txt)")
    try:
        import linefit

        segmenter = linefit.ground_seg()
        methods["linefit"] = lambda xyz: segmenter.run(xyz).astype(bool)
    except ImportError:
        print("linefit: not installed (pip install -r requirements-bench.txt)")
    return methods


def ground_speed(methods: dict[str, GroundMethod]) -> None:
    scans = [xyz_array(f.points).astype(np.float64) for f in KittiRaw(SHARED / "kitti_raw_2011_09_26")][:10]
    ms = {}
    for name, method in methods.items():
        method(scans[0])  # warm-up
        start = time.perf_counter()
        for scan in scans:
            method(scan)
        ms[name] = (time.perf_counter() - start) / len(scans) * 1e3
    for name, value in ms.items():
        ratio = "" if name == "latte_ros" else f"; latte_ros speed ratio {value / ms['latte_ros']:.2f}x"
        print(f"ground {name:<12} {value:6.1f} ms/scan ({1e3 / value:5.1f} Hz) on {len(scans[0])}-point scans{ratio}")


def ground_f1_synthetic(methods: dict[str, GroundMethod], beams: int = 64) -> None:
    """On the synthetic street (its road rising 6 % past 22 m), as a ``beams``-beam LiDAR sees it."""
    rows: dict[str, list] = {name: [] for name in methods}
    for frame in Synthetic(SyntheticConfig(frames=3, seed=11, beams=beams)):
        xyz = xyz_array(frame.points).astype(np.float64)
        truth = frame.extra["point_class"] == CLASS_IDS["ground"]
        for name, method in methods.items():
            mask = method(xyz)
            tp = (mask & truth).sum()
            precision, recall = tp / max(mask.sum(), 1), tp / max(truth.sum(), 1)
            rows[name].append((precision, recall, 2 * precision * recall / max(precision + recall, 1e-9)))
    for name, values in rows.items():
        p, r, f = np.mean(values, axis=0)
        print(f"ground {name:<12} synthetic {beams:2d} beams precision {p:.4f} recall {r:.4f} F1 {f:.4f}")


def ground_kept_share(methods: dict[str, GroundMethod]) -> None:
    kept = {name: 0 for name in methods}
    total = 0
    for frame in KittiObject(SHARED / "kitti_object"):
        xyz = xyz_array(frame.points).astype(np.float64)
        masks = {name: method(xyz) for name, method in methods.items()}
        for record in frame.gt:
            if record.box is None:
                continue
            inside = record.box.contains(xyz) & (xyz[:, 2] > record.box.bottom_z + 0.2)
            total += inside.sum()
            for name, mask in masks.items():
                kept[name] += (~mask[inside]).sum()
    for name, value in kept.items():
        print(f"ground {name:<12} KITTI GT-box points kept as non-ground: {value / total:.4f} of {total}")


def click_core_latency() -> None:
    latencies = []
    for frame in KittiObject(SHARED / "kitti_object"):
        prepared = prepare(xyz_array(frame.points).astype(np.float64))
        for record in frame.gt:
            click = None if record.box is None else click_point_for(record.box, prepared.nonground_xyz)
            if click is None:
                continue
            start = time.perf_counter()
            try:
                annotate_click(prepared.nonground_xyz, click, prepared.ground)
            except ValueError:
                pass
            latencies.append((time.perf_counter() - start) * 1e3)
    print(f"click core latency (cluster + fit): p50 {np.percentile(latencies, 50):.1f} ms, "
          f"p95 {np.percentile(latencies, 95):.1f} ms over {len(latencies)} clicks")


if __name__ == "__main__":
    methods = ground_methods()
    ground_speed(methods)
    for beams in (64, 32, 16):
        ground_f1_synthetic(methods, beams)
    ground_kept_share(methods)
    click_core_latency()
