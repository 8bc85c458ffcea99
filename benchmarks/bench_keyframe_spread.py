"""What a person's keyframe corrections are worth between the keyframes: the synthetic scenes
pre-labelled in-process (pipeline, track consensus, backfill), every ``--every``-th frame
corrected by a simulated person (GT: a box on an object, within 2 m, is set to the object's
box and class; a box on none is deleted; a missed object is drawn), and the operations per
object of the frames between, as the machine left them and with the corrections carried
(``label_spread``), beside precision and recall there.
Run: .venv/bin/python benchmarks/bench_keyframe_spread.py [--every 5] [--scenes s7 s5 ...]
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.evaluation import operations_to_fix
from latte_ros.evaluation_fusion import counted_gt, evaluate_boxes
from latte_ros.label_spread import spread_corrections
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.pipeline import PrelabelPipeline
from latte_ros.segmentation import open_model
from latte_ros.track_backfill import backfill
from latte_ros.track_consensus import apply_consensus

SCENES = {"s7": dict(seed=7), "turn": dict(seed=7, ego_speed_mps=8.0, ego_yaw_rate_dps=6.0), "s21": dict(seed=21),
          "s3": dict(seed=3), "s11": dict(seed=11), "drive": dict(seed=7, ego_speed_mps=8.0), "s5": dict(seed=5),
          "s13": dict(seed=13), "d21": dict(seed=21, ego_speed_mps=10.0, ego_yaw_rate_dps=-4.0)}
SAME_OBJECT_M = 2.0


def finite_xyz(frame) -> np.ndarray:
    xyz = xyz_array(frame.points, np.float64)
    return xyz[np.all(np.isfinite(xyz), axis=1)]


def machine_labels(dataset) -> dict[int, list]:
    pipeline = PrelabelPipeline(open_model("synthetic"))
    frames = list(dataset)
    per_frame = {f.index: pipeline.run_frame(f) for f in frames}
    points = {f.index: finite_xyz(f) for f in frames}
    return backfill(apply_consensus(per_frame), points.get)


def simulated_person(frame, machine: list) -> list:
    gt, _ = counted_gt(frame, finite_xyz(frame))
    boxes = [r for r in machine if r.box is not None]
    pairs = []
    if gt and boxes:
        distance = np.array([[np.hypot(*np.subtract(b.box.center[:2], g.box.center[:2])) for b in boxes] for g in gt])
        pairs = [(g, b) for g, b in zip(*linear_sum_assignment(distance)) if distance[g, b] < SAME_OBJECT_M]
    out = []
    for g, b in pairs:
        record, truth = boxes[b], gt[g]
        fixed = operations_to_fix(record.box, truth.box) == 0 and record.cls == truth.cls
        out.append(record if fixed else replace(record, box=truth.box, cls=truth.cls, source="correction"))
    drawn = set(range(len(gt))) - {g for g, _ in pairs}
    out += [replace(gt[g], frame=frame.index, track_id=100_000 + gt[g].track_id, source="correction") for g in drawn]
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--every", type=int, default=5)
    parser.add_argument("--scenes", nargs="*", default=list(SCENES))
    options = parser.parse_args()
    totals = np.zeros(2)
    for name in options.scenes:
        dataset = Synthetic(SyntheticConfig(frames=30, **SCENES[name]))
        machine = machine_labels(dataset)
        keyframes = {k: simulated_person(dataset[k], machine[k]) for k in sorted(machine)[::options.every]}
        carried, counts = spread_corrections(machine, keyframes)
        between = [k for k in machine if k not in keyframes]
        cells = []
        for k, labels in enumerate((machine, {**machine, **carried})):
            overall = evaluate_boxes(dataset, {f: labels[f] for f in between}, "between")["overall"]
            totals[k] += overall["ops_per_instance"]
            cells.append(f"{overall['ops_per_instance']:.3f} (P {overall['precision']:.3f} R {overall['recall']:.3f})")
        print(f"{name:6s} between keyframes, ops per object: machine {cells[0]}  carried {cells[1]}  "
              f"[{counts.deleted} deleted, {counts.reclassed} re-classed, {counts.resized} resized, "
              f"{counts.turned} turned, {counts.interpolated} drawn boxes interpolated]", flush=True)
    print(f"sum over {len(options.scenes)} scenes: machine {totals[0]:.3f}, corrections carried {totals[1]:.3f} "
          f"({totals[1] / totals[0]:.2f}x)")


if __name__ == "__main__":
    main()
