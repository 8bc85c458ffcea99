"""Encoders of PointCloud2, Image and CameraInfo messages; decoders of CameraInfo."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from latte_ros.msgs_util.factory import RCLPY, MessageFactory, header
from latte_ros.msgs_util.image import encode_compressed, encode_image_fields
from latte_ros.msgs_util.pointcloud2 import MalformedMessageError, encode_cloud_bytes


def cloud_msg(points: np.ndarray, stamp_ns: int, frame_id: str, factory: MessageFactory = RCLPY,
              organized_shape: tuple[int, int] | None = None, is_dense: bool | None = None) -> Any:
    """PointCloud2 of a structured array; ``organized_shape`` = (height, width) for organized clouds."""
    specs, point_step, big, buffer = encode_cloud_bytes(points)
    count = buffer.shape[0]
    height, width = organized_shape if organized_shape else (1, count)
    if height * width != count:
        raise ValueError(f"organized shape {organized_shape} does not hold {count} points")
    fields = [factory.new("sensor_msgs/msg/PointField", name=s.name, offset=s.offset, datatype=s.datatype,
                          count=s.count) for s in specs]
    if is_dense is None:
        names = [n for n in ("x", "y", "z") if n in buffer.dtype.names]
        is_dense = bool(all(np.isfinite(buffer[n]).all() for n in names))
    return factory.new("sensor_msgs/msg/PointCloud2", header=header(factory, stamp_ns, frame_id),
                       height=height, width=width, fields=fields, is_bigendian=big, point_step=point_step,
                       row_step=point_step * width, data=factory.byte_buffer(buffer), is_dense=is_dense)


def image_msg(image: np.ndarray, encoding: str, stamp_ns: int, frame_id: str,
              factory: MessageFactory = RCLPY) -> Any:
    height, width, step, data = encode_image_fields(image, encoding)
    return factory.new("sensor_msgs/msg/Image", header=header(factory, stamp_ns, frame_id), height=height,
                       width=width, encoding=encoding, is_bigendian=0, step=step, data=factory.byte_buffer(data))


def compressed_image_msg(image_rgb: np.ndarray, stamp_ns: int, frame_id: str, factory: MessageFactory = RCLPY,
                         codec: str = "jpeg") -> Any:
    fmt, data = encode_compressed(image_rgb, codec)
    return factory.new("sensor_msgs/msg/CompressedImage", header=header(factory, stamp_ns, frame_id), format=fmt,
                       data=factory.byte_buffer(data))


@dataclass(frozen=True)
class CameraModel:
    """A camera as CameraInfo holds it: K and D of the raw image, R the rotation into the
    rectified frame, P the projection of the rectified image (for rectified images P's left
    3x3 is K)."""

    width: int
    height: int
    K: np.ndarray
    P: np.ndarray
    D: np.ndarray
    distortion_model: str = "plumb_bob"
    R: np.ndarray = field(default_factory=lambda: np.eye(3))


def camera_info_msg(model: CameraModel, stamp_ns: int, frame_id: str, factory: MessageFactory = RCLPY) -> Any:
    return factory.new("sensor_msgs/msg/CameraInfo", header=header(factory, stamp_ns, frame_id),
                       height=int(model.height), width=int(model.width), distortion_model=model.distortion_model,
                       d=[float(v) for v in np.ravel(model.D)] if factory is RCLPY else np.asarray(model.D, float).ravel(),
                       k=np.asarray(model.K, float).ravel(), r=np.asarray(model.R, float).ravel(),
                       p=np.asarray(model.P, float).ravel())


def decode_camera_info(msg: Any) -> CameraModel:
    K = np.asarray(_field(msg, "k"), dtype=float).reshape(3, 3)
    P = np.asarray(_field(msg, "p"), dtype=float).reshape(3, 4)
    if not np.any(K) or not np.any(P):
        raise MalformedMessageError("CameraInfo has an all-zero K or P (camera not calibrated)")
    R = np.asarray(_field(msg, "r"), dtype=float).reshape(3, 3)
    if not np.any(R):
        R = np.eye(3)  # unset: a monocular camera
    return CameraModel(int(msg.width), int(msg.height), K, P, np.asarray(_field(msg, "d"), dtype=float),
                       str(msg.distortion_model), R)


def _field(msg: Any, name: str) -> Any:
    """A field by its ROS 2 name, or by the ROS 1 capitalised name (K, D, P, R)."""
    return getattr(msg, name) if hasattr(msg, name) else getattr(msg, name.upper())


def _quaternion(factory: MessageFactory, rotation: np.ndarray) -> Any:
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(rotation).as_quat()  # x, y, z, w
    return factory.new("geometry_msgs/msg/Quaternion", x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def transform_stamped_msg(T_parent_from_child: np.ndarray, stamp_ns: int, parent: str, child: str,
                          factory: MessageFactory = RCLPY) -> Any:
    """geometry_msgs/TransformStamped of a rigid 4x4 (header frame = parent)."""
    T = np.asarray(T_parent_from_child, dtype=float)
    transform = factory.new(
        "geometry_msgs/msg/Transform",
        translation=factory.new("geometry_msgs/msg/Vector3", x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
        rotation=_quaternion(factory, T[:3, :3]))
    return factory.new("geometry_msgs/msg/TransformStamped", header=header(factory, stamp_ns, parent),
                       child_frame_id=child, transform=transform)


def odometry_msg(T_world_from_body: np.ndarray, stamp_ns: int, world_frame: str, body_frame: str,
                 factory: MessageFactory = RCLPY) -> Any:
    """nav_msgs/Odometry holding the pose of ``body_frame`` in ``world_frame`` (no twist)."""
    T = np.asarray(T_world_from_body, dtype=float)
    pose = factory.new("geometry_msgs/msg/Pose", position=factory.new(
        "geometry_msgs/msg/Point", x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
        orientation=_quaternion(factory, T[:3, :3]))
    return factory.new("nav_msgs/msg/Odometry", header=header(factory, stamp_ns, world_frame),
                       child_frame_id=body_frame, pose=factory.new("geometry_msgs/msg/PoseWithCovariance", pose=pose))
