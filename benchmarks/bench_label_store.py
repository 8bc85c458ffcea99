"""Label files over a long run: the label recorder's time to write one frame (JSON lines, KITTI
object, progress, the KITTI tracking file every 25 frames) as the run grows, beside the
frame's JSON lines alone (the least a frame costs). A frame's write must not grow with the
run: at 10 Hz a 10-minute bag is 6000 frames.
Run: .venv/bin/python benchmarks/bench_label_store.py [FRAMES]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.geometry import Box3D
from latte_ros.labels import LabelRecord, write_jsonl
from latte_ros.recording import LabelStore

BOXES_PER_FRAME = 15
WINDOW = 100  # frames averaged at each point


def _records() -> list[LabelRecord]:
    return [LabelRecord(-1, "Car", Box3D((10.0 + k, 2.0, -0.9), (4.0, 1.8, 1.5), 0.1), track_id=k + 1,
                        source="tracker") for k in range(BOXES_PER_FRAME)]


def main(frames: int) -> None:
    calib = Synthetic(SyntheticConfig(frames=1)).calib
    records = _records()
    marks = sorted({WINDOW, frames // 4, frames // 2, frames})
    with tempfile.TemporaryDirectory() as folder:
        store = LabelStore(folder)
        store.calib = calib
        spent, started = [], time.perf_counter()
        for frame in range(frames):
            t0 = time.perf_counter()
            store.write_frame(frame, frame * 100_000_000, records)
            spent.append(time.perf_counter() - t0)
            if frame + 1 in marks:
                floor = []
                for _ in range(20):
                    t1 = time.perf_counter()
                    write_jsonl(Path(folder) / "floor.jsonl", records)
                    floor.append(time.perf_counter() - t1)
                per_frame = sum(spent[-WINDOW:]) / WINDOW
                jsonl = sum(floor) / len(floor)
                print(f"after {frame + 1:6d} frames: {1000 * per_frame:6.2f} ms per frame "
                      f"({per_frame / jsonl:5.1f}x its JSON lines alone, {1000 * jsonl:.2f} ms)")
        print(f"{frames} frames of {BOXES_PER_FRAME} boxes written in {time.perf_counter() - started:.1f} s")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 4000)
