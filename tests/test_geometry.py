import numpy as np
import pytest

from latte_ros.geometry import Box3D, bev_iou, iou_3d, points_in_boxes, wrap_angle, yaw_difference_mod_pi


def test_corners_and_containment_follow_yaw():
    box = Box3D((10.0, 5.0, 1.0), (4.0, 2.0, 1.5), np.pi / 2)
    corners = box.corners()
    assert corners.shape == (8, 3)
    # rotated 90 deg: length now runs along y
    assert np.allclose(corners[:, 1].max() - corners[:, 1].min(), 4.0)
    assert np.allclose(corners[:, 0].max() - corners[:, 0].min(), 2.0)
    points = np.array([[10.0, 6.9, 1.0], [10.0, 7.1, 1.0], [10.9, 5.0, 1.7], [11.1, 5.0, 1.0]])
    assert box.contains(points).tolist() == [True, False, True, False]


def test_bev_iou_known_values():
    a = Box3D((0, 0, 0), (4, 2, 1), 0.0)
    assert bev_iou(a, a) == pytest.approx(1.0)
    shifted = Box3D((2, 0, 0), (4, 2, 1), 0.0)  # half overlap -> 4 / 12
    assert bev_iou(a, shifted) == pytest.approx(1 / 3)
    square = Box3D((0, 0, 0), (2, 2, 1), 0.0)
    assert bev_iou(square, Box3D((0, 0, 0), (2, 2, 1), np.pi / 2)) == pytest.approx(1.0)
    # a 2x2 square rotated 45 deg inside itself: intersection is a regular octagon
    octagon_area = 8 * (np.sqrt(2) - 1)
    rotated = Box3D((0, 0, 0), (2, 2, 1), np.pi / 4)
    assert bev_iou(square, rotated) == pytest.approx(octagon_area / (8 - octagon_area))
    assert bev_iou(a, Box3D((10, 0, 0), (4, 2, 1), 0.3)) == 0.0


def test_iou_3d_uses_vertical_overlap():
    a = Box3D((0, 0, 0.5), (2, 2, 1), 0.0)
    b = Box3D((0, 0, 1.0), (2, 2, 1), 0.0)  # half height overlap
    assert iou_3d(a, b) == pytest.approx(2 / 6)
    assert bev_iou(a, b) == pytest.approx(1.0)


def test_box_validation_and_angles():
    with pytest.raises(ValueError):
        Box3D((0, 0, np.nan), (1, 1, 1))
    with pytest.raises(ValueError):
        Box3D((0, 0, 0), (1, -1, 1))
    assert Box3D((0, 0, 0), (1, 1, 1), 3 * np.pi).yaw == pytest.approx(-np.pi)
    assert wrap_angle(2 * np.pi + 0.1) == pytest.approx(0.1)
    assert yaw_difference_mod_pi(0.05, np.pi) == pytest.approx(0.05)


def test_transform_and_points_in_boxes():
    box = Box3D((1.0, 0.0, 0.0), (2.0, 1.0, 1.0), 0.0)
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T[:3, 3] = [0, 0, 2]
    moved = box.transformed(T)
    assert np.allclose(moved.center, (0, 1, 2)) and moved.yaw == pytest.approx(np.pi / 2)
    owner = points_in_boxes(np.array([[1, 0, 0], [5, 5, 5.0]]), [box])
    assert owner.tolist() == [0, -1]


def test_containment_cull_never_changes_the_answer():
    """``contains`` rejects far points by an axis-aligned bound first; on random boxes, random
    scans and points exactly on the faces it answers as the plain box-frame test does."""
    rng = np.random.default_rng(3)
    scan = np.column_stack([rng.uniform(-40, 40, (20000, 2)), rng.uniform(-2, 2, 20000)])
    for _ in range(200):
        box = Box3D((*rng.uniform(-30, 30, 2), rng.uniform(-1, 1)), tuple(rng.uniform(0.3, 12, 3)),
                    float(rng.uniform(-4, 4)))
        faces = box.corners()[rng.integers(0, 8, 50)] * 0.5 + box.corners()[rng.integers(0, 8, 50)] * 0.5
        for points in (scan, scan.astype(np.float32), faces, box.corners()):
            for margin in (0.0, 0.7):
                plain = np.all(np.abs(box.to_local(points)) <= 0.5 * np.asarray(box.size) + margin, axis=1)
                np.testing.assert_array_equal(box.contains(points, margin), plain)
