"""Track consensus: one class and size per track, on sequences with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from latte_ros.geometry import Box3D
from latte_ros.labels import LabelRecord
from latte_ros.track_consensus import (ConsensusConfig, apply_consensus, online, resized_about_near_corner,
                                       track_shapes, weak_tracks)

TRUE_SIZE = (4.6, 1.85, 1.5)


def _car_frames() -> dict[int, list[LabelRecord]]:
    """A car driving towards the sensor along y = 4: far and seen end-on (completed to the
    typical 3.9 x 1.6 of a car, few points), then close and seen whole (many points). Each
    box's corner nearest the sensor is where the true car's is."""
    frames = {}
    for frame in range(8):
        x_near = 40.0 - 4.0 * frame           # the car's rear... its nearest end, m
        far = frame < 3
        size = (3.9, 1.6, 1.4) if far else TRUE_SIZE
        # true near corner: (x_near, 4 - w/2); the box is built around it
        centre = (x_near + size[0] / 2, 4.0 - TRUE_SIZE[1] / 2 + size[1] / 2, -1.0 + size[2] / 2)
        record = LabelRecord(frame, "Van" if frame == 4 else "Car", Box3D(centre, size, 0.0), track_id=3,
                             source="tracker", extra={"num_points": 25 if far else 400})
        frames[frame] = [record]
    return frames


def test_far_completed_boxes_take_the_close_views_size_about_their_seen_corner():
    consolidated = apply_consensus(_car_frames())
    for frame, (record,) in consolidated.items():
        assert record.cls == "Car", frame  # the one 'Van' frame is outvoted
        np.testing.assert_allclose(record.box.size, TRUE_SIZE, atol=1e-9)
        x_near = 40.0 - 4.0 * frame
        truth = Box3D((x_near + TRUE_SIZE[0] / 2, 4.0, -1.0 + TRUE_SIZE[2] / 2), TRUE_SIZE, 0.0)
        np.testing.assert_allclose(record.box.center, truth.center, atol=1e-9)


def test_weighted_median_ignores_a_few_frames_of_glimpses():
    # by count the far views are 3 of 8; by points they weigh 75 of 2075
    shapes = track_shapes([r for records in _car_frames().values() for r in records])
    assert shapes[3].size_lwh == pytest.approx(TRUE_SIZE)
    # without point counts a plain median: 5 of 8 frames are the close view, still the true size
    unweighted = {k: [LabelRecord(r.frame, r.cls, r.box, r.track_id, source=r.source) for r in v]
                  for k, v in _car_frames().items()}
    assert track_shapes([r for v in unweighted.values() for r in v])[3].size_lwh == pytest.approx(TRUE_SIZE)


def test_a_tall_car_some_frames_called_a_van_is_sized_by_its_car_frames_alone():
    """A tall car (1.8 m) seen close with its roof above the highest beam is called a van in
    those frames, and its box completed to a van's 5.1 x 1.9 x 2.2; those close frames hold
    most of the points. The track is a car by its frames' vote, and its size is the median of
    its car boxes: with the van boxes' points in, it was 2.2 m high (synthetic dseed1: every
    frame of that car cost a height operation)."""
    car_size, van_size = (4.1, 1.75, 1.8), (5.1, 1.9, 2.2)
    frames = {}
    for frame in range(9):
        van = frame >= 6  # the last 3 frames, close: 3 x 900 points against 6 x 100
        size = van_size if van else car_size
        frames[frame] = [LabelRecord(frame, "Van" if van else "Car",
                                     Box3D((30.0 - 2.0 * frame, 4.0, -1.0 + size[2] / 2), size, 0.0), track_id=5,
                                     source="tracker", extra={"num_points": 900 if van else 100})]
    shape = track_shapes([r for records in frames.values() for r in records])[5]
    assert shape.cls == "Car" and shape.size_lwh == pytest.approx(car_size)
    consolidated = apply_consensus(frames)
    assert all(record.cls == "Car" and record.box.size == pytest.approx(car_size)
               for (record,) in consolidated.values())


def test_the_corner_nearest_the_sensor_and_the_bottom_stay():
    box = Box3D((10.0, -5.0, -0.8), (3.9, 1.6, 1.4), np.deg2rad(30))
    resized = resized_about_near_corner(box, (4.8, 1.9, 1.7))
    nearest = min(box.bev_corners(), key=lambda c: np.hypot(*c))
    assert min(np.hypot(*(resized.bev_corners() - nearest).T)) < 1e-9
    assert resized.bottom_z == pytest.approx(box.bottom_z)
    assert resized.yaw == pytest.approx(box.yaw) and resized.size == pytest.approx((4.8, 1.9, 1.7))
    # the box grew away from the sensor: its centre is farther
    assert np.hypot(*resized.center[:2]) > np.hypot(*box.center[:2])


def test_consensus_is_idempotent_and_keeps_the_originals():
    frames = _car_frames()
    once = apply_consensus(frames)
    twice = apply_consensus(once)
    for frame in frames:
        assert [(r.cls, r.box, r.extra) for r in once[frame]] == [(r.cls, r.box, r.extra) for r in twice[frame]]
        restored = online(once[frame][0])
        original = frames[frame][0]
        assert restored.cls == original.cls and restored.box == original.box
        assert restored.extra == original.extra


def test_kinds_never_mix_and_a_persons_boxes_stay():
    frames = _car_frames()
    person = Box3D((8.0, -2.0, -0.9), (0.8, 0.6, 1.75), 0.0)
    hand = Box3D((20.0, 6.0, -0.2), (4.0, 1.7, 1.6), 0.1)
    for frame, records in frames.items():
        records.append(LabelRecord(frame, "Pedestrian" if frame else "Car", person, track_id=9, source="tracker"))
        records.append(LabelRecord(frame, "Car", hand, track_id=3, source="correction"))
    consolidated = apply_consensus(frames)
    for frame, records in consolidated.items():
        walker = next(r for r in records if r.track_id == 9)
        # a person's track stays a person's even if a frame called it a car; one size already
        assert walker.cls == ("Pedestrian" if frame else "Car") and walker.box == person
        corrected = next(r for r in records if r.source == "correction")
        assert corrected.box == hand and "online" not in corrected.extra


def test_switches_turn_each_part_off():
    frames = _car_frames()
    only_class = apply_consensus(frames, ConsensusConfig(size=False))
    assert only_class[0][0].box == frames[0][0].box and only_class[4][0].cls == "Car"
    only_size = apply_consensus(frames, ConsensusConfig(cls=False))
    assert only_size[4][0].cls == "Van" and only_size[0][0].box.size == pytest.approx(TRUE_SIZE)


def test_label_store_rewrites_its_files_once_and_keeps_the_calibration(tmp_path):
    from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
    from latte_ros.labels import read_jsonl
    from latte_ros.label_refine import refine_labels
    from latte_ros.recording import LabelStore

    calib = Synthetic(SyntheticConfig(frames=1))[0].calib
    store = LabelStore(tmp_path)
    store.calib = calib
    for frame, records in _car_frames().items():
        store.write_frame(frame, 1000 * frame, records)
    kitti_before = (tmp_path / "labels" / "kitti_object" / "label_2" / "000000.txt").read_text()
    reopened = LabelStore(tmp_path)  # as prelabel does once the graph is done: no camera topic
    assert reopened.calib is not None and reopened.calib.image_size == calib.image_size
    assert refine_labels(reopened) == (4, 0, 0)  # 3 far boxes resized, 1 'Van' renamed
    assert refine_labels(LabelStore(tmp_path)) == (0, 0, 0)  # a rerun (resume) changes nothing
    assert read_jsonl(tmp_path / "labels" / "jsonl" / "000000.jsonl")[0].box.size == pytest.approx(TRUE_SIZE)
    assert (tmp_path / "labels" / "kitti_object" / "label_2" / "000000.txt").read_text() != kitti_before
    tracking = (tmp_path / "labels" / "kitti_tracking" / "label_02" / "0000.txt").read_text().splitlines()
    assert len(tracking) == 8 and all(line.split()[2] == "Car" for line in tracking)


def test_a_track_too_wide_for_its_class_keeps_its_boxes_sizes():
    # close up, the car's cluster took the cyclist riding beside it: 2.4 m wide in most frames
    frames = _car_frames()
    for frame in range(3, 8):
        record = frames[frame][0]
        frames[frame] = [LabelRecord(frame, "Car", Box3D(record.box.center, (4.6, 2.4, 1.5), 0.0), track_id=3,
                                     source="tracker", extra={"num_points": 400})]
    shapes = track_shapes([r for records in frames.values() for r in records])
    assert shapes[3].cls == "Car" and shapes[3].size_lwh is None
    consolidated = apply_consensus(frames)
    assert all(consolidated[k][0].box == frames[k][0].box for k in frames)
    assert track_shapes([r for v in frames.values() for r in v], ConsensusConfig(max_size_std=5.0))[3].size_lwh \
        == pytest.approx((4.6, 2.4, 1.5))


def test_a_box_too_big_for_the_tracks_class_keeps_its_own():
    frames = _car_frames()
    frames[7] = [LabelRecord(7, "Truck", Box3D(frames[7][0].box.center, (8.0, 2.3, 2.4), 0.0), track_id=3,
                             source="tracker", extra={"num_points": 10})]
    consolidated = apply_consensus(frames, ConsensusConfig(size=False))
    assert consolidated[7][0].cls == "Truck" and consolidated[4][0].cls == "Car"


def _track(track_id: int, measured_by: list[str | None], source: str = "tracker") -> dict[int, list[LabelRecord]]:
    """One box per frame of a car at x = 10 + frame, measured by ``measured_by[frame]``."""
    return {frame: [LabelRecord(frame, "Car", Box3D((10.0 + frame, 3.0 * track_id, -0.9), (3.9, 1.6, 1.5), 0.0),
                                track_id=track_id, source=source if frame == 0 else "tracker",
                                extra={} if by is None else {"measured_by": by, "num_points": 100})]
            for frame, by in enumerate(measured_by)}


def test_a_track_one_proposal_began_and_only_its_own_refits_carried_is_dropped():
    """A false proposal on a hedge becomes a track its own re-fits carry for half a second:
    measured once by anything but them, it is dropped. Two proposals, a person's click, or
    boxes that do not say how they were measured (older label files) keep a track."""
    tracks = {1: ["proposal", "refit", "refit", "refit"], 2: ["proposal", "refit", "proposal", "refit"],
              3: ["click", "refit", "refit", "refit"], 4: [None, None, None, None]}
    frames: dict[int, list[LabelRecord]] = {}
    for track_id, measured_by in tracks.items():
        for frame, records in _track(track_id, measured_by).items():
            frames.setdefault(frame, []).extend(records)
    every = [r for records in frames.values() for r in records]
    assert weak_tracks(every, 2) == {1} and weak_tracks(every, 0) == set()
    kept = apply_consensus(frames)
    assert all(sorted(r.track_id for r in records) == [2, 3, 4] for records in kept.values())
    assert all(len(records) == 4 for records in apply_consensus(frames, ConsensusConfig(min_confirmed_frames=0)).values())
    # a box a person made in the track (accepted, corrected) keeps it whatever its measurements
    with_person = _track(1, ["proposal", "refit", "refit", "refit"], source="accepted")
    assert weak_tracks([r for records in with_person.values() for r in records], 2) == set()


def _person_track(speed_mps: float, frames: int = 8, track_id: int = 9) -> dict[int, list[LabelRecord]]:
    """A person-sized track 37 m off, moving along x at ``speed_mps``, boxed a pedestrian
    (0.85 x 0.66 x 1.5, its heading the motion's) as a rider far off is, whose bicycle's few
    points the box fit cannot tell from legs."""
    return {k: [LabelRecord(k, "Pedestrian", Box3D((37.0 + speed_mps * 0.1 * k, 9.0, -0.98), (0.85, 0.66, 1.5), 0.0),
                            track_id=track_id, source="tracker",
                            extra={"num_points": 21, "speed_mps": None if k == 0 else speed_mps})]
            for k in range(frames)}


def test_a_pedestrian_track_faster_than_a_jogger_is_a_cyclist_about_its_rider():
    riding = apply_consensus(_person_track(4.4))
    for frame, (record,) in riding.items():
        assert record.cls == "Cyclist"
        np.testing.assert_allclose(record.box.size, (1.76, 0.6, 1.5), atol=1e-9)
        # about the rider: the centre and the bottom stay (a corner would shift it 0.45 m)
        np.testing.assert_allclose(record.box.center, (37.0 + 0.44 * frame, 9.0, -0.98), atol=1e-9)
        assert online(record).cls == "Pedestrian"
    walking = apply_consensus(_person_track(1.4))
    assert all(r.cls == "Pedestrian" and r.box.size == (0.85, 0.66, 1.5) for (r,) in walking.values())
    glimpsed = apply_consensus(_person_track(4.4, frames=4))  # 3 speeds do not tell
    assert all(r.cls == "Pedestrian" for (r,) in glimpsed.values())
    # tracked in a moving sensor's frame, a walker's speed holds the sensor's: it tells nothing
    sensor_frame = apply_consensus(_person_track(4.4), ConsensusConfig(world_frame=False))
    assert all(r.cls == "Pedestrian" for (r,) in sensor_frame.values())
    unsized = apply_consensus(_person_track(4.4), ConsensusConfig(size=False))
    assert all(r.cls == "Cyclist" and r.box.size == (0.85, 0.66, 1.5) for (r,) in unsized.values())


def test_a_persons_boxes_are_resized_about_their_centres():
    """A walker the image model took for a cyclist in its first frames: those boxes are 1.76 m
    long, centred on the walker's points as a person's box is. Made the track's pedestrian
    size about the corner nearest the sensor, they would be set off 0.48 m; about the centre,
    they stay on the walker."""
    frames = {}
    for k in range(8):
        cyclist = k < 3
        size = (1.76, 0.6, 1.5) if cyclist else (0.8, 0.6, 1.5)
        frames[k] = [LabelRecord(k, "Cyclist" if cyclist else "Pedestrian", Box3D((12.0, 4.0 - 0.14 * k, -0.97), size,
                                                                                  2.1), track_id=6, source="tracker",
                                 extra={"num_points": 170})]
    for k, (record,) in apply_consensus(frames).items():
        assert record.cls == "Pedestrian"
        np.testing.assert_allclose(record.box.size, (0.8, 0.6, 1.5), atol=1e-9)
        np.testing.assert_allclose(record.box.center, (12.0, 4.0 - 0.14 * k, -0.97), atol=1e-9)
