"""The camera model and LiDAR-to-camera extrinsic a node needs to project points.

CameraInfo comes on ``/latte/camera_info``; the extrinsic from a ``T_cam_from_lidar``
parameter (16 numbers, row-major) or the latched geometry_msgs/TransformStamped on
``/latte/camera/extrinsic`` (the player sends the dataset's; there is no tf2 in a pip
install). Bad messages are logged and ignored. With ``rectify``, raw (distorted) images are
remapped to the camera info's P (see ``latte_ros.rectification``).

A frame's calibration is the one of its stamp: the camera info nearest it, and the extrinsic
sent last at or before it. The player keeps frames in flight, and a KITTI object split's
frames come from different drives, each calibrated on its own day (000001's camera sees a
point 35 m out 0.57 m lower than 000000's would): the latest would belong to another frame.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo

from latte_ros.calibration import Calibration
from latte_ros.datasets.transforms import transform_matrix
from latte_ros.msgs_util.convert import CameraModel, decode_camera_info
from latte_ros.msgs_util.factory import stamp_to_ns
from latte_ros.msgs_util.pointcloud2 import MalformedMessageError
from latte_ros.nodes.common import TOPICS, data_qos, latched_qos, remember
from latte_ros.rectification import Rectifier, needs_rectification


class CameraInput:
    def __init__(self, node: Node, T_cam_from_lidar: np.ndarray | None = None, rectify: bool = False,
                 history: int = 10) -> None:
        self.node = node
        self.camera: CameraModel | None = None  # the latest
        self.cameras: OrderedDict[int, CameraModel] = OrderedDict()  # by stamp (ns), the last ``history``
        self.T_cam_from_lidar = T_cam_from_lidar  # the latest
        self.extrinsics: OrderedDict[int, np.ndarray] = OrderedDict()  # by the stamp each was sent at
        self.history = history
        self.rectify = rectify
        self.rectifier: tuple[CameraModel, Rectifier | None] | None = None
        node.create_subscription(CameraInfo, TOPICS["camera_info"], self.on_camera_info, data_qos())
        if T_cam_from_lidar is None:
            node.create_subscription(TransformStamped, TOPICS["extrinsic"], self.on_extrinsic, latched_qos())

    def on_camera_info(self, msg: CameraInfo) -> None:
        try:
            self.camera = decode_camera_info(msg)
        except MalformedMessageError as error:
            self.node.get_logger().error(f"ignoring camera info: {error}")
            return
        remember(self.cameras, stamp_to_ns(msg.header.stamp), self.camera, self.history)

    def on_extrinsic(self, msg: TransformStamped) -> None:
        try:
            self.T_cam_from_lidar = transform_matrix(msg.transform)
        except ValueError as error:
            self.node.get_logger().error(f"ignoring extrinsic: {error}")
            return
        remember(self.extrinsics, stamp_to_ns(msg.header.stamp), self.T_cam_from_lidar, self.history)

    def rectified(self, image: np.ndarray) -> np.ndarray:
        """``image`` remapped to P when ``rectify`` is on (as it is, before any camera info).
        Raises ValueError for an image the camera info does not describe."""
        if not self.rectify or self.camera is None:
            return image
        if self.rectifier is None or self.rectifier[0] is not self.camera:
            self.rectifier = (self.camera, Rectifier(self.camera) if needs_rectification(self.camera) else None)
        return self.rectifier[1](image) if self.rectifier[1] is not None else image

    def calibration(self, image_size: tuple[int, int] | None = None, stamp_ns: int | None = None
                    ) -> Calibration | None:
        """The projection for images of ``image_size`` (width, height; default the camera's)
        of the frame at ``stamp_ns`` (default: the latest), or None until both the camera info
        and the extrinsic are known."""
        camera, T_cam_from_lidar = self.camera, self.T_cam_from_lidar
        if stamp_ns is not None and self.cameras:
            camera = self.cameras[min(self.cameras, key=lambda s: abs(s - stamp_ns))]
        if stamp_ns is not None and self.extrinsics:
            sent = [s for s in self.extrinsics if s <= stamp_ns]
            T_cam_from_lidar = self.extrinsics[max(sent) if sent else min(self.extrinsics)]
        if camera is None or T_cam_from_lidar is None:
            return None
        return Calibration.from_camera(camera.P, T_cam_from_lidar, image_size or (camera.width, camera.height),
                                       camera.R)
