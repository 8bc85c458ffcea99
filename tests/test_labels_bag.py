"""The labels bag: a run's final labels as MarkerArrays a viewer replays, written atomically."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

import latte_ros.labels_bag as labels_bag
from latte_ros.geometry import Box3D
from latte_ros.io_util import replace_dir_atomic
from latte_ros.labels import LabelRecord
from latte_ros.labels_bag import LABELS_TOPIC, read_labels_bag, write_labels_bag
from latte_ros.msgs_util.markers import DELETEALL


def _record(frame: int, track_id: int, x: float, cls: str = "Car", source: str = "tracker",
            points: int | None = None) -> LabelRecord:
    return LabelRecord(frame=frame, cls=cls, box=Box3D((x, 2.0, -0.8), (4.1, 1.7, 1.5), 0.3 + 0.1 * frame, "os_sensor"),
                       track_id=track_id, score=0.8, source=source,
                       extra={"num_points": points} if points is not None else {})


def _frames() -> tuple[dict[int, list[LabelRecord]], dict[int, int]]:
    records = {0: [_record(0, 1, 10.0, points=120), _record(0, 2, 20.0, "Pedestrian", "backfill", 14)],
               1: [],
               2: [_record(2, 1, 11.0, source="manual")]}
    stamps = {0: 1_000_000_000, 1: 1_100_000_000, 2: 1_200_000_005}
    return records, stamps


def test_labels_bag_holds_each_frame_at_its_stamp(tmp_path):
    records, stamps = _frames()
    path = write_labels_bag(tmp_path / "bags" / "labels", records, stamps)
    read = read_labels_bag(path)
    assert list(read) == [stamps[k] for k in (0, 1, 2)]          # every frame, the empty one too
    for frame, stamp in stamps.items():
        ours, theirs = records[frame], read[stamp]
        assert [(r.frame, r.cls, r.track_id, r.source, r.extra) for r in theirs] == \
               [(r.frame, r.cls, r.track_id, r.source, r.extra) for r in ours]
        for a, b in zip(ours, theirs):
            np.testing.assert_allclose(b.box.center, a.box.center, atol=1e-9)
            np.testing.assert_allclose(b.box.size, a.box.size, atol=1e-9)
            assert b.box.yaw == pytest.approx(a.box.yaw, abs=1e-9)
            assert b.box.frame_id == "os_sensor"
    with AnyReader([path]) as reader:
        (connection,) = reader.connections
        assert (connection.topic, connection.msgtype) == (LABELS_TOPIC, "visualization_msgs/msg/MarkerArray")
        arrays = [reader.deserialize(raw, connection.msgtype) for _, _, raw in reader.messages([connection])]
    empty = arrays[1].markers
    # the empty frame clears the previous boxes, in the run's frame
    assert [int(m.action) for m in empty] == [DELETEALL] and empty[0].header.frame_id == "os_sensor"


def test_rewriting_replaces_the_bag_and_leaves_nothing_beside_it(tmp_path):
    records, stamps = _frames()
    path = tmp_path / "labels"
    write_labels_bag(path, records, stamps)
    records[1] = [_record(1, 7, 30.0, "Cyclist")]
    write_labels_bag(path, records, stamps)
    assert [(r.cls, r.track_id) for r in read_labels_bag(path)[stamps[1]]] == [("Cyclist", 7)]
    assert [p.name for p in tmp_path.iterdir()] == ["labels"]


def test_a_write_that_fails_midway_keeps_the_previous_bag(tmp_path, monkeypatch):
    records, stamps = _frames()
    path = write_labels_bag(tmp_path / "labels", records, stamps)
    real = labels_bag.boxes_to_marker_array
    calls = []

    def fails_on_the_third_frame(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise OSError("disk full")
        return real(*args, **kwargs)

    monkeypatch.setattr(labels_bag, "boxes_to_marker_array", fails_on_the_third_frame)
    changed = {k: [] for k in records}
    with pytest.raises(OSError, match="disk full"):
        write_labels_bag(path, changed, stamps)
    monkeypatch.undo()
    assert [len(v) for v in read_labels_bag(path).values()] == [2, 0, 1]   # the old bag, whole
    assert [p.name for p in tmp_path.iterdir()] == ["labels"]


def test_replace_dir_atomic_removes_leftovers_of_a_crash(tmp_path):
    target = tmp_path / "out"
    (tmp_path / ".out.abc").mkdir()
    (tmp_path / ".out.abc" / "new").mkdir()            # what a killed writer leaves
    replace_dir_atomic(target, lambda new: (new.mkdir(), (new / "a.txt").write_text("1")))
    assert (target / "a.txt").read_text() == "1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_reading_a_bag_without_the_topic_names_the_topics_it_has(tmp_path):
    records, stamps = _frames()
    path = write_labels_bag(tmp_path / "labels", records, stamps, topic="/other")
    with pytest.raises(ValueError, match=r"no topic /latte/labels.*'/other'"):
        read_labels_bag(path)
