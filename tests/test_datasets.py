import shutil
from dataclasses import replace

import numpy as np
import pytest

from conftest import cut_cloud, distorted_view, rewrite_bag, shared_path
from latte_ros.datasets import DatasetError, dataset_type, open_dataset
from latte_ros.datasets.bag import Bag
from latte_ros.datasets.bag_writer import write_bag
from latte_ros.datasets.kitti import KittiObject, KittiRaw, KittiTracking
from latte_ros.datasets.synthetic import CLASS_IDS, Synthetic, SyntheticConfig
from latte_ros.msgs_util.pointcloud2 import xyz_array


def test_kitti_object_real_frames():
    dataset = KittiObject(shared_path("kitti_object"))
    assert len(dataset) == 3
    frame = dataset[0]
    assert len(frame.points) > 100_000 and frame.image.shape == (370, 1224, 3)
    assert {r.cls for r in frame.gt} >= {"Pedestrian"}
    fov = dataset[2]
    assert 10_000 < len(fov.points) < 30_000
    cars = [r for r in dataset[1].gt if r.cls == "Car"]
    points = xyz_array(dataset[1].points)
    # real GT boxes hold real points: the calibration chain is right
    assert sum(r.box.contains(points).sum() >= 10 for r in cars) >= len(cars) // 2


def test_kitti_raw_real_drive():
    dataset = KittiRaw(shared_path("kitti_raw_2011_09_26"))
    assert len(dataset) == 20
    frame = dataset[5]
    assert len(frame.points) > 100_000 and frame.image.shape[:2] == (375, 1242)
    assert frame.stamp_ns == 5 * 100_000_000 and frame.calib.image_size == (1242, 375)
    uv, depth = frame.calib.project_lidar(xyz_array(frame.points).astype(float))
    visible = frame.calib.in_image(uv, depth, 1242, 375)
    assert 0.1 < visible.mean() < 0.4  # a 360-degree scan, the camera sees its front ~90 degrees


def test_kitti_raw_with_raw_calibration_files(tmp_path):
    drive = shared_path("kitti_raw_2011_09_26")
    copy = tmp_path / "2011_09_26" / "drive"
    shutil.copytree(drive / "velodyne_points", copy / "velodyne_points")
    with pytest.raises(DatasetError, match="no calibration"):
        KittiRaw(copy)
    reference = KittiRaw(drive).calib
    (tmp_path / "2011_09_26" / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\n"
        "R_rect_00: " + " ".join(map(str, reference.R0_rect.ravel())) + "\n"
        "P_rect_02: " + " ".join(map(str, reference.P.ravel())) + "\nS_rect_02: 1242 375\n")
    (tmp_path / "2011_09_26" / "calib_velo_to_cam.txt").write_text(
        "R: " + " ".join(map(str, reference.Tr_velo_to_cam[:, :3].ravel())) + "\n"
        "T: " + " ".join(map(str, reference.Tr_velo_to_cam[:, 3])) + "\n")
    calib = KittiRaw(copy).calib
    assert np.allclose(calib.T_cam_from_lidar, reference.T_cam_from_lidar) and calib.image_size == (1242, 375)


def test_kitti_tracking_labels_alone():
    root = shared_path("kitti_tracking")
    assert KittiTracking.sequences(root)[:2] == ["0000", "0001"]
    dataset = KittiTracking(root, 1)
    assert len(dataset) > 100 and dataset.has_gt
    frame = dataset[10]
    assert len(frame.points) == 0 and frame.gt and all(r.track_id >= 0 for r in frame.gt if r.box is not None)


def test_a_broken_file_makes_its_frame_unreadable_and_names_it(tmp_path):
    """One frame's missing or wrong calibration, or truncated scan, stopped the player, and a
    rerun stopped at the same frame: the split could never be labelled past it."""
    root = tmp_path / "training"
    (root / "velodyne").mkdir(parents=True)
    (root / "calib").mkdir()
    for name in ("000000", "000001", "000002"):
        np.zeros((5, 4), np.float32).tofile(root / "velodyne" / f"{name}.bin")
    good = shared_path("kitti_object", "training", "calib", "000000.txt").read_text()
    (root / "calib" / "000000.txt").write_text(good)
    (root / "calib" / "000002.txt").write_text("P0: 1 2 3\n")  # no P2
    dataset = KittiObject(tmp_path)
    frames = list(dataset)
    assert [bool(f.error) for f in frames] == [False, True, True]
    assert "calib" in frames[1].error and "000001.txt" in frames[1].error
    assert "P2" in frames[2].error and len(frames[2].points) == 0
    (root / "velodyne" / "000000.bin").write_bytes(b"\0" * 10)
    assert "not a whole number" in KittiObject(tmp_path)[0].error


def test_synthetic_is_deterministic_and_exact(small_synthetic):
    again = Synthetic(SyntheticConfig(frames=4, azimuth_steps=900, seed=3))
    a, b = small_synthetic[2], again[2]
    assert np.array_equal(a.points, b.points) and np.array_equal(a.image, b.image)
    other = Synthetic(SyntheticConfig(frames=4, azimuth_steps=900, seed=4))[2]
    assert len(other.points) != len(a.points) or not np.array_equal(other.points, a.points)
    points = xyz_array(a.points).astype(float)
    for record in a.gt:
        mine = a.extra["point_instance"] == record.track_id
        if mine.sum() >= 5:
            # every point of an actor lies in its GT box (range noise allowed)
            assert record.box.contains(points[mine], margin_m=0.1).mean() > 0.98


def test_a_driving_synthetic_ego_sees_the_world_from_where_it_is():
    drive = Synthetic(SyntheticConfig(frames=10, azimuth_steps=900, seed=3, ego_speed_mps=8.0, ego_yaw_rate_dps=20.0))
    parked = Synthetic(SyntheticConfig(frames=2, azimuth_steps=900, seed=3))
    assert np.array_equal(parked[1].extra["T_world_from_lidar"], np.eye(4))
    first, last = drive[0], drive[9]
    T_last = last.extra["T_world_from_lidar"]
    assert np.allclose(first.extra["T_world_from_lidar"], np.eye(4))
    assert np.hypot(*T_last[:2, 3]) > 6.5 and np.isclose(np.degrees(np.arctan2(T_last[1, 0], T_last[0, 0])), 18.0)
    for frame in (first, last):
        points = xyz_array(frame.points).astype(float)
        for record in frame.gt:  # boxes are in the frame's own LiDAR frame, like its points
            mine = frame.extra["point_instance"] == record.track_id
            if mine.sum() >= 5:
                assert record.box.contains(points[mine], margin_m=0.1).mean() > 0.98
    # the static thing nearest the start stands still in the world, wherever the ego saw it from
    nearest = min(drive.static, key=lambda thing: np.hypot(*thing.parts[0].center[:2])).instance
    def world_points(frame):
        mine = xyz_array(frame.points).astype(float)[frame.extra["point_instance"] == nearest]
        return mine @ frame.extra["T_world_from_lidar"][:3, :3].T + frame.extra["T_world_from_lidar"][:3, 3]
    a, b = world_points(first), world_points(last)
    assert len(a) > 20 and len(b) > 20
    from scipy.spatial import cKDTree
    assert np.median(cKDTree(a).query(b)[0]) < 0.3  # the same surface, sampled from two places


def test_bags_carry_the_lidar_pose_from_tf(tmp_path):
    """/tf odom -> LiDAR per frame: each frame's pose, and a moving edge is never taken for a
    fixed mount (before, the first odom message filled in for a missing /tf_static edge)."""
    drive = Synthetic(SyntheticConfig(frames=4, azimuth_steps=900, seed=3, ego_speed_mps=8.0, ego_yaw_rate_dps=10.0))
    for storage, name in (("mcap", "drive"), ("ros1", "drive.bag")):
        bag = open_dataset(write_bag(drive, tmp_path / name, storage))
        assert bag.has_poses and bag.world_frame == "odom"
        for read, written in zip(bag, drive):
            assert np.allclose(read.extra["T_world_from_lidar"], written.extra["T_world_from_lidar"], atol=1e-9)
            assert np.allclose(read.calib.T_cam_from_lidar, written.calib.T_cam_from_lidar, atol=1e-9)
    from latte_ros.datasets.bag_writer import BagTopics
    loam = write_bag(drive, tmp_path / "loam", "mcap", BagTopics(world_frame="camera_init"))  # LOAM's name
    assert not open_dataset(loam).has_poses  # not a frame name it knows...
    named = open_dataset(loam, world_frame="camera_init")  # ...until told (prelabel --world-frame)
    assert named.has_poses and np.allclose(list(named)[3].extra["T_world_from_lidar"],
                                           drive[3].extra["T_world_from_lidar"], atol=1e-9)
    with pytest.raises(DatasetError, match="world_frame applies to bags only"):
        open_dataset(drive.write_kitti(tmp_path / "kitti", layout="object"), world_frame="odom")
    without = [replace(frame, extra={}) for frame in Synthetic(SyntheticConfig(frames=2, azimuth_steps=900, seed=3))]
    unknown = open_dataset(write_bag(without, tmp_path / "unknown", "mcap"))
    assert not unknown.has_poses and "T_world_from_lidar" not in next(iter(unknown)).extra


def _odometry_bag(path, drive, T_base_from_lidar, extra_topics=(), T_offset=None):
    """A bag as a robot records it: its mounts on /tf_static, its odometry as nav_msgs/Odometry
    on /odom (odom -> base_link), no /tf; ``extra_topics``: (topic, frame, child, T) of other
    Odometry topics, one message a frame. ``T_offset``: /odom is off the truth by it, and /tf
    holds the true odom -> base_link."""
    from latte_ros.datasets.bag_writer import BagSink
    from latte_ros.msgs_util.convert import cloud_msg, odometry_msg, transform_stamped_msg

    tf, odometry = "tf2_msgs/msg/TFMessage", "nav_msgs/msg/Odometry"
    with BagSink(path, "mcap") as sink:
        factory = sink.factory
        mount = transform_stamped_msg(T_base_from_lidar, drive[0].stamp_ns, "base_link", drive[0].lidar_frame, factory)
        sink.write("/tf_static", tf, factory.new(tf, transforms=[mount]), drive[0].stamp_ns)
        for frame in drive:
            stamp = frame.stamp_ns
            T_world_from_base = frame.extra["T_world_from_lidar"] @ np.linalg.inv(T_base_from_lidar)
            if T_offset is not None:
                sink.write("/tf", tf, factory.new(tf, transforms=[transform_stamped_msg(
                    T_world_from_base, stamp, "odom", "base_link", factory)]), stamp)
                T_world_from_base = T_offset @ T_world_from_base
            sink.write("/odom", odometry, odometry_msg(T_world_from_base, stamp, "odom", "base_link", factory), stamp)
            for topic, parent, child, T in extra_topics:
                sink.write(topic, odometry, odometry_msg(T, stamp, parent, child, factory), stamp)
            sink.write("/points", "sensor_msgs/msg/PointCloud2", cloud_msg(frame.points, stamp, frame.lidar_frame,
                                                                           factory), stamp)
    return path


def test_bags_carry_the_lidar_pose_from_an_odometry_topic(tmp_path):
    """A robot's bag often holds its odometry as nav_msgs/Odometry and only the mounts in
    /tf_static: each frame's LiDAR pose is then the odometry's base_link pose through the
    base_link -> LiDAR mount. An Odometry topic the mounts do not reach (a GNSS antenna's) is
    passed over by itself, and refused with the reason when asked for."""
    drive = Synthetic(SyntheticConfig(frames=4, azimuth_steps=900, seed=3, ego_speed_mps=8.0, ego_yaw_rate_dps=10.0))
    T_base_from_lidar = np.eye(4)
    T_base_from_lidar[:3, 3] = (1.2, 0.1, 1.7)
    T_base_from_lidar[:2, :2] = [[np.cos(0.05), -np.sin(0.05)], [np.sin(0.05), np.cos(0.05)]]
    gnss = ("/gnss/odom", "utm", "gnss_antenna", np.eye(4))
    bag = open_dataset(_odometry_bag(tmp_path / "robot", drive, T_base_from_lidar, [gnss] * 2))
    assert bag.has_poses and bag.world_frame == "odom" and bag.odometry_topic == "/odom"
    for read, written in zip(bag, drive):
        assert np.allclose(read.extra["T_world_from_lidar"], written.extra["T_world_from_lidar"], atol=1e-6)
    with pytest.raises(DatasetError, match="/gnss/odom not used: utm -> gnss_antenna, and no mount .* connects "
                                           "gnss_antenna to the cloud's frame"):
        open_dataset(tmp_path / "robot", odom_topic="/gnss/odom")
    with pytest.raises(DatasetError, match="no topic '/nope'"):
        open_dataset(tmp_path / "robot", odom_topic="/nope")
    from latte_ros.source_info import describe_source, use_scan_odometry
    info = describe_source(str(tmp_path / "robot"), 0)
    assert info.has_poses and info.odometry_topic == "/odom" and not use_scan_odometry("auto", info)
    # where /tf has the poses it wins, unless an odometry topic is named: that one then replaces
    # /tf's edge between the same frames
    T_offset = np.eye(4)
    T_offset[0, 3] = 5.0
    both = _odometry_bag(tmp_path / "both", drive, T_base_from_lidar, T_offset=T_offset)
    auto, named = Bag(both), Bag(both, odom_topic="/odom")
    assert auto.odometry_topic == "" and named.odometry_topic == "/odom"
    truth = drive[2].extra["T_world_from_lidar"]
    assert np.allclose(list(auto)[2].extra["T_world_from_lidar"], truth, atol=1e-6)
    assert np.allclose(list(named)[2].extra["T_world_from_lidar"], T_offset @ truth, atol=1e-6)


def test_synthetic_scene_is_realistic():
    dataset = Synthetic(SyntheticConfig(frames=10, seed=7))
    frame = dataset[0]
    assert 80_000 < len(frame.points) < 120_000
    ring = frame.extra["ring"]
    assert len(np.unique(ring)) == 64
    classes = np.bincount(frame.extra["point_class"], minlength=15)
    for name in ("ground", "building", "pole", "vegetation", "Car", "Pedestrian", "Cyclist"):
        assert classes[CLASS_IDS[name]] > 0, name
    ground = xyz_array(frame.points)[frame.extra["point_class"] == CLASS_IDS["ground"]]
    # not flat: a slope ahead and raised sidewalks
    assert ground[ground[:, 0] > 40][:, 2].mean() > ground[np.abs(ground[:, 0]) < 15][:, 2].mean() + 0.5
    moved = [np.linalg.norm(np.subtract(dataset[9].gt[i].box.center, r.box.center)) for i, r in enumerate(frame.gt)]
    assert max(moved) > 3.0 and min(moved) < 0.01  # moving and parked actors
    sizes = {r.cls: r.box.size for r in frame.gt}
    assert 3.3 < sizes["Car"][0] < 4.6 and 1.5 < sizes["Pedestrian"][2] < 2.0
    # camera masks agree with the image and the LiDAR
    assert frame.extra["image_class"].shape == frame.image.shape[:2]
    assert (frame.extra["image_class"] == CLASS_IDS["Car"]).sum() > 500


def test_synthetic_written_as_kitti_reads_back(tmp_path, small_synthetic):
    small_synthetic.write_kitti(tmp_path / "trk", layout="tracking")
    tracking = open_dataset(tmp_path / "trk")
    assert isinstance(tracking, KittiTracking) and len(tracking) == 4
    small_synthetic.write_kitti(tmp_path / "obj", layout="object")
    objects = open_dataset(tmp_path / "obj")
    assert isinstance(objects, KittiObject)
    for frame in (tracking[1], objects[1]):
        source = small_synthetic[1]
        assert np.array_equal(xyz_array(frame.points), xyz_array(source.points))
        gt = sorted(source.gt, key=lambda r: r.track_id)
        read = sorted(frame.gt, key=lambda r: r.track_id) if frame is tracking[1] else frame.gt
        assert len(read) == len(gt)
        for a, b in zip(read, gt):
            assert np.allclose(a.box.center, b.box.center, atol=0.02) and a.cls == b.cls


def test_the_kind_of_a_source_is_told_from_its_path_alone(tmp_path, small_synthetic):
    small_synthetic.write_kitti(tmp_path / "trk", layout="tracking")
    small_synthetic.write_kitti(tmp_path / "obj", layout="object")
    (tmp_path / "garbage.mcap").write_bytes(b"not an mcap at all")  # a bag, though unreadable
    kinds = {name: dataset_type(tmp_path / name) for name in ("trk", "obj", "garbage.mcap")}
    assert kinds == {"trk": KittiTracking, "obj": KittiObject, "garbage.mcap": Bag}
    assert [kind.sequential for kind in kinds.values()] == [True, False, True]
    assert dataset_type("synthetic") is Synthetic
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="not a bag, KITTI"):
        dataset_type(tmp_path / "empty")
    with pytest.raises(DatasetError):  # only opening it reads it
        open_dataset(tmp_path / "garbage.mcap")


@pytest.mark.parametrize("storage,name", [("mcap", "seq_mcap"), ("sqlite3", "seq_db3"), ("ros1", "seq.bag")])
def test_bags_round_trip(tmp_path, small_synthetic, storage, name):
    path = write_bag(small_synthetic, tmp_path / name, storage)
    bag = open_dataset(path)
    assert isinstance(bag, Bag) and len(bag) == 4 and bag.has_gt
    for read, source in zip(bag, small_synthetic):
        assert np.array_equal(read.points, source.points)
        assert np.array_equal(read.image, source.image)
        assert np.allclose(read.calib.T_cam_from_lidar, source.calib.T_cam_from_lidar, atol=1e-9)
        assert np.allclose(read.calib.P, source.calib.P)
        assert [r.box for r in read.gt] == [r.box for r in source.gt]
    with pytest.raises(DatasetError, match="exists already"):
        write_bag(small_synthetic, path, storage)


@pytest.mark.parametrize("codec", ["png", "jpeg"])
def test_bags_with_compressed_images(tmp_path, small_synthetic, codec):
    """image_transport's CompressedImage (what most recorded camera topics are) is decoded."""
    bag = open_dataset(write_bag(small_synthetic, tmp_path / f"seq_{codec}", "mcap", image_codec=codec))
    assert bag.image_conn.topic == "/camera/image/compressed"
    for read, source in zip(bag, small_synthetic):
        assert read.image.shape == source.image.shape and read.image.dtype == np.uint8
        error = np.abs(read.image.astype(int) - source.image.astype(int))
        if codec == "png":
            assert error.max() == 0
        else:
            assert error.mean() < 8.0  # JPEG at quality 95 errs 4.2 on this noisy scene; swapped RGB 25
        assert read.calib is not None


def test_a_corrupt_compressed_image_loses_no_frame(tmp_path, small_synthetic, caplog):
    def cut_second_image(topic, msgtype, msg, count):
        if msgtype == "sensor_msgs/msg/CompressedImage" and count == 1:
            msg.data = msg.data[:200]  # JPEG bytes cut short
        return topic, msg

    source = write_bag(small_synthetic, tmp_path / "good", "mcap", image_codec="jpeg")
    rewrite_bag(source, tmp_path / "broken", cut_second_image)
    frames = list(Bag(tmp_path / "broken"))
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert [f.image is None for f in frames] == [False, True, False, False]
    assert "image 1 skipped" in caplog.text


def test_a_malformed_cloud_is_an_unreadable_frame_not_the_end(tmp_path, small_synthetic, caplog):
    source = write_bag(small_synthetic, tmp_path / "good", "mcap")
    rewrite_bag(source, tmp_path / "broken", cut_cloud(1))
    frames = list(Bag(tmp_path / "broken"))
    assert [f.index for f in frames] == [0, 1, 2, 3]            # the frames after it are still read
    assert [bool(f.error) for f in frames] == [False, True, False, False]
    assert len(frames[1].points) == 0 and frames[1].stamp_ns == small_synthetic[1].stamp_ns
    assert "message 1" in frames[1].error and "frame 1 unreadable" in caplog.text
    assert np.array_equal(xyz_array(frames[2].points), xyz_array(small_synthetic[2].points))


def test_raw_images_of_a_distorted_camera_are_rectified_to_its_p(tmp_path, small_synthetic):
    written = list(small_synthetic)
    K, D = written[0].calib.K, np.array([-0.3, 0.1, 0.001, -0.001, 0.0])

    def raw_camera(topic, msgtype, msg, count):
        if msgtype == "sensor_msgs/msg/CameraInfo":
            msg.d = D.copy()
        if msgtype == "sensor_msgs/msg/Image":
            msg.data = distorted_view(written[count].image, K, D).reshape(-1)
            return "/camera/image_raw", msg
        return topic, msg

    rewrite_bag(write_bag(written, tmp_path / "rect", "mcap"), tmp_path / "raw", raw_camera)
    centre = np.s_[20:-20, 60:-60]  # the lens shows less at its edges

    def error(rectify: str) -> float:  # mean |difference| to the image P was made for, 0-255
        frame = next(iter(Bag(tmp_path / "raw", rectify=rectify)))
        return float(np.abs(frame.image[centre].astype(int) - written[0].image[centre].astype(int)).mean())

    rectified, as_recorded = error("auto"), error("no")
    assert rectified < 4.0 and as_recorded > 2.5 * rectified, (rectified, as_recorded)  # (pixel noise is 5)
    rewrite_bag(tmp_path / "raw", tmp_path / "named_rect", lambda topic, _, msg, __: (
        topic.replace("image_raw", "image_rect"), msg))
    recorded = next(iter(Bag(tmp_path / "raw", rectify="no"))).image
    assert np.array_equal(next(iter(Bag(tmp_path / "named_rect"))).image, recorded)  # "rect": taken as is


def test_camera_info_r_is_the_rectified_frame_of_the_projection():
    from rosbags.typesys import Stores, get_typestore

    from latte_ros.calibration import Calibration
    from latte_ros.msgs_util.convert import CameraModel, camera_info_msg, decode_camera_info
    from latte_ros.msgs_util.factory import RosbagsFactory
    from latte_ros.rectification import needs_rectification

    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    R = np.array([[np.cos(0.1), 0, np.sin(0.1)], [0, 1, 0], [-np.sin(0.1), 0, np.cos(0.1)]])  # a stereo rotation
    model = CameraModel(640, 480, K, np.hstack([K, np.zeros((3, 1))]), np.zeros(5), R=R)
    decoded = decode_camera_info(camera_info_msg(model, 0, "cam", RosbagsFactory(get_typestore(Stores.ROS2_JAZZY))))
    assert np.allclose(decoded.R, R) and needs_rectification(decoded)
    assert not needs_rectification(CameraModel(640, 480, K, model.P, np.zeros(5)))
    calib = Calibration.from_camera(model.P, np.eye(4), (640, 480), decoded.R)
    point_raw_optical = np.array([[0.5, 0.2, 10.0]])
    uv, _ = calib.project_lidar(point_raw_optical)  # LiDAR = raw optical frame here
    expected = K @ (R @ point_raw_optical[0])
    assert np.allclose(uv[0], expected[:2] / expected[2])


def test_the_extrinsic_may_come_from_tf_when_tf_static_lacks_it(tmp_path, small_synthetic):
    source = write_bag(small_synthetic, tmp_path / "static", "mcap")
    rewrite_bag(source, tmp_path / "dynamic", lambda topic, _, msg, __: (
        "/tf" if topic == "/tf_static" else topic, msg))
    rewrite_bag(source, tmp_path / "none", lambda topic, _, msg, __: (
        "/not_tf" if topic == "/tf_static" else topic, msg))
    expected = small_synthetic[0].calib.T_cam_from_lidar
    assert np.allclose(next(iter(Bag(tmp_path / "dynamic"))).calib.T_cam_from_lidar, expected, atol=1e-9)
    assert next(iter(Bag(tmp_path / "none"))).calib is None  # an image, but no way to project onto it


def test_truncated_bag_gets_a_clear_error(tmp_path, small_synthetic):
    path = write_bag(small_synthetic, tmp_path / "full.bag", "ros1")
    truncated = tmp_path / "cut.bag"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(DatasetError, match="cut.bag"):
        list(Bag(truncated))
    with pytest.raises(DatasetError, match="not found"):
        Bag(tmp_path / "absent.bag")
    with pytest.raises(DatasetError, match="no topic '/nope'"):
        Bag(path, points_topic="/nope")


def _cut_copy(bag_dir, target, fraction):
    """A copy of a ROS 2 bag folder whose storage file stops at ``fraction`` of its bytes, as a
    recorder that was killed leaves it."""
    shutil.copytree(bag_dir, target)
    storage = next(p for p in target.iterdir() if p.suffix in (".mcap", ".db3"))
    storage.write_bytes(storage.read_bytes()[: int(storage.stat().st_size * fraction)])
    return storage


def _same_frames(read, written):
    assert [f.index for f in read] == [f.index for f in written[: len(read)]]
    for a, b in zip(read, written):
        assert a.stamp_ns == b.stamp_ns and np.array_equal(xyz_array(a.points), xyz_array(b.points))
        assert np.array_equal(a.image, b.image)


def test_an_unclosed_mcap_bag_gives_every_whole_frame(tmp_path, small_synthetic, caplog):
    written = list(small_synthetic)
    full = write_bag(written, tmp_path / "full", "mcap")
    storage = _cut_copy(full, tmp_path / "cut", 0.6)
    with caplog.at_level("WARNING"):
        frames = list(open_dataset(tmp_path / "cut"))
    assert 1 <= len(frames) < len(written)  # what was written whole is read, nothing after it
    _same_frames(frames, written)
    # asked for chosen clouds (a backfill), it gives those it can read, without an exception
    assert sorted(open_dataset(tmp_path / "cut").points_at(range(len(written)))) == list(range(len(frames)))
    assert "did not close" in caplog.text and "partly written" in caplog.text
    # the recorder killed before it wrote metadata.yaml; or the storage file handed over alone
    (tmp_path / "cut" / "metadata.yaml").unlink()
    _same_frames(list(open_dataset(tmp_path / "cut")), written[: len(frames)])
    _same_frames(list(open_dataset(storage)), written[: len(frames)])
    # cut just before the footer: every frame is there
    _cut_copy(full, tmp_path / "nearly", 0.999)
    _same_frames(list(open_dataset(tmp_path / "nearly")), written)
    assert len(open_dataset(tmp_path / "nearly")) == len(written)


def test_a_bag_folder_without_metadata_is_read_from_its_storage_file(tmp_path, small_synthetic):
    written = list(small_synthetic)
    folder = write_bag(written, tmp_path / "db", "sqlite3")
    (folder / "metadata.yaml").unlink()
    frames = list(open_dataset(folder))
    assert len(frames) == len(written)
    _same_frames(frames, written)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"\x89MCAP0\r\n")  # the magic, and nothing the recorder wrote after it
    with pytest.raises(DatasetError, match="empty.mcap"):
        open_dataset(empty)


def test_a_bag_of_lidar_packets_says_what_to_do(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg("uint8[] buf", "ouster_sensor_msgs/msg/PacketMsg"))
    packet = store.types["ouster_sensor_msgs/msg/PacketMsg"](buf=np.zeros(64, np.uint8))
    with Writer(tmp_path / "packets", version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection("/ouster/lidar_packets", "ouster_sensor_msgs/msg/PacketMsg",
                                           typestore=store)
        writer.write(connection, 1, store.serialize_cdr(packet, "ouster_sensor_msgs/msg/PacketMsg"))
    with pytest.raises(DatasetError, match="LiDAR packets .*PacketMsg on /ouster/lidar_packets.*PointCloud2"):
        open_dataset(tmp_path / "packets")


def test_real_ros1_bag_default_cloud_topic_is_the_lidar():
    """The SICK bag has three PointCloud2 topics; the radar's has the most messages (139 of 8
    points), the LiDAR's the most points (89 of 541): the default is the LiDAR."""
    bag = Bag(shared_path("bags", "sick_lms1xx_rms1xxx_ros1.bag"))
    assert bag.cloud_conn.topic == "/cloud" and len(bag) == 89 and "/cloud" in bag.name


def test_real_ros1_bag_clouds_decode():
    bag = Bag(shared_path("bags", "sick_lms1xx_rms1xxx_ros1.bag"), points_topic="/cloud")
    frames = list(bag)
    assert len(frames) == 89
    for frame in frames:
        assert frame.points.dtype.names == ("x", "y", "z", "intensity")
        assert 0 < len(frame.points) <= 541 and np.all(np.isfinite(xyz_array(frame.points)))
    assert frames[0].lidar_frame and frames[-1].stamp_ns > frames[0].stamp_ns


def test_bag_points_at_reads_the_chosen_clouds_alone(tmp_path):
    from latte_ros.datasets import points_at
    from latte_ros.datasets.bag import Bag
    from latte_ros.datasets.bag_writer import write_bag
    from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig

    synthetic = Synthetic(SyntheticConfig(frames=4, seed=3))
    bag = Bag(write_bag(synthetic, tmp_path / "s.mcap", "mcap"))
    chosen = points_at(bag, [3, 1])
    assert sorted(chosen) == [1, 3]
    for index, frame in enumerate(bag):
        if index in chosen:
            assert np.array_equal(chosen[index], frame.points)
    assert sorted(points_at(synthetic, [0, 2, 9])) == [0, 2]  # any dataset; out of range left out
    assert points_at(bag, []) == {}
