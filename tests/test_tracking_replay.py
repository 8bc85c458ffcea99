"""A person's box for a frame already tracked: into its step, and the steps since redone."""

from __future__ import annotations

import numpy as np
import pytest

from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.evaluation import click_point_for
from latte_ros.fusion import frame_proposals
from latte_ros.geometry import Box3D, bev_iou
from latte_ros.ground import ground_under, segment_ground
from latte_ros.labels import LabelRecord
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.oneclick import annotate_click
from latte_ros.tracking import BoxTracker, TrackerConfig
from latte_ros.tracking_replay import LateError, ReplayTracker, StepInputs

NS = 1_000_000_000


def car(x: float, y: float, source: str = "proposal", length: float = 4.0) -> LabelRecord:
    record = LabelRecord(frame=-1, cls="Car", box=Box3D((x, y, -0.9), (length, 1.8, 1.5), 0.0), source=source)
    record.extra["num_points"] = 200
    return record


@pytest.fixture(scope="module")
def street():
    """The synthetic street's first 10 frames as the graph steps them (the proposals of the
    LiDAR alone, the non-ground cloud), and a click on frame 3's car that its proposal boxes worst."""
    inputs, clicked = [], None
    for frame in Synthetic(SyntheticConfig(frames=10, seed=7)):
        xyz = xyz_array(frame.points).astype(np.float64)
        ground = segment_ground(xyz)
        nonground = xyz[~ground.ground]
        under = ground_under(nonground, ground.heights_m[~ground.ground].astype(np.float32))
        boxes = frame_proposals(nonground, None, stamp_ns=frame.stamp_ns, ground_under_points=under,
                                ground_xyz=xyz[ground.ground])
        inputs.append(StepInputs(frame.stamp_ns, boxes, nonground))
        if frame.index == 3:
            cars = [g for g in frame.gt if g.cls == "Car" and g.box.contains(nonground).sum() >= 50]
            worst = min(cars, key=lambda g: max([bev_iou(g.box, b.box) for b in boxes] + [0.0]))
            result = annotate_click(nonground, click_point_for(worst.box, nonground), xyz[ground.ground], cls="Car")
            clicked = LabelRecord(frame=-1, cls="Car", box=result.box, source="click", stamp_ns=frame.stamp_ns,
                                  extra={"num_points": len(result.cluster_xyz)})
    return inputs, clicked


def _tracker() -> ReplayTracker:
    return ReplayTracker(BoxTracker(TrackerConfig(min_hits=2, max_coast_s=0.5)), depth=20)


def test_a_late_click_gives_the_labels_a_click_in_time_gives(street):
    """Clicked after frames 3-9 were tracked, frame 3's car is labelled from frame 3 on as if
    the click had joined frame 3's step; without it the labels are not the same."""
    inputs, clicked = street
    in_time, late, unclicked = _tracker(), _tracker(), _tracker()
    expected = [in_time.step(StepInputs(i.stamp_ns, i.measured + ([clicked] if k == 3 else []), i.nonground_xyz))
                for k, i in enumerate(inputs)]
    before = [unclicked.step(i) for i in inputs]
    for i in inputs:
        late.step(i)
    assert late.is_late(inputs[3].stamp_ns, [clicked])
    redone = late.late(inputs[3].stamp_ns, [clicked])
    assert [r.stamp_ns for r in redone] == [i.stamp_ns for i in inputs[3:]]
    assert [r.boxes for r in redone] == [e.boxes for e in expected[3:]]
    assert redone[-1].predictions == expected[-1].predictions
    on_car = [b for b in redone[0].boxes if b.extra.get("measured_by") == "click"]
    assert len(on_car) == 1 and bev_iou(on_car[0].box, clicked.box) > 0.95
    assert not any(b.extra.get("measured_by") == "click" for b in before[3].boxes)
    assert [r.boxes for r in redone] != [b.boxes for b in before[3:]]
    # a second late click on the same frame starts from the same remembered state
    again = late.late(inputs[3].stamp_ns, [])
    assert [r.boxes for r in again] == [e.boxes for e in expected[3:]]


def test_the_history_holds_a_float32_scan_in_float32_and_any_other_cloud_as_it_came(street):
    """The synthetic scan is float32 widened to float64: the history holds it in half the
    memory, and the redone steps (above) see it as it was; a cloud float32 would round is
    held as it came."""
    inputs, _ = street
    replay = _tracker()
    for i in inputs[:3]:
        replay.step(i)
    held = [r.inputs.nonground_xyz for r in replay.history]
    assert all(h.dtype == np.float32 and h.nbytes * 2 == i.nonground_xyz.nbytes for h, i in zip(held, inputs))
    assert all(np.array_equal(r.inputs.widened().nonground_xyz, i.nonground_xyz) and
               r.inputs.widened().nonground_xyz.dtype == np.float64 for r, i in zip(replay.history, inputs))
    fine = inputs[3].nonground_xyz + 1e-9  # no longer a float32 value
    replay.step(StepInputs(inputs[3].stamp_ns, inputs[3].measured, fine))
    assert replay.history[-1].inputs.nonground_xyz is fine
    assert StepInputs(0, []).compact().nonground_xyz is None


def test_a_late_click_on_a_frame_whose_step_never_came_gets_it_a_step():
    replay = _tracker()
    for k in (0, 1, 3):  # frame 2's proposals were lost
        replay.step(StepInputs(k * NS // 10, [car(10 + k, 0)]))
    redone = replay.late(2 * NS // 10, [car(-5, 6, source="click")])
    assert [r.stamp_ns for r in redone] == [2 * NS // 10, 3 * NS // 10]
    assert [round(b.box.center[1]) for b in redone[0].boxes if b.extra.get("measured_by") == "click"] == [6]
    assert 6 in [round(b.box.center[1]) for b in redone[1].boxes]  # a person began it: reported as it coasts
    assert [r.inputs.stamp_ns for r in replay.history] == [k * NS // 10 for k in range(4)]


def test_a_click_older_than_the_remembered_steps_is_refused_and_changes_nothing():
    replay = ReplayTracker(BoxTracker(TrackerConfig(min_hits=1)), depth=3)
    for k in range(6):
        replay.step(StepInputs(k * NS // 10, [car(10 + k, 0)]))
    state = replay.tracker.predict(6 * NS // 10)
    with pytest.raises(LateError, match="older than the last 3 tracked frames"):
        replay.late(NS // 10, [car(11, 0.5, source="click")])
    assert replay.tracker.predict(6 * NS // 10) == state
    # within them, the click measures the car (its running length moves towards the click's)
    (box,) = replay.late(3 * NS // 10, [car(13, 0.2, source="click", length=4.6)])[0].boxes
    assert box.extra["measured_by"] == "click" and box.box.size[0] > 4.2


def test_only_a_persons_boxes_are_late_and_a_source_that_starts_over_forgets_the_steps():
    replay = _tracker()
    for k in range(5):
        replay.step(StepInputs(k * NS // 10, [car(10 + k, 0)]))
    assert not replay.is_late(2 * NS // 10, [car(12, 0)])  # a machine's: a source started over
    assert not replay.is_late(6 * NS // 10, [car(16, 0, source="click")])  # not tracked yet
    assert replay.is_late(4 * NS // 10, [car(14, 0, source="correction")])
    replay.step(StepInputs(0, [car(10, 0)]))  # the bag plays again (0.4 s back: the tracker ignores it)
    assert len(replay.history) == 5
    later = 3 * NS
    replay.step(StepInputs(later, [car(10, 0)]))
    replay.step(StepInputs(0, [car(10, 0)]))  # 3 s back: the tracker resets, the steps are forgotten
    assert len(replay.history) == 1 and replay.history[0].inputs.stamp_ns == 0
    with pytest.raises(LateError):
        replay.late(NS // 10, [car(11, 0, source="click")])


def test_snapshot_and_restore_leave_the_snapshot_as_it_was():
    tracker = BoxTracker(TrackerConfig(min_hits=1))
    tracker.step(0, [car(10, 0)])
    state = tracker.snapshot()
    tracker.step(NS // 10, [car(11, 0)])
    tracker.restore(state)
    first = tracker.step(NS // 10, [car(11, 0)]).boxes
    tracker.restore(state)
    assert tracker.step(NS // 10, [car(11, 0)]).boxes == first
    assert state.tracks[0].kf.x[0, 0] == pytest.approx(10.0)
