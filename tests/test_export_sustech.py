"""SUSTechPOINTS export: the tool's conventions (boxes, camera, clouds) checked against its
own KITTI converter's formulas and against projections, on the synthetic scene and the real
KITTI frames; nothing a person corrected there is overwritten."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from latte_ros.cli import main as cli_main
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.export_sustech import ExportError, export_sustechpoints
from latte_ros.labels import LabelRecord
from latte_ros.pcd import PcdError, pcd_bytes, read_pcd
from latte_ros.recording import LabelStore


def _store_of_gt(root, frames, source: str = "") -> LabelStore:
    store = LabelStore(root)
    store.source = source or store.source
    for frame in frames:
        gt = [LabelRecord(frame.index, r.cls, r.box, track_id=k + 1, source="tracker")
              for k, r in enumerate(frame.gt) if r.box is not None]
        store.write_frame(frame.index, frame.stamp_ns, gt, frame.calib)
    return store


def _sustech_pixels(calib_json: dict, points_xyz: np.ndarray) -> np.ndarray:
    """How SUSTechPOINTS projects: intrinsic @ (extrinsic @ [p, 1])[:3], divided by depth."""
    extrinsic = np.array(calib_json["extrinsic"]).reshape(4, 4)
    intrinsic = np.array(calib_json["intrinsic"]).reshape(3, 3)
    camera = (np.hstack([points_xyz, np.ones((len(points_xyz), 1))]) @ extrinsic.T)[:, :3]
    pixels = camera @ intrinsic.T
    return pixels[:, :2] / pixels[:, 2:3]


def test_pcd_is_binary_float32_with_finite_points_only():
    cloud = np.zeros(4, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("intensity", "f4"), ("ring", "u2")])
    cloud["x"], cloud["y"], cloud["z"], cloud["intensity"] = [1, 2, np.nan, 4], [5, 6, 7, 8], [-1, -2, -3, -4], 0.5
    data = pcd_bytes(cloud)
    header, body = data.split(b"DATA binary\n")
    assert header.decode().splitlines()[1:] == [
        "VERSION 0.7", "FIELDS x y z intensity", "SIZE 4 4 4 4", "TYPE F F F F", "COUNT 1 1 1 1",
        "WIDTH 3", "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0", "POINTS 3"]
    assert np.frombuffer(body, "<f4").reshape(3, 4).tolist() == [[1, 5, -1, .5], [2, 6, -2, .5], [4, 8, -4, .5]]
    values, names = read_pcd(data)
    assert names == ["x", "y", "z", "intensity"] and values[:, 0].tolist() == [1, 2, 4]
    values, names = read_pcd(b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\n"
                             b"HEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n")
    assert values.tolist() == [[1, 2, 3], [4, 5, 6]]
    with pytest.raises(PcdError, match="points need"):
        read_pcd(data[:-4])
    with pytest.raises(ValueError, match="x, y, z"):
        pcd_bytes(np.zeros(2, dtype=[("a", "f4")]))


def test_synthetic_run_exports_boxes_clouds_images_and_a_camera_that_projects_alike(tmp_path):
    frames = list(Synthetic(SyntheticConfig(frames=3)))
    store = _store_of_gt(tmp_path / "run", frames)
    result = export_sustechpoints(store, frames, tmp_path / "data", "street")
    assert result.scenes == ["street"] and result.frames == 3 and not result.skipped
    scene = tmp_path / "data" / "street"
    calib_json = json.loads((scene / "calib" / "camera" / "front.json").read_text())
    for frame in frames:
        objects = json.loads((scene / "label" / f"{frame.index:06d}.json").read_text())
        gt = [r for r in frame.gt if r.box is not None]
        assert len(objects) == len(gt)
        for k, (obj, record) in enumerate(zip(objects, gt)):
            psr = obj["psr"]
            assert obj["obj_id"] == str(k + 1) and obj["obj_type"] == record.cls
            assert [psr["position"][a] for a in "xyz"] == pytest.approx(record.box.center)
            assert [psr["scale"][a] for a in "xyz"] == pytest.approx(record.box.size)  # length, width, height
            assert psr["rotation"]["z"] == pytest.approx(record.box.yaw)
        values, _ = read_pcd((scene / "lidar" / f"{frame.index:06d}.pcd").read_bytes())
        finite = np.isfinite(frame.points["x"])
        assert np.array_equal(values[:, :3], np.stack([frame.points[a][finite] for a in "xyz"], 1).astype(np.float64))
        image = cv2.imread(str(scene / "camera" / "front" / f"{frame.index:06d}.jpg"))
        assert image.shape == frame.image.shape
        red_minus_blue = [(rgb[:, :, 0].astype(float) - rgb[:, :, 2]).ravel() for rgb in (frame.image, image[:, :, ::-1])]
        assert np.corrcoef(*red_minus_blue)[0, 1] > 0.8  # JPEG, colours not swapped (that gives < 0)
        centres = np.array([r.box.center for r in gt])
        pixels, depth = frame.calib.project_lidar(centres)
        ahead = depth > 1
        assert ahead.sum() >= 2
        assert np.allclose(_sustech_pixels(calib_json, centres[ahead]), pixels[ahead], atol=1e-6)


def test_kitti_object_split_exports_a_scene_per_frame_in_the_tools_own_kitti_convention(tmp_path):
    """Checked against SUSTechPOINTS' KITTI converter (tools/trans_kitti_labels.py): position =
    inv(R0_rect Tr_velo_to_cam) location + height/2 up, scale = (l, w, h), rotation.z = -pi/2 -
    rotation_y; and its projection with KITTI's P2, whose offset column the extrinsic takes."""
    from conftest import shared_path
    from latte_ros.datasets.kitti import KittiObject

    split = KittiObject(shared_path("kitti_object"))
    frames = list(split)
    store = LabelStore(tmp_path / "run")
    store.name_frames(split.frame_names)
    store = _store_of_gt(tmp_path / "run", frames)
    result = export_sustechpoints(store, split, tmp_path / "data", "kitti", sequential=False)
    assert result.scenes == [f"kitti_{name}" for name in split.frame_names] and result.frames == 3
    base = shared_path("kitti_object") / "training"
    for frame, name in zip(frames, split.frame_names):
        scene = tmp_path / "data" / f"kitti_{name}"
        objects = json.loads((scene / "label" / f"{name}.json").read_text())
        calib = frame.calib
        velo_from_rect = np.linalg.inv(calib.T_cam_from_lidar)
        lines = [line.split() for line in (base / "label_2" / f"{name}.txt").read_text().splitlines()
                 if line.split()[0] != "DontCare"]
        assert len(objects) == len(lines) > 0
        for obj, words in zip(objects, lines):
            h, w, length = map(float, words[8:11])
            location = velo_from_rect @ np.array([*map(float, words[11:14]), 1.0])
            psr = obj["psr"]
            assert obj["obj_type"] == words[0]
            # the converter lifts the bottom by h/2 along the LiDAR's z, where KITTI's box stands
            # along the camera's y (tilted 0.3-0.6 deg from it): up to 1.5 cm apart
            assert [psr["position"][a] for a in "xyz"] == pytest.approx(location[:3] + [0, 0, h / 2], abs=0.02)
            assert [psr["scale"][a] for a in "xyz"] == pytest.approx([length, w, h], abs=1e-3)
            turn = psr["rotation"]["z"] - (-math.pi / 2 - float(words[14]))
            assert math.remainder(turn, 2 * math.pi) == pytest.approx(0, abs=0.01)
        calib_json = json.loads((scene / "calib" / "camera" / "front.json").read_text())
        corners = np.vstack([r.box.corners() for r in frame.gt if r.box is not None])
        pixels, depth = calib.project_lidar(corners)
        assert np.allclose(_sustech_pixels(calib_json, corners[depth > 1]), pixels[depth > 1], atol=1e-6)
        assert abs(calib.P[0, 3]) > 1  # the offset column was there to be moved


def test_export_keeps_what_a_person_corrected_and_names_what_it_left_out(tmp_path):
    frames = list(Synthetic(SyntheticConfig(frames=3)))
    store = _store_of_gt(tmp_path / "run", frames[:2])
    store.write_unreadable(2, "malformed PointCloud2: data has 12 bytes, expected 16")
    export_sustechpoints(store, frames, tmp_path / "data", "street")
    corrected = tmp_path / "data" / "street" / "label" / "000000.json"
    corrected.write_text("[]")
    with pytest.raises(ExportError, match="may hold corrections"):
        export_sustechpoints(store, frames, tmp_path / "data", "street")
    assert corrected.read_text() == "[]"
    result = export_sustechpoints(store, frames[:1], tmp_path / "data", "street", force=True)
    assert json.loads(corrected.read_text()) != []
    assert result.skipped == {2: "malformed PointCloud2: data has 12 bytes, expected 16",
                              1: "the source has no such frame (it is shorter than when it was labelled)"}
    with pytest.raises(ExportError, match="no labelled frame"):
        export_sustechpoints(LabelStore(tmp_path / "empty"), frames, tmp_path / "data", "x")


def test_export_command_reads_the_source_as_the_run_did(tmp_path, capsys):
    frames = list(Synthetic(SyntheticConfig(frames=2, seed=3)))
    store = _store_of_gt(tmp_path / "run", frames, source="synthetic")
    store.save_source_options({"frames": 2, "seed": 3})
    assert cli_main(["export", str(tmp_path / "run"), "--to", str(tmp_path / "data")]) == 0
    assert "exported 2 frames" in capsys.readouterr().out
    values, _ = read_pcd((tmp_path / "data" / "synthetic" / "lidar" / "000001.pcd").read_bytes())
    assert len(values) == np.isfinite(frames[1].points["x"]).sum()  # seed 3's frame, not the default scene's
    assert cli_main(["export", str(tmp_path / "run"), "--to", str(tmp_path / "data")]) == 2
    assert "pass --force" in capsys.readouterr().err
    assert cli_main(["export", str(tmp_path / "nothing"), "--to", str(tmp_path / "data")]) == 2
    assert "not the output of latte-ros prelabel" in capsys.readouterr().err
    moved = _store_of_gt(tmp_path / "moved", frames[:1], source=str(tmp_path / "gone.mcap"))
    assert moved.done and cli_main(["export", str(tmp_path / "moved"), "--to", str(tmp_path / "data2")]) == 2
    assert "cannot read the source the labels were made from" in capsys.readouterr().err


def test_a_long_run_exports_as_keyframes_in_scenes_of_a_few_frames(tmp_path):
    from latte_ros.export_sustech import SceneLayout

    frames = list(Synthetic(SyntheticConfig(frames=5)))
    store = _store_of_gt(tmp_path / "run", frames)
    result = export_sustechpoints(store, frames, tmp_path / "data", SceneLayout("drive", every=2, scene_frames=2))
    assert result.scenes == ["drive_000", "drive_001"] and result.frames == 3
    assert sorted(p.name for p in (tmp_path / "data").glob("*/label/*.json")) == [
        "000000.json", "000002.json", "000004.json"]
    assert sorted(p.stem for p in (tmp_path / "data" / "drive_001" / "lidar").iterdir()) == ["000004"]
    assert (tmp_path / "data" / "drive_001" / "calib" / "camera" / "front.json").is_file()
    with pytest.raises(ExportError, match="every"):
        export_sustechpoints(store, frames, tmp_path / "other", SceneLayout("drive", every=0))
