"""Corrections of keyframes carried to the machine's boxes between them, on tracks with known
answers: deletions, classes, one size for a vehicle (not a walker's), a heading turned about."""

from __future__ import annotations

import math

import pytest

from latte_ros.geometry import Box3D
from latte_ros.label_spread import spread_corrections
from latte_ros.labels import LabelRecord


def _car(frame: int, track: int = 1, cls: str = "Car", size=(3.6, 1.7, 1.5), yaw: float = 0.0, y: float = 5.0,
         source: str = "tracker") -> LabelRecord:
    return LabelRecord(frame, cls, Box3D((10.0 + 0.5 * frame, y, -0.9), size, yaw), track_id=track, source=source)


def _machine(frames: int = 11) -> dict[int, list[LabelRecord]]:
    """Track 1, a car, in every frame; track 2, a false box, in frames 0-7; track 3, a walker."""
    return {k: [_car(k), *([_car(k, 2, y=-8.0)] if k <= 7 else []),
                _car(k, 3, "Pedestrian", (0.6, 0.6, 1.7), y=2.0)] for k in range(frames)}


def test_deletions_classes_and_a_vehicles_size_reach_the_frames_between():
    machine = _machine()
    longer = (4.4, 1.8, 1.5)
    keyframes = {
        0: [machine[0][0], machine[0][2]],                                   # track 2 deleted
        5: [LabelRecord(5, "Van", Box3D(machine[5][0].box.center, longer, 0.0), track_id=1, source="correction"),
            LabelRecord(5, "Cyclist", Box3D((12.5, 2.0, -0.9), (1.8, 0.6, 1.7), 0.0), track_id=3,
                        source="correction")],                                # track 2 deleted
        10: [machine[10][1]],                                                 # track 1 deleted
    }
    changed, counts = spread_corrections(machine, keyframes)
    assert sorted(changed) == [1, 2, 3, 4, 6, 7, 8, 9]
    for frame in (1, 2, 3, 4, 6, 7):
        assert 2 not in {r.track_id for r in changed[frame]}  # deleted on both sides (7: the one side)
    car = {frame: next(r for r in changed[frame] if r.track_id == 1) for frame in changed}
    assert car[1].cls == car[2].cls == "Car" and car[1].box == machine[1][0].box  # nearer the frame kept as was
    for frame in (3, 4, 6, 7, 8, 9):  # nearer frame 5, or frame 10 deleted it alone: kept, as frame 5 made it
        assert car[frame].cls == "Van" and car[frame].box.size == pytest.approx(longer)
        assert car[frame].extra["spread"]["machine"]["box"]["size"] == list(machine[frame][0].box.size)
        # resized about the corner nearest the sensor, the part it saw: the near rear corner stays
        assert car[frame].box.bev_corners().min(axis=0) == pytest.approx(machine[frame][0].box.bev_corners().min(axis=0))
    walker = next(r for r in changed[4] if r.track_id == 3)
    assert walker.cls == "Cyclist" and walker.box.size == pytest.approx((1.8, 0.6, 1.7))  # a cyclist: one size
    assert (counts.deleted, counts.reclassed) == (6, 10)  # track 2 in 1-4, 6, 7; the car in 3-9, the walker in 3-7


def test_a_keyframe_left_as_it_was_changes_nothing_between():
    # the machine's own sizes differ from frame to frame (a track the consensus could not give one size)
    machine = {k: [_car(k, size=(4.2 if k % 2 == 0 else 3.6, 1.7, 1.5))] for k in range(5)}
    changed, counts = spread_corrections(machine, {0: machine[0], 4: machine[4]})
    assert changed == {} and (counts.resized, counts.reclassed) == (0, 0)


def test_a_walkers_size_and_a_person_made_box_are_left():
    machine = _machine(6)
    drawn = _car(2, 9, source="correction")
    machine[2].append(drawn)
    wider = LabelRecord(5, "Pedestrian", Box3D(machine[5][2].box.center, (1.1, 0.7, 1.8), 0.0), track_id=3,
                        source="correction")
    changed, _ = spread_corrections(machine, {0: machine[0], 5: [machine[5][0], machine[5][1], wider]})
    assert all(r.box.size == (0.6, 0.6, 1.7) for frame in changed for r in changed[frame] if r.track_id == 3)
    assert drawn in machine[2] and (2 not in changed or drawn in changed[2])


def test_a_heading_turned_about_turns_the_frames_between():
    machine = {k: [_car(k, yaw=0.1)] for k in range(6)}
    turned = LabelRecord(0, "Car", Box3D(machine[0][0].box.center, (3.6, 1.7, 1.5), 0.1 + math.pi - 0.05),
                         track_id=1, source="correction")
    changed, counts = spread_corrections(machine, {0: [turned], 5: [machine[5][0]]})
    assert [math.remainder(changed[k][0].box.yaw - 0.1 - math.pi, 2 * math.pi) for k in (1, 2)] == pytest.approx([0, 0])
    assert 3 not in changed and 4 not in changed  # nearer frame 5, which the person left
    assert counts.turned == 2


def test_an_object_drawn_in_two_keyframes_gets_boxes_between_unless_one_covers_it():
    machine = {k: [_car(k)] for k in range(6)}
    drawn = [LabelRecord(k, "Pedestrian", Box3D((4.0 + 0.2 * k, -3.0, -1.0), (0.6, 0.6, 1.7), 0.1 * k), track_id=50,
                         source="correction") for k in (0, 5)]
    machine[3].append(LabelRecord(3, "Pedestrian", Box3D((4.6, -3.0, -1.0), (0.6, 0.6, 1.7), 0.3), track_id=7,
                                  source="tracker"))  # the machine saw it here, as track 7
    changed, counts = spread_corrections(machine, {0: [machine[0][0], drawn[0]], 5: [machine[5][0], drawn[1]]},
                                         stamps={k: 100 * k for k in range(6)})
    made = {k: [r for r in changed.get(k, []) if r.track_id == 50] for k in range(1, 5)}
    assert [len(made[k]) for k in (1, 2, 3, 4)] == [1, 1, 0, 1] and counts.interpolated == 3
    assert made[2][0].box.center == pytest.approx((4.4, -3.0, -1.0)) and made[2][0].box.yaw == pytest.approx(0.2)
    assert made[2][0].source == "interpolated" and made[2][0].stamp_ns == 200
    again, _ = spread_corrections({**machine, **changed}, {0: [machine[0][0]], 5: [machine[5][0], drawn[1]]})
    assert not any(r.track_id == 50 for k in again for r in again[k])  # gone once a keyframe has it no more
