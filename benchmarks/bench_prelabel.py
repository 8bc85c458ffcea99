"""Throughput of ``latte-ros prelabel`` on the real kitti_raw scans (20 frames, 120k points,
1242x375 images), through the separate-process graph in lockstep, without a model and with
YOLOX-nano (4 tiles); then the time per node, from the same core functions run in-process
(latte_ros.pipeline), for the same frames. Memory: each node process's peak RSS, beside a bare
rclpy process's (the ROS runtime alone), and the in-process pipeline's peak.
Run: .venv/bin/python benchmarks/bench_prelabel.py
"""

from __future__ import annotations

import io
import resource
import sys
import tempfile
import time
from pathlib import Path

from latte_ros.datasets.kitti import KittiRaw
from latte_ros.pipeline import PrelabelPipeline
from latte_ros.prelabel import run_prelabel
from latte_ros.segmentation import open_model

sys.path.insert(0, str(Path(__file__).resolve().parent))
from node_memory import NodeMemory, bare_rclpy_kib  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"
RAW = SHARED / "data" / "kitti_raw_2011_09_26"
YOLOX = SHARED / "models" / "yolox_nano" / "yolox_nano.onnx"


def graph_rate(model: str, bare_kib: int, lidar: str = "outside_view") -> float:
    """The graph's steady-state frames/s (``lidar``: image_fusion's ``lidar.where``)."""
    with tempfile.TemporaryDirectory() as out, NodeMemory() as memory:
        log = io.StringIO()
        result = run_prelabel(str(RAW), Path(out) / "run", model=model, stream=log,
                              extra={"image_fusion": {"lidar.where": lidar}})
        progress = log.getvalue().split("\r")[-1].strip()
        label = (Path(model).name if model else "no model") + ("" if lidar == "outside_view" else f", lidar {lidar}")
        rate = progress.split('frames  ')[1].split('ETA')[0].strip() if 'frames/s' in progress else '?'
        print(f"graph, {label:<16} {result.frames_done} frames in {result.seconds:5.1f} s incl. start-up; "
              f"steady state: {rate} (code {result.code}); {result.summary.get('boxes', 0)} boxes")
        refine = next((line for line in log.getvalue().splitlines() if "track consensus and backfill" in line), "")
        print(f"graph, {label:<16} then {refine.removeprefix('prelabel: ')}")
    cells = "  ".join(f"{name} {kib / 1024:5.0f} MiB ({kib / bare_kib:.1f}x)"
                      for name, kib in sorted(memory.peaks.items()))
    print(f"graph, {label:<16} peak RSS per node (x a bare rclpy process, {bare_kib / 1024:.0f} MiB): "
          f"{cells}")
    cpu = "  ".join(f"{name} {seconds / max(result.frames_done, 1) * 1e3:5.0f} ms"
                    for name, seconds in sorted(memory.cpu_s.items()))
    print(f"graph, {label:<16} CPU per frame per node (start-up included, {sum(memory.cpu_s.values()):.1f} s "
          f"in all): {cpu}")
    return float(rate.split()[0]) if rate != "?" else float("nan")


def per_node(model) -> None:
    frames = list(KittiRaw(RAW))
    pipeline = PrelabelPipeline(model)
    pipeline.run_frame(frames[0])
    pipeline.seconds = dict.fromkeys(pipeline.seconds, 0.0)
    start = time.perf_counter()
    for frame in frames[1:]:
        pipeline.run_frame(frame)
    total = time.perf_counter() - start
    cells = "  ".join(f"{k} {v / (len(frames) - 1) * 1e3:6.1f} ms" for k, v in pipeline.seconds.items())
    label = getattr(model, "name", "no model")
    print(f"in-process, {label:<16} {cells}  => {(len(frames) - 1) / total:5.1f} frames/s on one core")
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    held = sum(f.points.nbytes + (f.image.nbytes if f.image is not None else 0) for f in frames) / 2 ** 20
    print(f"in-process, {label:<16} peak RSS of this process so far {peak_mib:.0f} MiB "
          f"(the {len(frames)} frames it holds: {held:.0f} MiB)")


def main() -> None:
    if not RAW.is_dir():
        print(f"{RAW} not found: skipped")
        return
    bare_kib = bare_rclpy_kib()
    graph_rate("", bare_kib)
    per_node(None)
    if YOLOX.is_file():
        with_lidar = graph_rate(str(YOLOX), bare_kib)
        per_node(open_model(str(YOLOX), threads=1))
        without = graph_rate(str(YOLOX), bare_kib, lidar="off")
        print(f"graph, {YOLOX.name}: the LiDAR's own proposals (lidar.where outside_view) cost "
              f"{without:.2f} -> {with_lidar:.2f} frames/s ({with_lidar / without:.2f}x)")
    else:
        print(f"{YOLOX} not found: the model rows are skipped")


if __name__ == "__main__":
    main()
