"""``latte-ros demo``: a new user's first minute, with no data or model to fetch.

Generates the synthetic default sequence, pre-labels it through the real node graph (player,
ground_segmentation, image_fusion with the shipped synthetic segmenter, box_tracker,
label_recorder, each its own process, lockstep), then scores the written labels against the
scene's exact ground truth: per class precision, recall, mean BEV IoU of matches and the
operations a person would still need per object.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.evaluation import format_table, fusion_summary
from latte_ros.evaluation_fusion import evaluate_boxes
from latte_ros.prelabel import print_summary, run_prelabel
from latte_ros.recording import LabelStore
from latte_ros.track_backfill import without_backfill
from latte_ros.track_consensus import online


def _clear_previous_demo(out: Path) -> None:
    """Each demo starts fresh; only a folder an earlier demo wrote is removed."""
    progress = out / "progress.json"
    if not out.exists():
        return
    try:
        earlier_demo = json.loads(progress.read_text()).get("source") == "synthetic"
    except (OSError, ValueError):
        earlier_demo = False
    if not earlier_demo:
        raise FileExistsError(f"{out} exists and is not an earlier demo's output: choose another --out")
    shutil.rmtree(out)


def run_demo(frames: int = 30, seed: int = 7, out: str | Path = "latte_demo") -> int:
    out = Path(out).resolve()
    try:
        _clear_previous_demo(out)
    except FileExistsError as error:
        print(f"latte-ros demo: {error}", file=sys.stderr)
        return 2
    print(f"demo: pre-labelling {frames} synthetic frames (seed {seed}) through the node graph into {out}",
          flush=True)
    result = run_prelabel("synthetic", out, model="synthetic", synthetic_frames=frames, synthetic_seed=seed)
    print_summary(result, out)
    if result.code:
        print(f"latte-ros demo: the pre-labelling run failed (code {result.code})", file=sys.stderr)
        return result.code
    boxes_by_frame: dict[int, list] = {frame: [] for frame in range(result.frames_total)}
    for record in LabelStore(out).all_records():
        boxes_by_frame[record.frame].append(record)
    dataset = Synthetic(SyntheticConfig(frames=frames, seed=seed))
    report = evaluate_boxes(dataset, boxes_by_frame, "prelabel")
    print(format_table(report))
    print(fusion_summary(report))
    whole = evaluate_boxes(dataset, boxes_by_frame, "prelabel", full_scan=True)["overall"]
    print(f"demo: over the whole scan, outside the camera's view too: {whole['ops_per_instance']:.3f} operations "
          f"per object for {whole['instances']} objects (precision {whole['precision']:.3f}, recall "
          f"{whole['recall']:.3f}; the LiDAR's own proposals box the vehicles there, and the people once "
          f"they move)")
    tracker_boxes = {k: [online(r) for r in v] for k, v in without_backfill(boxes_by_frame).items()}
    per_frame = evaluate_boxes(dataset, tracker_boxes, "prelabel")
    print(f"demo: the tracker's per-frame boxes of the tracks kept, before the track consensus and backfill: "
          f"{per_frame['overall']['ops_per_instance']:.3f} operations per object "
          f"(now {report['overall']['ops_per_instance']:.3f})")
    print(f"demo: open {out / 'bags' / 'prelabel_000'} with {out / 'bags' / 'labels'} (mcap) in Foxglove or "
          f"Lichtblick: /latte/points/labeled coloured by 'label', the final labels on /latte/labels "
          f"(the graph's per-frame boxes on /latte/tracker/boxes); label files in {out / 'labels'}")
    print(f"demo: to correct the labels in SUSTechPOINTS: latte-ros export {out} --to SUSTECHPOINTS/data, "
          f"then latte-ros import {out} --from SUSTECHPOINTS/data")
    return 0
