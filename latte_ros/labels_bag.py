"""The final labels of a run as a bag: one MarkerArray per labelled frame, at its stamp.

The bags the label_recorder writes hold the boxes as the graph published them, frame by frame.
The label files are changed after the graph (track consensus and backfill), so a viewer that
replays the recorded bag would show boxes the labels no longer have. This bag holds exactly
what the label files hold; open it beside a recorded bag (same stamps, same frame ids), or
replay it alone.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from latte_ros.datasets.bag_writer import BagSink
from latte_ros.io_util import replace_dir_atomic
from latte_ros.labels import LabelRecord
from latte_ros.msgs_util.markers import boxes_to_marker_array, marker_array_to_boxes

LABELS_TOPIC = "/latte/labels"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
DEFAULT_FRAME_ID = "velodyne"


def _run_frame_id(records_by_frame: dict[int, list[LabelRecord]]) -> str:
    """The frame id most boxes of the run have: an empty frame's array gets it too, so a
    viewer clears that frame's boxes in the same fixed frame."""
    ids = Counter(r.box.frame_id for records in records_by_frame.values() for r in records if r.box.frame_id)
    return ids.most_common(1)[0][0] if ids else DEFAULT_FRAME_ID


def write_labels_bag(path: str | Path, records_by_frame: dict[int, list[LabelRecord]],
                     stamps_ns: dict[int, int], topic: str = LABELS_TOPIC) -> Path:
    """Write (or replace, atomically) the mcap bag at ``path``: for every frame of
    ``stamps_ns`` (frame index -> stamp), in stamp order, a MarkerArray of its boxes on
    ``topic``. A frame without boxes gets an array that only clears the previous boxes."""
    frame_id = _run_frame_id(records_by_frame)

    def build(new_path: Path) -> None:
        with BagSink(new_path, "mcap") as sink:
            for frame, stamp in sorted(stamps_ns.items(), key=lambda item: (item[1], item[0])):
                records = records_by_frame.get(frame, [])
                box_frame = next((r.box.frame_id for r in records if r.box.frame_id), frame_id)
                sink.write(topic, MARKER_ARRAY, boxes_to_marker_array(records, stamp, box_frame, sink.factory), stamp)

    return replace_dir_atomic(path, build)


def read_labels_bag(path: str | Path, topic: str = LABELS_TOPIC) -> dict[int, list[LabelRecord]]:
    """The labels of a labels bag (or of any bag's MarkerArray ``topic``): stamp (ns) -> its
    box records, in the order they were written."""
    from rosbags.highlevel import AnyReader

    out: dict[int, list[LabelRecord]] = {}
    with AnyReader([Path(path)]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        if not connections:
            raise ValueError(f"{path}: no topic {topic} (topics: {sorted({c.topic for c in reader.connections})})")
        for connection, stamp_ns, raw in reader.messages(connections):
            out[stamp_ns] = marker_array_to_boxes(reader.deserialize(raw, connection.msgtype))
    return out
