"""Backfill: tracks carried back over the frames before their first box, on synthetic scans
with exact ground truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.geometry import bev_iou
from latte_ros.labels import LabelRecord
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.track_backfill import BACKFILL_SOURCE, BackfillConfig, backfill, needed_frames

FIRST = 6  # the tracker "first saw" the objects here


@pytest.fixture(scope="module")
def scene():
    dataset = Synthetic(SyntheticConfig(frames=12, seed=7))
    frames = [dataset[k] for k in range(len(dataset))]
    points = {f.index: _xyz(f.points) for f in frames}
    return frames, points


def _xyz(points) -> np.ndarray:
    xyz = xyz_array(points, np.float64)
    return xyz[np.all(np.isfinite(xyz), axis=1)]


def _moving_objects(frames, points) -> list[int]:
    """GT tracks that move and hold many points in every frame: each could be carried back."""
    first, last = frames[0].gt, frames[-1].gt
    ids = []
    for r in first:
        later = next((g for g in last if g.track_id == r.track_id), None)
        if later is None or np.hypot(*np.subtract(later.box.center[:2], r.box.center[:2])) < 2.0:
            continue
        if all(next(g for g in f.gt if g.track_id == r.track_id).box.contains(points[f.index]).sum() >= 50
               for f in frames):
            ids.append(r.track_id)
    return ids


def _tracker_labels(frames, ids, first=FIRST) -> dict[int, list[LabelRecord]]:
    """Boxes as a tracker that found the objects at frame ``first`` reports them: GT boxes."""
    return {f.index: [LabelRecord(f.index, r.cls, r.box, track_id=100 + r.track_id, source="tracker")
                      for r in f.gt if r.track_id in ids and f.index >= first] for f in frames}


def test_moving_objects_are_carried_back_onto_their_true_boxes(scene):
    frames, points = scene
    ids = _moving_objects(frames, points)
    assert ids, "the scene should have moving objects"
    labels = _tracker_labels(frames, ids)
    capped = BackfillConfig(max_frames=5)
    assert needed_frames(labels, capped) == set(range(FIRST - 5, FIRST))
    assert needed_frames(labels) == set(range(0, FIRST))  # the default reaches the first frame
    filled = backfill(labels, points.get, capped)
    for f in frames[FIRST - 5:FIRST]:
        added = [r for r in filled[f.index] if r.source == BACKFILL_SOURCE]
        # at constant velocity from the first two boxes: an object that speeds up or turns is
        # lost after a few frames, never followed off its points
        assert len(added) == len(ids) if f.index >= FIRST - 3 else len(added) >= 0.8 * len(ids), f.index
        for record in added:
            truth = next(g for g in f.gt if g.track_id == record.track_id - 100)
            assert record.cls == truth.cls and bev_iou(record.box, truth.box) > 0.5, (f.index, record)
            assert record.extra["num_points"] >= 5
    assert not any(r.source == BACKFILL_SOURCE for f in frames[:FIRST - 5] for r in filled[f.index])  # max_frames
    # every box the tracker made is still there, unchanged
    assert all(set(labels[k]) <= set(filled[k]) for k in labels)


def test_a_vehicles_carried_boxes_keep_its_tracks_size(scene):
    """A re-fit grows to hold all its region took in; a vehicle's carried box keeps the
    track's size about the corner the LiDAR saw, and lies on the truth as well or better."""
    frames, points = scene
    ids = [t for t in _moving_objects(frames, points)
           if next(g for g in frames[0].gt if g.track_id == t).cls in ("Car", "Van", "Truck")]
    assert ids, "the scene should have moving vehicles"
    labels = _tracker_labels(frames, ids)
    scores = {}
    for keep in (False, True):
        filled = backfill(labels, points.get, BackfillConfig(max_frames=5, keep_vehicle_size=keep))
        ious = []
        for f in frames[FIRST - 5:FIRST]:
            for record in (r for r in filled[f.index] if r.source == BACKFILL_SOURCE):
                truth = next(g for g in f.gt if g.track_id == record.track_id - 100)
                ious.append(bev_iou(record.box, truth.box))
                if keep:
                    assert record.box.size == pytest.approx(truth.box.size, abs=1e-6)  # the anchor's: GT's
        scores[keep] = float(np.mean(ious))
    assert scores[True] >= scores[False] - 0.01, scores


def test_again_gives_the_same_labels(scene):
    frames, points = scene
    labels = _tracker_labels(frames, _moving_objects(frames, points))
    once = backfill(labels, points.get)
    assert backfill(once, points.get) == once


def test_short_tracks_and_frames_without_points_are_not_carried_back(scene):
    frames, points = scene
    ids = _moving_objects(frames, points)
    short = _tracker_labels(frames, ids, first=len(frames) - 3)  # 3 frames: below min_track_frames
    assert not needed_frames(short)
    assert backfill(short, points.get) == short
    labels = _tracker_labels(frames, ids)
    no_points = backfill(labels, lambda frame: np.zeros((0, 3)))
    assert no_points == labels
    # the points of frame FIRST-2 cannot be read: the track is carried back one frame only
    partly = backfill(labels, lambda frame: None if frame == FIRST - 2 else points[frame])
    assert {k for k, v in partly.items() if any(r.source == BACKFILL_SOURCE for r in v)} == {FIRST - 1}


def test_a_track_measured_before_it_was_reported_counts_those_frames(scene):
    """A walker the LiDAR proposed is reported once it has moved for 0.8 s: near a run's end
    that leaves it 3 boxes, though the tracker measured it in 8 frames (``extra.hits``)."""
    frames, points = scene
    ids = _moving_objects(frames, points)
    first = len(frames) - 3
    short = _tracker_labels(frames, ids, first=first)
    reported_late = {k: [replace(r, extra={"hits": 6 + k - first}) for r in records] for k, records in short.items()}
    assert needed_frames(reported_late) == set(range(0, first))
    filled = backfill(reported_late, points.get, BackfillConfig(max_frames=3))
    for k in range(first - 3, first):
        added = [r for r in filled[k] if r.source == BACKFILL_SOURCE]
        assert len(added) == len(ids), k
        for record in added:
            truth = next(g for g in frames[k].gt if g.track_id == record.track_id - 100)
            assert bev_iou(record.box, truth.box) > 0.5, (k, record)
    # measured in 4 frames in all (one before its 3 boxes): still too short
    once_before = {k: [replace(r, extra={"hits": 2 + k - first}) for r in records] for k, records in short.items()}
    assert backfill(once_before, points.get) == once_before


def test_a_box_is_not_carried_onto_another_objects_box(scene):
    frames, points = scene
    ids = _moving_objects(frames, points)
    labels = _tracker_labels(frames, ids)
    # another object's box already stands where the first track would be carried to
    target = FIRST - 1
    truth = next(g for g in frames[target].gt if g.track_id == ids[0])
    labels[target] = [LabelRecord(target, truth.cls, truth.box, track_id=7, source="tracker")]
    filled = backfill(labels, points.get, BackfillConfig())
    assert [r.track_id for r in filled[target] if r.source == BACKFILL_SOURCE] == [100 + i for i in ids[1:]]


def test_label_store_refine_writes_the_carried_boxes_once(tmp_path, scene):
    from latte_ros.labels import read_jsonl
    from latte_ros.label_refine import refine_labels
    from latte_ros.recording import LabelStore

    frames, points = scene
    ids = _moving_objects(frames, points)
    store = LabelStore(tmp_path)
    for frame, records in _tracker_labels(frames, ids).items():
        store.write_frame(frame, 1000 * frame, records)
    changed, added, _ = refine_labels(LabelStore(tmp_path), points_of=points.get, backfill_config=BackfillConfig())
    assert added >= 4.5 * len(ids) and changed >= added
    written = read_jsonl(tmp_path / "labels" / "jsonl" / f"{FIRST - 1:06d}.jsonl")
    assert sum(r.source == BACKFILL_SOURCE for r in written) == len(ids)
    assert all(r.stamp_ns == 1000 * (FIRST - 1) for r in written)
    assert refine_labels(LabelStore(tmp_path), points_of=points.get, backfill_config=BackfillConfig()) == (0, 0, 0)


def test_the_backfill_segments_the_ground_as_its_config_says(scene):
    """The re-fits stand on the ground segmentation the run was configured with: a threshold
    that calls everything up to 2.5 m above the road ground leaves no object points to fit."""
    from latte_ros.ground import GroundConfig

    frames, points = scene
    labels = _tracker_labels(frames, _moving_objects(frames, points))
    default = BackfillConfig()
    flat = default.with_ground(GroundConfig(distance_threshold_m=2.5))
    count = lambda filled: sum(r.source == BACKFILL_SOURCE for records in filled.values() for r in records)  # noqa: E731
    assert count(backfill(labels, points.get, default)) >= 5
    assert count(backfill(labels, points.get, flat)) == 0
