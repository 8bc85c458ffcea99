"""Ground removal speed and quality, and click-to-box latency, on real 120k-point KITTI scans.

Ground: ms per scan for latte_ros, and for Patchwork++ (pypatchworkpp) in the same process
when it is installed (`.venv/bin/pip install pypatchworkpp`), with the speed ratio; share of
GT-box points (0.2 m above the box bottom) kept as non-ground. Click: p50/p95 latency of
cluster + box fit (the service's work) over every GT object.
Run: .venv/bin/python benchmarks/bench_oneclick.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from latte_ros.datasets.kitti import KittiObject, KittiRaw
from latte_ros.evaluation import click_point_for
from latte_ros.ground import segment_ground
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.oneclick import annotate_click, prepare

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def ground_speed() -> None:
    scans = [xyz_array(f.points).astype(np.float64) for f in KittiRaw(SHARED / "kitti_raw_2011_09_26")][:10]
    segment_ground(scans[0])
    start = time.perf_counter()
    for scan in scans:
        segment_ground(scan)
    ours_ms = (time.perf_counter() - start) / len(scans) * 1e3
    print(f"ground latte_ros: {ours_ms:.1f} ms/scan ({1e3 / ours_ms:.1f} Hz) on {len(scans[0])}-point scans")
    try:
        import pypatchworkpp
    except ImportError:
        print("ground Patchwork++: not installed (pip install pypatchworkpp) - no ratio")
        return
    params = pypatchworkpp.Parameters()
    patchwork = pypatchworkpp.patchworkpp(params)
    start = time.perf_counter()
    for scan in scans:
        patchwork.estimateGround(np.hstack([scan, np.zeros((len(scan), 1))]))
    theirs_ms = (time.perf_counter() - start) / len(scans) * 1e3
    print(f"ground Patchwork++: {theirs_ms:.1f} ms/scan; latte_ros speed ratio {theirs_ms / ours_ms:.2f}x")


def kept_and_latency() -> None:
    kept = total = 0
    latencies = []
    for frame in KittiObject(SHARED / "kitti_object"):
        xyz = xyz_array(frame.points).astype(np.float64)
        prepared = prepare(xyz)
        ground_xyz = prepared.points_xyz[prepared.ground.ground]
        for record in frame.gt:
            if record.box is None:
                continue
            inside = record.box.contains(prepared.points_xyz) & (prepared.points_xyz[:, 2] > record.box.bottom_z + 0.2)
            kept += (~prepared.ground.ground[inside]).sum()
            total += inside.sum()
            click = click_point_for(record.box, prepared.nonground_xyz)
            if click is None:
                continue
            start = time.perf_counter()
            try:
                annotate_click(prepared.nonground_xyz, click, ground_xyz)
            except ValueError:
                pass
            latencies.append((time.perf_counter() - start) * 1e3)
    print(f"ground kept-object share (KITTI object GT boxes, >0.2 m above bottom): {kept / total:.4f} of {total}")
    print(f"click latency (cluster + fit): p50 {np.percentile(latencies, 50):.1f} ms, "
          f"p95 {np.percentile(latencies, 95):.1f} ms over {len(latencies)} clicks")


def ground_f1_synthetic() -> None:
    """Ground precision/recall/F1 against the synthetic scene's exact labels, beside Patchwork++."""
    from latte_ros.datasets.synthetic import CLASS_IDS, Synthetic, SyntheticConfig

    try:
        import pypatchworkpp
        patchwork = pypatchworkpp.patchworkpp(pypatchworkpp.Parameters())
    except ImportError:
        patchwork = None

    def scores(mask, truth):
        tp = (mask & truth).sum()
        precision, recall = tp / max(mask.sum(), 1), tp / max(truth.sum(), 1)
        return precision, recall, 2 * precision * recall / max(precision + recall, 1e-9)

    rows = {"latte_ros": [], "Patchwork++": []}
    for frame in Synthetic(SyntheticConfig(frames=3, seed=11)):
        xyz = xyz_array(frame.points).astype(np.float64)
        truth = frame.extra["point_class"] == CLASS_IDS["ground"]
        rows["latte_ros"].append(scores(segment_ground(xyz).ground, truth))
        if patchwork is not None:
            patchwork.estimateGround(np.hstack([xyz, np.zeros((len(xyz), 1))]))
            theirs = np.zeros(len(xyz), dtype=bool)
            theirs[np.asarray(patchwork.getGroundIndices())] = True
            rows["Patchwork++"].append(scores(theirs, truth))
    for name, values in rows.items():
        if values:
            p, r, f = np.mean(values, axis=0)
            print(f"ground {name:<12} synthetic precision {p:.4f} recall {r:.4f} F1 {f:.4f}")


if __name__ == "__main__":
    ground_speed()
    ground_f1_synthetic()
    kept_and_latency()
