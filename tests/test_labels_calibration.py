import json

import numpy as np
import pytest

from conftest import shared_path
from latte_ros.calibration import CalibrationError, read_kitti_calib
from latte_ros.geometry import Box3D
from latte_ros.labels import (
    LabelFormatError, LabelRecord, box_from_kitti_camera, box_to_kitti_camera, kitti_object_text,
    kitti_tracking_text, read_jsonl, read_kitti_object_labels, read_kitti_tracking_labels, write_jsonl,
    write_kitti_object_labels,
)


def _numbers(line):
    return [v for v in line.split()]


def test_real_object_labels_read_and_write_back_unchanged(tmp_path):
    root = shared_path("kitti_object", "training")
    for label_path in sorted((root / "label_2").glob("*.txt")):
        calib = read_kitti_calib(root / "calib" / label_path.name)
        records = read_kitti_object_labels(label_path, calib)
        out = write_kitti_object_labels(tmp_path / label_path.name, records, calib)
        original = [l.split() for l in label_path.read_text().splitlines() if l.strip()]
        written = [l.split() for l in out.read_text().splitlines()]
        assert len(original) == len(written)
        for a, b in zip(original, written):
            assert a[0] == b[0]
            assert np.allclose([float(v) for v in a[1:]], [float(v) for v in b[1:]], atol=0.0101), (a, b)


def test_real_tracking_labels_round_trip():
    root = shared_path("kitti_tracking", "training")
    calib = read_kitti_calib(root / "calib" / "0000.txt")
    records = read_kitti_tracking_labels(root / "label_02" / "0000.txt", calib)
    assert len({r.track_id for r in records if r.box is not None}) > 5
    original = [l.split() for l in (root / "label_02" / "0000.txt").read_text().splitlines() if l.strip()]
    written = [l.split() for l in kitti_tracking_text(records, calib).splitlines()]
    key = lambda row: (int(row[0]), int(row[1]), row[2], row[6])  # noqa: E731
    for a, b in zip(sorted(original, key=key), sorted(written, key=key)):
        assert a[:3] == b[:3]
        numbers_a, numbers_b = np.array(a[3:], float), np.array(b[3:], float)
        assert np.allclose(numbers_a[:13], numbers_b[:13], atol=2e-6), (a, b)
        # rotation_y: a yaw-only LiDAR box drops the ~0.01 rad tilt between camera and LiDAR axes
        assert abs(numbers_a[13] - numbers_b[13]) < 5e-4, (a, b)


def test_camera_lidar_conversion_on_corners():
    """The LiDAR box's corners, mapped to the camera, are the corners KITTI's convention defines."""
    calib = read_kitti_calib(shared_path("kitti_object", "training", "calib", "000000.txt"))
    dims, location, rotation_y = np.array([1.5, 1.6, 3.9]), np.array([2.0, 1.6, 20.0]), 0.6
    box = box_from_kitti_camera(dims, location, rotation_y, calib)
    h, w, l = dims
    x = np.array([l, l, -l, -l, l, l, -l, -l]) / 2
    y = np.array([0, 0, 0, 0, -h, -h, -h, -h])
    z = np.array([w, -w, -w, w, w, -w, -w, w]) / 2
    R = np.array([[np.cos(rotation_y), 0, np.sin(rotation_y)], [0, 1, 0], [-np.sin(rotation_y), 0, np.cos(rotation_y)]])
    corners_cam = (R @ np.stack([x, y, z])).T + location
    mapped = calib.lidar_to_cam(box.corners())
    # same set of points (orders differ between the two conventions), up to the ~0.01 rad tilt
    # between camera y and LiDAR z that an upright LiDAR box cannot represent
    distances = np.linalg.norm(mapped[:, None, :] - corners_cam[None, :, :], axis=2)
    assert np.all(distances.min(axis=1) < 0.03)
    assert np.allclose(mapped.mean(axis=0), corners_cam.mean(axis=0), atol=1e-9)
    dims2, location2, rotation_y2 = box_to_kitti_camera(box, calib)
    assert np.allclose(dims2, dims) and np.allclose(location2, location, atol=1e-9)
    assert rotation_y2 == pytest.approx(rotation_y, abs=5e-4)


def test_a_camera_is_the_same_read_back_from_text_but_not_on_another_day(tmp_path):
    calibs = {i: read_kitti_calib(shared_path("kitti_object", "training", "calib", f"{i}.txt"))
              for i in ("000000", "000001")}
    calib = calibs["000000"]
    (tmp_path / "calib.txt").write_text(calib.to_kitti_text())
    assert read_kitti_calib(tmp_path / "calib.txt").same_camera(calib)
    assert not calib.same_camera(calibs["000001"])  # the split's frames: drives calibrated each on its day
    assert not calib.same_camera(calib.with_image_size(1242, 375)) and not calib.same_camera(None)
    assert calib.with_image_size(1242, 375).same_camera(calib.with_image_size(1242, 375))


def test_kitti_2d_boxes_contain_projected_points_of_3d_boxes():
    from latte_ros.datasets.base import read_velodyne_bin
    from latte_ros.msgs_util.pointcloud2 import xyz_array

    root = shared_path("kitti_object", "training")
    checked = 0
    for label_path in sorted((root / "label_2").glob("*.txt")):
        calib = read_kitti_calib(root / "calib" / label_path.name)
        points = xyz_array(read_velodyne_bin(root / "velodyne" / (label_path.stem + ".bin"))).astype(float)
        for record in read_kitti_object_labels(label_path, calib):
            if record.box is None:
                continue
            inside = points[record.box.contains(points)]
            if len(inside) < 10:
                continue
            uv, depth = calib.project_lidar(inside)
            left, top, right, bottom = record.bbox_2d
            margin = 4.0
            within = ((uv[:, 0] >= left - margin) & (uv[:, 0] <= right + margin)
                      & (uv[:, 1] >= top - margin) & (uv[:, 1] <= bottom + margin) & (depth > 0))
            assert within.mean() >= 0.95, (label_path.name, record.cls, within.mean())
            checked += 1
    assert checked >= 5


def test_jsonl_round_trip_and_atomic_write(tmp_path):
    records = [LabelRecord(frame=1, cls="Car", box=Box3D((1, 2, 3), (4, 2, 1.5), 0.3, "velodyne"), track_id=7,
                           score=0.9, source="tracker", stamp_ns=100),
               LabelRecord(frame=1, cls="DontCare", box=None)]
    path = write_jsonl(tmp_path / "labels" / "000001.jsonl", records)
    assert read_jsonl(path) == records
    assert not list(path.parent.glob(".*tmp"))
    assert json.loads(path.read_text().splitlines()[0])["box"]["frame_id"] == "velodyne"
    (tmp_path / "bad.jsonl").write_text('{"frame": 1}\n')
    with pytest.raises(LabelFormatError, match="bad.jsonl:1"):
        read_jsonl(tmp_path / "bad.jsonl")


def test_written_labels_of_new_boxes_project_inside_image():
    calib = read_kitti_calib(shared_path("kitti_object", "training", "calib", "000000.txt")).with_image_size(1242, 375)
    record = LabelRecord(frame=0, cls="Car", box=Box3D((15.0, 1.0, -0.9), (4.0, 1.7, 1.5), 0.2))
    fields = kitti_object_text([record], calib).split()
    left, top, right, bottom = (float(v) for v in fields[4:8])
    assert 0 <= left < right <= 1241 and 0 <= top < bottom <= 374


def test_bad_calibration_and_labels(tmp_path):
    missing = tmp_path / "none.txt"
    with pytest.raises(CalibrationError, match="not found"):
        read_kitti_calib(missing)
    broken = tmp_path / "calib.txt"
    broken.write_text("P2: 1 2 3\nR0_rect: 1 0 0 0 1 0 0 0 1\n")
    with pytest.raises(CalibrationError, match="P2 has 3 numbers"):
        read_kitti_calib(broken)
    broken.write_text("P2: " + " ".join(["1"] * 12) + "\nR0_rect: 1 0 0 0 1 0 0 0 1\n")
    with pytest.raises(CalibrationError, match="no Tr_velo_to_cam"):
        read_kitti_calib(broken)
    broken.write_text("P2: " + " ".join(["1"] * 12) + "\nR0_rect: 1 0 0 0 1 0 0 0 1\nTr_velo_to_cam: " +
                      " ".join(["0"] * 12) + "\n")
    label = tmp_path / "label.txt"
    label.write_text("Car 0 0 0 1 2 3\n")
    with pytest.raises(LabelFormatError, match="label.txt:1"):
        read_kitti_object_labels(label, read_kitti_calib(broken))
