"""What a click on a frame the tracker has stepped already costs box_tracker: its frame's
step and every step since are redone (``tracking_replay.ReplayTracker``). Times the redo of
the last 1, 5, 10 and 20 steps against one ordinary step, and the state snapshot every step
now takes, and the memory its clouds hold, on kitti_raw (../shared) or, without it, the synthetic street; no image model
(the LiDAR's own proposals), as box_tracker gets them from image_fusion.
Run: .venv/bin/python benchmarks/bench_late_click.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from latte_ros.datasets.kitti import KittiRaw
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.fusion import frame_proposals
from latte_ros.ground import ground_under, segment_ground
from latte_ros.labels import LabelRecord
from latte_ros.msgs_util.pointcloud2 import finite_xyz_mask, xyz_array
from latte_ros.oneclick import annotate_click
from latte_ros.tracking import BoxTracker, TrackerConfig
from latte_ros.tracking_refit import step_with_refits
from latte_ros.tracking_replay import ReplayTracker, StepInputs

KITTI_RAW = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_raw_2011_09_26"


def step_inputs(frames) -> list[StepInputs]:
    """Each frame as box_tracker steps it: the LiDAR's proposals and the non-ground cloud."""
    out = []
    for frame in frames:
        xyz = xyz_array(frame.points[finite_xyz_mask(frame.points)]).astype(np.float64)
        ground = segment_ground(xyz)
        nonground = xyz[~ground.ground]
        under = ground_under(nonground, ground.heights_m[~ground.ground].astype(np.float32))
        out.append(StepInputs(frame.stamp_ns, frame_proposals(nonground, None, stamp_ns=frame.stamp_ns,
                                                               ground_under_points=under,
                                                               ground_xyz=xyz[ground.ground]), nonground))
    return out


def click_on(inputs: StepInputs) -> LabelRecord:
    """A person's click on the frame's first proposal, boxed as click_to_box boxes it."""
    target = inputs.measured[0].box
    cloud = inputs.nonground_xyz
    near = cloud[np.argmin(np.hypot(*(cloud[:, :2] - np.asarray(target.center[:2])).T))]
    result = annotate_click(cloud, near, None)
    return LabelRecord(frame=-1, cls=result.cls, box=result.box, source="click", stamp_ns=inputs.stamp_ns,
                       extra={"num_points": len(result.cluster_xyz)})


def main() -> None:
    frames = list(KittiRaw(KITTI_RAW)) if KITTI_RAW.is_dir() else list(Synthetic(SyntheticConfig(frames=21, seed=7)))
    source = "kitti_raw" if KITTI_RAW.is_dir() else "synthetic seed 7"
    inputs = step_inputs(frames)
    plain, replay = BoxTracker(TrackerConfig(min_hits=2, max_coast_s=0.5)), ReplayTracker(
        BoxTracker(TrackerConfig(min_hits=2, max_coast_s=0.5)), depth=20)
    plain_s = replay_s = 0.0
    for step in inputs:
        start = time.perf_counter()
        replay.step(step)
        replay_s += time.perf_counter() - start
    for step in inputs:
        start = time.perf_counter()
        step_with_refits(plain, step.stamp_ns, step.measured, step.nonground_xyz)
        plain_s += time.perf_counter() - start
    one_step_ms = plain_s / len(inputs) * 1e3
    snapshot = []
    for _ in range(50):
        start = time.perf_counter()
        replay.tracker.snapshot()
        snapshot.append(time.perf_counter() - start)
    print(f"{source}: {len(inputs)} frames, {len(replay.tracker.tracks)} tracks at the end")
    print(f"one step: {one_step_ms:.1f} ms plain, {replay_s / len(inputs) * 1e3:.1f} ms remembered "
          f"(snapshot {np.median(snapshot) * 1e3:.2f} ms)")
    held = sum(r.inputs.nonground_xyz.nbytes for r in replay.history)
    wide = sum(r.inputs.widened().nonground_xyz.nbytes for r in replay.history)
    print(f"the history's {len(replay.history)} clouds: {held / 2 ** 20:.1f} MiB held "
          f"({wide / 2 ** 20:.1f} MiB in float64, {held / wide:.2f}x)")
    for back in (1, 5, 10, 20):
        if back > len(replay.history):
            continue
        target = replay.history[-back].inputs.widened()
        state = replay.tracker.snapshot()
        history, click = list(replay.history), click_on(target)
        start = time.perf_counter()
        redone = replay.late(target.stamp_ns, [click])
        seconds = time.perf_counter() - start
        print(f"click {back:2d} frames back: {len(redone):2d} steps redone in {seconds * 1e3:6.1f} ms "
              f"({seconds * 1e3 / one_step_ms:4.1f}x one step)")
        replay.tracker.restore(state)  # each from the same state
        replay.history.clear()
        replay.history.extend(history)


if __name__ == "__main__":
    main()
