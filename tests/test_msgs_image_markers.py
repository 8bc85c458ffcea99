import numpy as np
import pytest

from latte_ros.geometry import Box3D
from latte_ros.labels import LabelRecord
from latte_ros.msgs_util.convert import CameraModel, camera_info_msg, decode_camera_info, image_msg
from latte_ros.msgs_util.factory import RCLPY, RosbagsFactory
from latte_ros.msgs_util.image import decode_image, to_rgb
from latte_ros.msgs_util.markers import CUBE, TEXT_VIEW_FACING, boxes_to_marker_array, marker_array_to_boxes
from latte_ros.msgs_util.pointcloud2 import MalformedMessageError


@pytest.mark.parametrize("encoding,channels,dtype", [
    ("rgb8", 3, np.uint8), ("bgr8", 3, np.uint8), ("rgba8", 4, np.uint8), ("bgra8", 4, np.uint8),
    ("mono8", 1, np.uint8), ("mono16", 1, np.uint16)])
def test_image_round_trip(encoding, channels, dtype):
    rng = np.random.default_rng(0)
    shape = (7, 5) if channels == 1 else (7, 5, channels)
    image = rng.integers(0, np.iinfo(dtype).max, size=shape, endpoint=True).astype(dtype)
    msg = image_msg(image, encoding, 42, "cam")
    assert np.array_equal(decode_image(msg), image)


def test_image_row_padding_and_channel_order():
    image = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    msg = image_msg(image, "bgr8", 0, "cam")
    padded = bytearray()
    for row in range(2):
        padded += bytes(msg.data[row * 9:(row + 1) * 9]) + b"\xff" * 3
    msg.step, msg.data = 12, bytes(padded)
    decoded = decode_image(msg)
    assert np.array_equal(decoded, image)
    assert np.array_equal(to_rgb(decoded, "bgr8")[..., 0], image[..., 2])


def test_image_errors():
    msg = image_msg(np.zeros((4, 4, 3), np.uint8), "rgb8", 0, "cam")
    msg.encoding = "yuv422"
    with pytest.raises(MalformedMessageError, match="unsupported image encoding"):
        decode_image(msg)
    msg = image_msg(np.zeros((4, 4, 3), np.uint8), "rgb8", 0, "cam")
    msg.data = bytes(msg.data)[:-1]
    with pytest.raises(MalformedMessageError, match="bytes"):
        decode_image(msg)
    with pytest.raises(ValueError, match="needs 3 channel"):
        image_msg(np.zeros((4, 4), np.uint8), "rgb8", 0, "cam")


def test_camera_info_round_trip_and_uncalibrated_error():
    K = np.array([[700.0, 0, 600], [0, 700, 180], [0, 0, 1]])
    P = np.hstack([K, np.array([[45.0], [0.2], [0.003]])])
    model = CameraModel(1242, 375, K, P, np.array([0.1, -0.01, 0, 0, 0]))
    back = decode_camera_info(camera_info_msg(model, 0, "cam"))
    assert back.width == 1242 and np.allclose(back.P, P) and np.allclose(back.D, model.D)
    with pytest.raises(MalformedMessageError, match="not calibrated"):
        decode_camera_info(RCLPY.new("sensor_msgs/msg/CameraInfo"))


def _records():
    return [LabelRecord(frame=3, cls="Car", box=Box3D((10.0, -2.0, -0.8), (4.1, 1.7, 1.5), 0.7), track_id=12,
                        score=0.875, source="tracker",
                        extra={"num_points": 412, "visible_lw": [3.2, 1.55], "measured_by": "refit", "hits": 9}),
            LabelRecord(frame=3, cls="Pedestrian", box=Box3D((5.0, 3.0, -0.9), (0.8, 0.6, 1.8), -2.5),
                        track_id=4, score=0.5, source="click"),
            LabelRecord(frame=3, cls="Cyclist", box=Box3D((-6.0, -5.0, -0.9), (1.8, 0.7, 1.7), 0.1), track_id=9,
                        score=0.3, source="proposal",
                        extra={"num_points": 60, "visible_lw": [1.6, 0.5], "lidar_only": True, "moving_only": True}),
            LabelRecord(frame=3, cls="Van", box=Box3D((-14.0, 6.0, -0.7), (5.0, 1.9, 2.1), 1.2), track_id=7,
                        score=0.5, source="proposal", extra={"num_points": 96, "visible_lw": [2.1, 1.4], "lidar_only": True})]


@pytest.mark.parametrize("factory", ["rclpy", "rosbags_ros2", "rosbags_ros1"])
def test_marker_array_round_trip(factory):
    from rosbags.typesys import Stores, get_typestore

    factory = {"rclpy": RCLPY, "rosbags_ros2": RosbagsFactory(get_typestore(Stores.ROS2_JAZZY)),
               "rosbags_ros1": RosbagsFactory(get_typestore(Stores.ROS1_NOETIC))}[factory]
    msg = boxes_to_marker_array(_records(), 3 * 10 ** 8, "velodyne", factory)
    types = [m.type for m in msg.markers]
    assert types.count(CUBE) == 4 and types.count(TEXT_VIEW_FACING) == 4 and msg.markers[0].action == 3
    cubes = [m for m in msg.markers if m.type == CUBE]
    assert cubes[2].color.a == pytest.approx(0.4 * cubes[0].color.a)  # only motion will confirm it: faint
    back = marker_array_to_boxes(msg)
    for original, decoded in zip(_records(), back):
        assert decoded.cls == original.cls and decoded.track_id == original.track_id
        assert decoded.score == pytest.approx(original.score) and decoded.source == original.source
        assert np.allclose(decoded.box.as_array(), original.box.as_array())
        assert decoded.box.frame_id == "velodyne" and decoded.stamp_ns == 3 * 10 ** 8 and decoded.frame == 3
        # the points a box was fitted to, their extent, what last measured its track and how
        # often it was measured, when known, whether the LiDAR alone proposed it, and whether only motion confirms it
        assert decoded.extra == original.extra
