"""image_fusion: non-ground cloud + image + camera info -> labelled points, proposals, overlay, crops.

Pairs each non-ground cloud with the image nearest in stamp (within ``max_stamp_diff_s``;
a sensor_msgs/Image on ``/latte/image`` or a CompressedImage on ``/latte/image/compressed``)
and with the ground cloud of its stamp (``/latte/points/ground``, whose returns show where
rays passed an object's end: see ``occlusion``; a frame whose image or ground does not come is
fused without it once the next cloud arrives, or, sent again by the player, after
``resend_grace_s``), runs the image model, and publishes
``/latte/points/labeled`` (the cloud plus ``label`` (0 background, else 1 + index in Car,
Van, Truck, Pedestrian, Cyclist, Tram), ``instance`` and ``score`` fields),
``/latte/fusion/proposals`` (MarkerArray) and ``/latte/fusion/overlay`` (the image with
points in class colours). For every box on ``/latte/click/boxes`` it
publishes the image patch on ``/latte/click/crop`` (the paper's visual confirmation).

The LiDAR-to-camera extrinsic comes from ``T_cam_from_lidar`` (16 numbers, row-major) or the
latched geometry_msgs/TransformStamped on ``/latte/camera/extrinsic`` (the player sends the
dataset's). Parameters: ``model_path`` (empty: fusion is off, and the proposals are the
LiDAR's own vehicles, ``lidar_proposals``),
``model_format``, ``labels_path``, ``tiles``, ``threads``, ``score_threshold``,
``weak_score_threshold`` (a detector's boxes scored between the two are evidence only: where
the LiDAR may propose a vehicle it did not detect), ``model_ahead``
(run the model on each image as it comes, on a thread of its own, where every image has its
cloud, as the player's have: offline, the model then works while earlier clouds are fused), and
``rectify_images`` (the image topic is a driver's raw, distorted one: remap each image to the
camera info's P first; the player's images are rectified already), the ``FusionConfig`` fields,
``sight.*`` (``SightConfig``: where the LiDAR is in the cloud's frame, for box completion) and
``lidar.*`` (``LidarProposalConfig``: vehicles the LiDAR alone proposes where the image model
passed no verdict, ``lidar.where``, and person-sized clusters, ``lidar.people``, which
box_tracker reports once they move). A missing camera, stamps too far apart, or a model that cannot be
used: a log line, and the node keeps going (a frame without fusion still gets the LiDAR's
proposals, over the whole scan).
"""

from __future__ import annotations

import sys
import threading
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, Image, PointCloud2
from visualization_msgs.msg import MarkerArray

from latte_ros.calibration import Calibration
from latte_ros.fusion import FusionConfig, crop_for_box, frame_proposals, label_points, overlay, project
from latte_ros.ground import HEIGHT_FIELD, ground_under
from latte_ros.lidar_proposals import LidarProposalConfig
from latte_ros.msgs_util.convert import cloud_msg, image_msg
from latte_ros.msgs_util.factory import stamp_to_ns
from latte_ros.msgs_util.image import rgb_from_msg
from latte_ros.msgs_util.markers import boxes_to_marker_array, marker_array_to_boxes
from latte_ros.msgs_util.pointcloud2 import MalformedMessageError, with_fields
from latte_ros.nodes.camera_input import CameraInput
from latte_ros.nodes.common import TOPICS, control_qos, data_qos, decode_points, remember, run_node
from latte_ros.nodes.params import declare_config
from latte_ros.occlusion import SightConfig
from latte_ros.segmentation import ModelError, SegmentationConfig, open_model


class ImageFusionNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("image_fusion", **kwargs)
        declare = self.declare_parameter
        model_path = declare("model_path", "").value
        self.tolerance_ns = int(declare("max_stamp_diff_s", 0.05).value * 1e9)
        extrinsic = list(declare("T_cam_from_lidar", [0.0]).value)
        self.crop_margin = declare("crop_margin", 0.15).value
        self.history = declare("history_size", 10).value
        # a cloud sent again waits this long (s) for its image and ground, re-sent with it
        self.resend_grace_s = declare("resend_grace_s", 1.0).value
        self.config = declare_config(self, FusionConfig)  # min_component_share, max_size_ratio, ...
        self.config = replace(self.config, oneclick=replace(self.config.oneclick,
                                                            sight=declare_config(self, SightConfig, "sight")),
                              lidar=declare_config(self, LidarProposalConfig, "lidar"))
        self.model = None
        if model_path:
            try:
                self.model = open_model(model_path, declare("model_format", "auto").value, declare("tiles", -1).value,
                                        declare("labels_path", "").value, declare("threads", 1).value,
                                        declare("score_threshold", SegmentationConfig.score_threshold).value,
                                        declare("weak_score_threshold", SegmentationConfig.weak_score_threshold).value)
                self.get_logger().info(f"fusion on: {self.model.name} ({self.model.format}, tiles "
                                       f"{self.model.config.tiles})")
            except (ModelError, OSError, ValueError) as error:
                self.get_logger().error(f"fusion is off: {error}")
        else:
            self.get_logger().info(f"fusion is off: no model_path configured (proposals: the LiDAR's vehicles, "
                                   f"lidar.where={self.config.lidar.where})")
        self.camera = CameraInput(self, np.asarray(extrinsic, float).reshape(4, 4) if len(extrinsic) == 16 else None,
                                  declare("rectify_images", False).value)
        # stamp -> (frame id, RGB, the model's labels of it, being made). With ``model_ahead``
        # images are taken in on a callback thread of their own, and the model runs on each as
        # it comes, on a thread of its own too (onnxruntime lets go of the GIL), while earlier
        # frames' clouds are fused. Only where every image has its cloud (the player's): a live
        # camera faster than the LiDAR would keep a core busy for nothing.
        self.images: OrderedDict[int, tuple[str, np.ndarray, Future | None]] = OrderedDict()
        self.images_lock = threading.Lock()
        ahead = bool(self.model) and declare("model_ahead", False).value
        self.model_thread = ThreadPoolExecutor(1, thread_name_prefix="image_model") if ahead else None
        self.executor_threads = 2 if ahead else 1
        image_group = MutuallyExclusiveCallbackGroup() if ahead else None
        # fusion itself stays on the node's own (mutually exclusive) group: an image taken in
        # on its thread asks for the waiting clouds to be fused there
        self.image_arrived = self.create_guard_condition(self._fuse_ready) if ahead else None
        self.clouds: OrderedDict[int, tuple[str, np.ndarray]] = OrderedDict()
        self.pending: OrderedDict[int, PointCloud2] = OrderedDict()
        self.grounds: OrderedDict[int, np.ndarray] = OrderedDict()
        self.pub_labeled = self.create_publisher(PointCloud2, TOPICS["labeled"], data_qos())
        self.pub_proposals = self.create_publisher(MarkerArray, TOPICS["proposals"], control_qos())
        self.pub_overlay = self.create_publisher(Image, TOPICS["overlay"], data_qos())
        self.pub_crop = self.create_publisher(Image, TOPICS["crop"], control_qos())
        self.create_subscription(PointCloud2, TOPICS["nonground"], self.on_cloud, data_qos())
        self.create_subscription(PointCloud2, TOPICS["ground"], self.on_ground, data_qos())
        self.create_subscription(Image, TOPICS["image"], self.on_image, data_qos(), callback_group=image_group)
        # image_transport's compressed stream of the same camera (remap it onto this name)
        self.create_subscription(CompressedImage, f"{TOPICS['image']}/compressed", self.on_image, data_qos(),
                                 callback_group=image_group)
        self.create_subscription(MarkerArray, TOPICS["click_boxes"], self.on_click_boxes, control_qos())

    # ----------------------------------------------------------------- inputs
    def on_image(self, msg: Image | CompressedImage) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        try:
            rgb = self.camera.rectified(rgb_from_msg(msg))
        except (MalformedMessageError, ValueError) as error:
            self.get_logger().error(f"ignoring image at stamp {stamp}: {error}")
            return
        labels = self.model_thread.submit(self.model, rgb) if self.model_thread else None
        with self.images_lock:
            remember(self.images, stamp, (msg.header.frame_id, rgb, labels), self.history)
        if self.image_arrived is None:
            self._fuse_ready()
        else:
            self.image_arrived.trigger()

    def on_ground(self, msg: PointCloud2) -> None:
        decoded = decode_points(self, msg, "ground cloud")
        if decoded is not None:
            remember(self.grounds, stamp_to_ns(msg.header.stamp), decoded[1], self.history)
            self._fuse_ready()

    def on_cloud(self, msg: PointCloud2) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        if self._ready(stamp):
            self.pending.pop(stamp, None)
            self._fuse(msg)
        elif stamp in self.pending:
            # sent again: the player waited for it in vain, and a last frame has no next cloud
            # to push it on; its image or ground, re-sent too, gets a moment to arrive
            self.pending[stamp] = msg
            self._fuse_after(stamp, self.resend_grace_s)
        else:  # the image or the ground of this frame may still be on its way
            remember(self.pending, stamp, msg, self.history)
            if len(self.pending) > 1:
                self._fuse(self.pending.popitem(last=False)[1])  # they never came: fused without them

    def _ready(self, stamp: int) -> bool:
        """Whether a cloud of ``stamp`` has what its fusion takes: its image (with a model),
        and its ground where a node publishes ground clouds (with a model or the LiDAR's own
        proposals, whose lines of sight take in the ground's returns)."""
        if self.model is None and self.config.lidar.where == "off":
            return True
        has_ground = stamp in self.grounds or not self.count_publishers(TOPICS["ground"])
        return has_ground and (self.model is None or self._image_for(stamp) is not None)

    def _fuse_ready(self) -> None:
        for stamp in [s for s in self.pending if self._ready(s)]:
            self._fuse(self.pending.pop(stamp))

    def _fuse_after(self, stamp: int, seconds: float) -> None:
        """Fuse the pending cloud of ``stamp`` in ``seconds`` with whatever has come by then."""
        def fire() -> None:
            timer.cancel()
            self.destroy_timer(timer)
            if stamp in self.pending:
                self.get_logger().warn(f"cloud {stamp} was sent again and its image or ground did not come: "
                                       f"fusing it without")
                self._fuse(self.pending.pop(stamp))
        timer = self.create_timer(seconds, fire)

    def on_click_boxes(self, msg: MarkerArray) -> None:
        errors: list[str] = []
        for record in marker_array_to_boxes(msg, errors):
            image = self._image_for(record.stamp_ns)
            calib = self._calibration(image[1] if image else None, record.stamp_ns)
            if image is None or calib is None:
                self.get_logger().warn(f"no crop for the {record.cls} box at {record.stamp_ns}: "
                                       f"{'no image of that stamp' if image is None else 'no camera calibration'}")
                continue
            cloud = self.clouds.get(record.stamp_ns, ("", np.zeros((0, 3))))[1]
            crop = crop_for_box(record.box, cloud, image[1], calib, self.crop_margin)
            if crop is None:
                self.get_logger().info(f"the {record.cls} box at {record.stamp_ns} is not in the camera's view")
                continue
            self.pub_crop.publish(image_msg(crop[0], "rgb8", record.stamp_ns, image[0]))
        for error in errors:
            self.get_logger().warn(f"click boxes: skipping {error}")

    # ----------------------------------------------------------------- fusion
    def destroy_node(self) -> None:
        if self.model_thread is not None:
            self.model_thread.shutdown(cancel_futures=True)
        super().destroy_node()

    def _image_for(self, stamp: int) -> tuple[str, np.ndarray, Future | None] | None:
        with self.images_lock:
            if not self.images:
                return None
            best = min(self.images, key=lambda s: abs(s - stamp))
            return self.images[best] if abs(best - stamp) <= self.tolerance_ns else None

    def _calibration(self, image: np.ndarray | None, stamp_ns: int) -> Calibration | None:
        """The calibration of the frame at ``stamp_ns`` (its own, not the latest's)."""
        return self.camera.calibration((image.shape[1], image.shape[0]) if image is not None else None, stamp_ns)

    def _fuse(self, msg: PointCloud2) -> None:
        decoded = decode_points(self, msg, "non-ground cloud")
        if decoded is None:
            return
        points, xyz = decoded
        stamp = stamp_to_ns(msg.header.stamp)
        remember(self.clouds, stamp, (msg.header.frame_id, xyz), self.history)
        image = self._image_for(stamp)
        calib = self._calibration(image[1] if image else None, stamp)
        heights = points[HEIGHT_FIELD] if HEIGHT_FIELD in (points.dtype.names or ()) else None
        under = ground_under(xyz, heights) if heights is not None else None
        if self.model is None or image is None or calib is None:
            if self.model is not None:
                why = "no image of that stamp" if image is None else "no camera info or extrinsic yet"
                self.get_logger().warn(f"no fusion for cloud {stamp}: {why}")
            # the LiDAR's own vehicle proposals, everywhere: no image model looked at any of it
            self._publish(msg, points, None, frame_proposals(xyz, None, self.config, stamp, under,
                                                             self.grounds.get(stamp)))
            return
        rgb = image[1]
        projection = project(xyz, calib, rgb.shape[1], rgb.shape[0], self.config.min_depth_m)
        point_labels = label_points(xyz, image[2].result() if image[2] else self.model(rgb), projection, self.config)
        boxes = frame_proposals(xyz, point_labels, self.config, stamp, under, self.grounds.get(stamp))
        self._publish(msg, points, point_labels, boxes)
        self.pub_overlay.publish(image_msg(overlay(rgb, projection, point_labels), "rgb8", stamp, image[0]))

    def _publish(self, msg: PointCloud2, points: np.ndarray, point_labels, boxes) -> None:
        stamp, frame_id = stamp_to_ns(msg.header.stamp), msg.header.frame_id
        count = len(points)
        labels = point_labels.label if point_labels else np.zeros(count, np.uint8)
        instance = point_labels.instance if point_labels else np.full(count, -1, np.int32)
        score = point_labels.score if point_labels else np.zeros(count, np.float32)
        self.pub_labeled.publish(cloud_msg(with_fields(points, label=labels, instance=instance, score=score),
                                           stamp, frame_id))
        self.pub_proposals.publish(boxes_to_marker_array(boxes, stamp, frame_id))


def main(args: list[str] | None = None) -> int:
    return run_node(ImageFusionNode, args)


if __name__ == "__main__":
    sys.exit(main())
