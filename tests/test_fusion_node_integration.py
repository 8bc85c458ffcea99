"""image_fusion as its own process over real DDS with the shipped synthetic model: labelled
cloud, proposals, overlay, crops; and without a usable model: fusion off, the LiDAR's own
vehicle proposals."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
import pytest
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2
from visualization_msgs.msg import MarkerArray

from latte_ros.geometry import bev_iou
from latte_ros.ground import HEIGHT_FIELD, segment_ground
from latte_ros.msgs_util.convert import (CameraModel, camera_info_msg, cloud_msg, compressed_image_msg, image_msg,
                                        transform_stamped_msg)
from latte_ros.msgs_util.markers import boxes_to_marker_array, marker_array_to_boxes
from latte_ros.msgs_util.pointcloud2 import decode_cloud, with_fields
from latte_ros.nodes.common import TOPICS, control_qos, data_qos, latched_qos
from latte_ros.oneclick import prepare
from latte_ros.msgs_util.pointcloud2 import xyz_array
from ros_helpers import Spinner, node_process, wait_connected, wait_until


class _Probe:
    def __init__(self, node: Node) -> None:
        self.labeled, self.proposals, self.overlay, self.crops = [], [], [], []
        self.outputs = [node.create_subscription(PointCloud2, TOPICS["labeled"], self.labeled.append, data_qos()),
                        node.create_subscription(MarkerArray, TOPICS["proposals"], self.proposals.append,
                                                 control_qos())]
        node.create_subscription(Image, TOPICS["overlay"], self.overlay.append, data_qos())
        node.create_subscription(Image, TOPICS["crop"], self.crops.append, control_qos())
        self.image = node.create_publisher(Image, TOPICS["image"], data_qos())
        self.compressed = node.create_publisher(CompressedImage, f"{TOPICS['image']}/compressed", data_qos())
        self.info = node.create_publisher(CameraInfo, TOPICS["camera_info"], data_qos())
        self.extrinsic = node.create_publisher(TransformStamped, TOPICS["extrinsic"], latched_qos())
        self.cloud = node.create_publisher(PointCloud2, TOPICS["nonground"], data_qos())
        self.clicks = node.create_publisher(MarkerArray, TOPICS["click_boxes"], control_qos())

    def send_frame(self, frame, nonground_points, codec: str = "") -> None:
        height, width = frame.image.shape[:2]
        self.extrinsic.publish(transform_stamped_msg(frame.calib.T_cam_from_lidar, frame.stamp_ns, "camera",
                                                     "velodyne"))
        self.info.publish(camera_info_msg(CameraModel(width, height, frame.calib.K, frame.calib.P, np.zeros(5)),
                                          frame.stamp_ns, "camera"))
        if codec:
            self.compressed.publish(compressed_image_msg(frame.image, frame.stamp_ns, "camera", codec=codec))
        else:
            self.image.publish(image_msg(frame.image, "rgb8", frame.stamp_ns, "camera"))
        self.cloud.publish(cloud_msg(nonground_points, frame.stamp_ns, "velodyne"))


@pytest.mark.parametrize("codec, ahead", [("", False), ("png", False), ("png", True)])
def test_image_fusion_node_over_dds(tmp_path, small_synthetic, ros_context, domain_id, codec, ahead):
    """Raw images, and image_transport's compressed stream (after a corrupt one, logged); and
    with ``model_ahead``, images taken in and labelled on threads of their own."""
    frame = small_synthetic[1]
    prepared = prepare(xyz_array(frame.points, np.float64))
    keep = np.isfinite(xyz_array(frame.points)).all(axis=1)
    nonground = frame.points[keep][~prepared.ground.ground]
    node = Node("fusion_tester", context=ros_context)
    probe = _Probe(node)
    spinner = Spinner(ros_context, node)
    log = tmp_path / "fusion.log"
    process = node_process("latte-ros-image-fusion", ["--ros-args", "-p", "model_path:=synthetic",
                                                      "-p", f"model_ahead:={'true' if ahead else 'false'}"], domain_id, log)
    try:
        images = probe.compressed if codec else probe.image
        assert wait_connected([probe.cloud, images], probe.outputs, timeout_s=30), log.read_text()
        if codec:
            corrupt = compressed_image_msg(frame.image, frame.stamp_ns, "camera", codec=codec)
            corrupt.data = corrupt.data[: len(corrupt.data) // 3]
            probe.compressed.publish(corrupt)
            assert wait_until(lambda: "ignoring image" in log.read_text(), 10), log.read_text()
        for _ in range(3):  # the latched extrinsic and camera info may reach the node after the first frame
            probe.send_frame(frame, nonground, codec)
            if wait_until(lambda: probe.overlay, 5):
                break
        # a frame that beat the camera info or the extrinsic to the node went out unlabelled
        # (logged); the one after them is fused
        def labelled_points(msg) -> int:
            return int((decode_cloud(msg)["label"] > 0).sum())

        assert wait_until(lambda: any(labelled_points(m) > 100 for m in list(probe.labeled)), 20), log.read_text()
        assert wait_until(lambda: any(marker_array_to_boxes(m) for m in list(probe.proposals)), 10)
        labeled = decode_cloud(max(probe.labeled, key=labelled_points))
        assert {"label", "instance", "score"} <= set(labeled.dtype.names) and len(labeled) == len(nonground)
        boxes = max((marker_array_to_boxes(m) for m in probe.proposals), key=len)
        assert boxes and all(b.source == "proposal" for b in boxes)
        overlay = probe.overlay[-1]
        assert (overlay.width, overlay.height) == (frame.image.shape[1], frame.image.shape[0])
        target = max((r for r in frame.gt if r.cls == "Car"), key=lambda r: r.extra["num_points"])
        probe.clicks.publish(boxes_to_marker_array([target.with_box(target.box)], frame.stamp_ns, "velodyne"))
        assert wait_until(lambda: probe.crops, 10), log.read_text()
        assert 4 < probe.crops[-1].width <= frame.image.shape[1]
        assert process.poll() is None
        assert "fusion on" in log.read_text()
    finally:
        process.terminate()
        process.wait(timeout=20)
        spinner.close()


def test_image_fusion_without_usable_model_keeps_going(tmp_path, small_synthetic, ros_context, domain_id):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"nonsense")
    frame = small_synthetic[0]
    node = Node("fusion_tester_off", context=ros_context)
    probe = _Probe(node)
    spinner = Spinner(ros_context, node)
    log = tmp_path / "fusion_off.log"
    process = node_process("latte-ros-image-fusion", ["--ros-args", "-p", f"model_path:={bad}"], domain_id, log)
    try:
        assert wait_connected([probe.cloud], probe.outputs, timeout_s=30), \
            log.read_text()
        probe.cloud.publish(cloud_msg(frame.points, frame.stamp_ns, "velodyne"))  # no camera at all
        assert wait_until(lambda: probe.proposals and probe.labeled, 20), log.read_text()
        # a cloud without its height above the ground tells nothing of what stands on it
        assert marker_array_to_boxes(probe.proposals[-1]) == []
        assert (decode_cloud(probe.labeled[-1])["label"] == 0).all()
        assert "fusion is off" in log.read_text() and process.poll() is None
        # ground_segmentation's cloud: the LiDAR's own vehicles, over the whole scan
        points = frame.points[np.isfinite(xyz_array(frame.points)).all(axis=1)]
        result = segment_ground(xyz_array(points, np.float64))
        nonground = with_fields(points[~result.ground], **{HEIGHT_FIELD: result.heights_m[~result.ground].astype(np.float32)})
        probe.cloud.publish(cloud_msg(nonground, frame.stamp_ns + 100_000_000, "velodyne"))
        assert wait_until(lambda: len(probe.proposals) >= 2, 20), log.read_text()
        proposed = marker_array_to_boxes(probe.proposals[-1])
        boxes = [b for b in proposed if not b.extra.get("moving_only")]
        vehicles = [g for g in frame.gt if g.cls in ("Car", "Van") and g.extra["num_points"] >= 100]
        found = [g for g in vehicles if any(bev_iou(b.box, g.box) >= 0.5 for b in boxes)]
        assert boxes and {b.cls for b in boxes} <= {"Car", "Van"} and len(found) >= 0.5 * len(vehicles), \
            ([b.box for b in boxes], [g.box for g in vehicles])
        # and the person-sized and truck-sized clusters, for box_tracker to report once they move
        candidates = [b for b in proposed if b.extra.get("moving_only")]
        assert candidates and {b.cls for b in candidates} <= {"Pedestrian", "Cyclist", "Truck"}
    finally:
        process.terminate()
        process.wait(timeout=20)
        spinner.close()


def test_image_fusion_with_a_parameter_out_of_its_choices_says_which_and_exits(tmp_path, domain_id):
    log = tmp_path / "bad_parameter.log"
    process = node_process("latte-ros-image-fusion", ["--ros-args", "-p", "lidar.where:=nowhere"], domain_id, log)
    assert process.wait(timeout=30) == 2
    text = log.read_text()
    assert "cannot start" in text and "where='nowhere': one of outside_view, everywhere, off" in text
    assert "Traceback" not in text


def test_image_fusion_takes_fusion_config_parameters(ros_context):
    """Every FusionConfig field is a node parameter of the same name."""
    from rclpy.parameter import Parameter

    from latte_ros.fusion import FusionConfig
    from latte_ros.nodes.image_fusion import ImageFusionNode

    node = ImageFusionNode(context=ros_context, parameter_overrides=[
        Parameter("min_component_share", Parameter.Type.DOUBLE, 0.55),
        Parameter("adopt_component", Parameter.Type.BOOL, False),
        Parameter("sight.sensor_xyz", Parameter.Type.DOUBLE_ARRAY, [1.2, 0.0, 1.9]),
        Parameter("lidar.where", Parameter.Type.STRING, "everywhere"),
        Parameter("lidar.max_range_m", Parameter.Type.DOUBLE, 40.0)])
    try:
        assert node.config.min_component_share == 0.55 and node.config.adopt_component is False
        assert node.config.max_size_ratio == FusionConfig().max_size_ratio
        assert node.has_parameter("min_semantic_confidence")
        # lines of sight from the LiDAR where a base_link cloud has it (prelabel --sensor-xyz)
        assert node.config.oneclick.sight.sensor_xyz == (1.2, 0.0, 1.9) and node.config.oneclick.sight.enabled
        assert (node.config.lidar.where, node.config.lidar.max_range_m) == ("everywhere", 40.0)
    finally:
        node.destroy_node()


def test_image_fusion_rectifies_raw_images_when_asked(ros_context, small_synthetic):
    """``rectify_images``: a driver's distorted image_raw is remapped to the camera info's P
    before the model sees it and points are projected onto it."""
    from rclpy.parameter import Parameter

    from conftest import distorted_view
    from latte_ros.nodes.image_fusion import ImageFusionNode

    frame = small_synthetic[0]
    height, width = frame.image.shape[:2]
    K, D = frame.calib.K, np.array([-0.3, 0.1, 0.001, -0.001, 0.0])
    raw = distorted_view(frame.image, K, D)
    centre = np.s_[20:-20, 60:-60]
    for rectify in (True, False):
        node = ImageFusionNode(context=ros_context, parameter_overrides=[
            Parameter("rectify_images", Parameter.Type.BOOL, rectify)])
        try:
            assert np.array_equal(node.camera.rectified(raw), raw)  # no camera info yet: as it came
            node.camera.on_camera_info(camera_info_msg(CameraModel(width, height, K, frame.calib.P, D), 0, "camera"))
            error = np.abs(node.camera.rectified(raw)[centre].astype(int) - frame.image[centre].astype(int)).mean()
            assert (error < 4.0) if rectify else np.array_equal(node.camera.rectified(raw), raw), error
        finally:
            node.destroy_node()
