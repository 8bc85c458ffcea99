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


def _pose(x: float, yaw_deg: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3] = x
    return T


def test_poses_interpolate_between_stamps_and_not_beyond_tolerance():
    from latte_ros.datasets.transforms import pose_at

    stamps, poses = np.array([0, 100, 200]), [_pose(0.0, 0.0), _pose(1.0, 10.0), _pose(3.0, 30.0)]
    halfway = pose_at(stamps, poses, 150, tolerance_ns=10)
    assert np.isclose(halfway[0, 3], 2.0) and np.isclose(np.degrees(np.arctan2(halfway[1, 0], halfway[0, 0])), 20.0)
    assert np.array_equal(pose_at(stamps, poses, 100, 10), poses[1])
    assert np.array_equal(pose_at(stamps, poses, 205, 10), poses[2])  # just past the end: the last one
    assert pose_at(stamps, poses, 300, 10) is None and pose_at(stamps, poses, -50, 10) is None


def test_transform_history_chains_moving_and_fixed_edges():
    from types import SimpleNamespace as NS

    from latte_ros.datasets.transforms import TransformHistory, TransformTree

    def stamped(parent, child, stamp_ns, T):
        from scipy.spatial.transform import Rotation
        q = Rotation.from_matrix(T[:3, :3]).as_quat()
        return NS(header=NS(frame_id=parent, stamp=NS(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)),
                  child_frame_id=child, transform=NS(translation=NS(x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                                                     rotation=NS(x=q[0], y=q[1], z=q[2], w=q[3])))

    fixed = TransformTree()
    mount = _pose(1.5, 0.0)                       # base_link -> lidar, on /tf_static
    fixed.add("base_link", "lidar", mount)
    history = TransformHistory(fixed, tolerance_ns=10**8)
    history.add_messages([stamped("odom", "base_link", k * 10**8, _pose(k * 1.0, k * 5.0)) for k in (1, 0, 2)])
    history.add_messages([stamped("/base_link", "imu", 0, _pose(0.2, 0.0))])
    T = history.lookup("odom", "lidar", 15 * 10**7)  # halfway between the second and third odom message
    assert np.allclose(T, history.lookup("odom", "base_link", 15 * 10**7) @ mount)
    assert np.isclose(T[0, 3], 1.5 + 1.5 * np.cos(np.radians(7.5))) and history.lookup("lidar", "odom", 10**10) is None
    assert set(history.fixed_edges()) == {("base_link", "imu")}  # odom moves; the imu mount does not
