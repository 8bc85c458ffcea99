"""Corrections made in SUSTechPOINTS come back: what was kept stays the machine's record, what
a person changed, drew or deleted is counted and written to every label file; a malformed
file changes nothing, and a rerun of prelabel does not undo the corrections."""

from __future__ import annotations

import io
import json

import pytest

from latte_ros.cli import main as cli_main
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.export_sustech import export_sustechpoints
from latte_ros.import_sustech import CORRECTION_SOURCE, CorrectionsError, import_sustechpoints
from latte_ros.labels import LabelRecord, read_jsonl
from latte_ros.labels_bag import read_labels_bag
from latte_ros.recording import LabelStore


@pytest.fixture(scope="module")
def frames():
    return list(Synthetic(SyntheticConfig(frames=3)))


def _exported(tmp_path, frames, missed: tuple[int, int] = (-1, -1)):
    """``missed``: (frame, track) the machine did not box."""
    store = LabelStore(tmp_path / "run")
    store.source = "synthetic"
    for frame in frames:
        machine = [LabelRecord(frame.index, r.cls, r.box, track_id=k + 1, score=0.9, source="tracker",
                               extra={"num_points": 100 + k}) for k, r in enumerate(frame.gt)
                   if r.box is not None and (frame.index, k + 1) != missed]
        store.write_frame(frame.index, frame.stamp_ns, machine, frame.calib)
    store.write_labels_bag()
    export_sustechpoints(store, frames, tmp_path / "data", "street")
    return LabelStore(tmp_path / "run"), tmp_path / "data" / "street" / "label"


def _edit(path, change) -> None:
    objects = json.loads(path.read_text())
    change(objects)
    path.write_text(json.dumps(objects))


def test_labels_back_unchanged_keep_the_machine_records(tmp_path, frames):
    store, _ = _exported(tmp_path, frames)
    jsonl = {p.name: p.read_text() for p in (tmp_path / "run" / "labels" / "jsonl").iterdir()}
    result = import_sustechpoints(store, tmp_path / "data", "street")
    assert (result.frames, result.changed, result.added, result.deleted) == (3, 0, 0, 0)
    assert result.kept == result.boxes_before == sum(len(f.gt) for f in frames)
    assert {p.name: p.read_text() for p in (tmp_path / "run" / "labels" / "jsonl").iterdir()} == jsonl
    assert LabelStore(tmp_path / "run").corrected


def test_corrections_are_counted_and_written_to_every_label_file(tmp_path, frames):
    store, labels = _exported(tmp_path, frames)
    before = store.by_frame()[1]
    top_id = store.max_track_id

    def correct(objects):
        objects[0]["psr"]["position"]["x"] += 0.4
        objects[1]["obj_type"] = "Van"
        del objects[2]
        objects.append({"obj_id": "walker", "obj_type": "Pedestrian",
                        "psr": {"position": {"x": 6, "y": 4, "z": -1}, "scale": {"x": .6, "y": .6, "z": 1.7},
                                "rotation": {"x": 0.04, "y": 0, "z": 1.0}}})

    _edit(labels / "000001.json", correct)
    _edit(labels / "000002.json", lambda objects: objects.append(
        {"obj_id": "walker", "obj_type": "Pedestrian", "psr": {"position": {"x": 6.5, "y": 4, "z": -1},
                                                              "scale": {"x": .6, "y": .6, "z": 1.7},
                                                              "rotation": {"x": 0, "y": 0, "z": 1.0}}}))
    result = import_sustechpoints(store, tmp_path / "data", "street")
    assert (result.changed, result.reclassed, result.deleted, result.added, result.tilted) == (2, 1, 1, 2, 1)
    after = read_jsonl(tmp_path / "run" / "labels" / "jsonl" / "000001.jsonl")
    moved, reclassed = after[0], after[1]
    assert moved.source == CORRECTION_SOURCE and moved.box.center[0] == pytest.approx(before[0].box.center[0] + 0.4)
    assert moved.track_id == before[0].track_id and moved.extra["machine"]["box"]["center"] == list(before[0].box.center)
    assert reclassed.cls == "Van" and reclassed.extra["machine"]["class"] == before[1].cls
    assert before[2].track_id not in {r.track_id for r in after}
    assert after[2] == before[3] and after[2].extra == before[3].extra  # the untouched keep their record
    walker = [r for r in after if r.cls == "Pedestrian" and r.source == CORRECTION_SOURCE]
    walker2 = [r for r in read_jsonl(tmp_path / "run" / "labels" / "jsonl" / "000002.jsonl")
               if r.source == CORRECTION_SOURCE]
    assert walker[0].track_id == walker2[0].track_id > top_id  # one object drawn in two frames: one track
    assert walker[0].stamp_ns == frames[1].stamp_ns
    kitti = (tmp_path / "run" / "labels" / "kitti_object" / "label_2" / "000001.txt").read_text()
    assert kitti.split("\n")[1].startswith("Van ")
    tracking = (tmp_path / "run" / "labels" / "kitti_tracking" / "label_02" / "0000.txt").read_text()
    assert f" {walker[0].track_id} Pedestrian " in tracking
    bag = read_labels_bag(tmp_path / "run" / "bags" / "labels")
    assert [r.cls for r in bag[frames[1].stamp_ns]] == [r.cls for r in after]
    assert LabelStore(tmp_path / "run").max_track_id == walker[0].track_id  # a resumed run numbers after it


def test_a_box_copied_to_a_frame_the_machine_missed_keeps_its_track(tmp_path, frames):
    """In the tool, obj_id is the object: a person pastes track 1's box into frame 2, where the
    machine missed it; a second paste there is another object, and so is each without an id."""
    store, labels = _exported(tmp_path, frames, missed=(2, 1))
    track_1 = next(o for o in json.loads((labels / "000001.json").read_text()) if o["obj_id"] == "1")
    unnamed = [dict(track_1, obj_id=None), {k: v for k, v in track_1.items() if k != "obj_id"}]
    _edit(labels / "000002.json", lambda objects: objects.extend([track_1, track_1, *unnamed]))
    top_id = store.max_track_id
    result = import_sustechpoints(store, tmp_path / "data", "street")
    assert (result.added, result.changed, result.deleted) == (4, 0, 0)
    ids = [r.track_id for r in read_jsonl(tmp_path / "run" / "labels" / "jsonl" / "000002.jsonl")]
    assert ids.count(1) == 1 and len(set(ids)) == len(ids)  # objects without an id are objects of their own
    assert sorted(ids)[-3:] == [top_id + 1, top_id + 2, top_id + 3]


def test_keyframes_come_back_from_their_scenes_and_carry_to_the_frames_between(tmp_path, frames):
    from latte_ros.export_sustech import SceneLayout

    store, _ = _exported(tmp_path, frames)
    export_sustechpoints(store, frames, tmp_path / "keys", SceneLayout("street", every=2, scene_frames=1))
    false_id = store.by_frame()[0][-1].track_id
    for keyframe in ("street_000/label/000000.json", "street_001/label/000002.json"):
        _edit(tmp_path / "keys" / keyframe, lambda objects: objects.pop())  # the last box: gone in both
    _edit(tmp_path / "keys" / "street_000" / "label" / "000000.json",
          lambda objects: objects[0].__setitem__("obj_type", "Van"))
    result = import_sustechpoints(store, tmp_path / "keys", "street")
    assert result.scenes == ["street_000", "street_001"] and result.missing == [1]
    assert (result.frames, result.deleted) == (2, 2)
    between = read_jsonl(tmp_path / "run" / "labels" / "jsonl" / "000001.jsonl")
    assert false_id not in {r.track_id for r in between}  # deleted in the keyframes on both sides
    assert between[0].cls == "Van" and between[0].source == "tracker" and "spread" in between[0].extra
    assert (result.spread.deleted, result.spread.reclassed) == (1, 1)


def test_a_size_carried_between_keyframes_keeps_the_corner_nearest_the_lidar_where_the_run_put_it(tmp_path, frames):
    import numpy as np

    from latte_ros.export_sustech import SceneLayout

    store, _ = _exported(tmp_path, frames)
    car = next(r for r in store.by_frame()[1] if r.cls == "Car")
    # a LiDAR mirrored through the car from the origin sees the corner opposite the origin's
    sensor_xy = 2 * np.asarray(car.box.center[:2])
    store.save_sensor_xyz((float(sensor_xy[0]), float(sensor_xy[1]), 1.9))
    export_sustechpoints(store, frames, tmp_path / "keys", SceneLayout("street", every=2, scene_frames=1))

    def longer(objects):
        target = next(o for o in objects if o["obj_id"] == str(car.track_id))
        target["psr"]["scale"]["x"] += 1.0

    for keyframe in ("street_000/label/000000.json", "street_001/label/000002.json"):
        _edit(tmp_path / "keys" / keyframe, longer)
    import_sustechpoints(LabelStore(tmp_path / "run"), tmp_path / "keys", "street")
    between = next(r for r in read_jsonl(tmp_path / "run" / "labels" / "jsonl" / "000001.jsonl")
                   if r.track_id == car.track_id)
    assert between.box.size[0] == pytest.approx(car.box.size[0] + 1.0, abs=1e-3)
    seen = car.box.bev_corners()[np.argmin(np.hypot(*(car.box.bev_corners() - sensor_xy).T))]
    assert np.min(np.hypot(*(between.box.bev_corners() - seen).T)) < 1e-3
    origin_side = car.box.bev_corners()[np.argmin(np.hypot(*car.box.bev_corners().T))]
    assert np.min(np.hypot(*(between.box.bev_corners() - origin_side).T)) > 0.5


def test_the_lidar_position_a_run_saved_reads_back_and_a_broken_file_is_named(tmp_path):
    store = LabelStore(tmp_path / "run")
    assert store.sensor_xyz == (0.0, 0.0, 0.0) and store.sensor_xy == (0.0, 0.0)  # a run that saved none
    store.save_sensor_xyz((1.2, 0.0, 1.9))
    assert LabelStore(tmp_path / "run").sensor_xyz == (1.2, 0.0, 1.9)
    store.save_sensor_xyz(None)  # a merged cloud
    assert LabelStore(tmp_path / "run").sensor_xyz is None and LabelStore(tmp_path / "run").sensor_xy == (0.0, 0.0)
    store.sight_path.write_text('{"sensor_xyz": [1, 2]}')
    with pytest.raises(ValueError, match="sight.json"):
        LabelStore(tmp_path / "run")


def test_a_malformed_label_file_imports_nothing(tmp_path, frames):
    store, labels = _exported(tmp_path, frames)
    _edit(labels / "000000.json", lambda objects: objects[0].__setitem__("obj_type", "Truck"))
    _edit(labels / "000002.json", lambda objects: objects[0]["psr"].pop("scale"))
    jsonl = {p.name: p.read_text() for p in (tmp_path / "run" / "labels" / "jsonl").iterdir()}
    with pytest.raises(CorrectionsError, match="000002.json: missing psr.scale.x; nothing was imported"):
        import_sustechpoints(store, tmp_path / "data", "street")
    assert {p.name: p.read_text() for p in (tmp_path / "run" / "labels" / "jsonl").iterdir()} == jsonl
    assert not LabelStore(tmp_path / "run").corrected
    with pytest.raises(CorrectionsError, match="no label file.*scenes there: street; name one with --scene"):
        import_sustechpoints(store, tmp_path / "data", "another_scene")


def test_prelabel_run_again_keeps_the_corrections(tmp_path, frames, capsys):
    """Its track consensus and backfill would bring back what a person deleted."""
    from latte_ros.prelabel import run_prelabel

    store, labels = _exported(tmp_path, frames)
    _edit(labels / "000001.json", lambda objects: objects.pop(0))
    assert cli_main(["import", str(tmp_path / "run"), "--from", str(tmp_path / "data"), "--scene", "street"]) == 0
    assert "1 deleted" in capsys.readouterr().out
    corrected = {p.name: p.read_text() for p in (tmp_path / "run" / "labels" / "jsonl").iterdir()}
    log = io.StringIO()
    result = run_prelabel("synthetic", tmp_path / "run", synthetic_frames=3, stream=log)
    assert result.code == 0 and "not run again" in log.getvalue(), log.getvalue()
    assert {p.name: p.read_text() for p in (tmp_path / "run" / "labels" / "jsonl").iterdir()} == corrected
