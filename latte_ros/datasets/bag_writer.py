"""Write frames of any dataset as a bag: ROS 2 (mcap or sqlite3) or ROS 1.

Topics: ``/points`` PointCloud2, ``/camera/image`` Image (rgb8; or CompressedImage on
``/camera/image/compressed`` as image_transport names it, with ``image_codec``), ``/camera/camera_info``,
``/tf_static`` (LiDAR -> camera), ``/tf`` (odom -> LiDAR, for frames that know the LiDAR's
pose), ``/gt/boxes`` MarkerArray. Messages of one frame share its stamp; ground truth is
written first so readers meet it before the cloud.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from latte_ros.datasets.base import DatasetError, Frame
from latte_ros.msgs_util.convert import (CameraModel, camera_info_msg, cloud_msg, compressed_image_msg, image_msg,
                                        transform_stamped_msg)
from latte_ros.msgs_util.factory import RosbagsFactory
from latte_ros.msgs_util.markers import boxes_to_marker_array

FORMATS = ("mcap", "sqlite3", "ros1")


@dataclass(frozen=True)
class BagTopics:
    points: str = "/points"
    image: str = "/camera/image"
    camera_info: str = "/camera/camera_info"
    gt: str = "/gt/boxes"
    world_frame: str = "odom"


def _tf_static(factory: RosbagsFactory, frame: Frame, stamp_ns: int):
    # T_lidar_from_cam: the camera's pose in the LiDAR frame, as tf holds it
    stamped = transform_stamped_msg(np.linalg.inv(frame.calib.T_cam_from_lidar), stamp_ns, frame.lidar_frame,
                                    frame.camera_frame, factory)
    return factory.new("tf2_msgs/msg/TFMessage", transforms=[stamped])


class BagSink:
    """A new bag, written message by message with rosbags' own serializer (no rclpy):
    ``with BagSink(path, "mcap") as sink: sink.write(topic, msgtype, msg, stamp_ns)``;
    ``sink.factory`` builds the messages."""

    def __init__(self, path: str | Path, storage: str = "mcap") -> None:
        from rosbags.typesys import Stores, get_typestore

        if storage not in FORMATS:
            raise ValueError(f"storage must be one of {FORMATS}, got {storage!r}")
        self.path = Path(path)
        if self.path.exists():
            raise DatasetError(f"{self.path} exists already; bags are never overwritten")
        self.ros1 = storage == "ros1"
        self.typestore = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_JAZZY)
        if "tf2_msgs/msg/TFMessage" not in self.typestore.types:
            from rosbags.typesys import get_types_from_msg
            self.typestore.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                       "tf2_msgs/msg/TFMessage"))
        self.factory = RosbagsFactory(self.typestore)
        if self.ros1:
            from rosbags.rosbag1 import Writer
            self.writer = Writer(self.path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self.writer = Writer(self.path, version=9, storage_plugin=plugin)
        self._serialize = self.typestore.serialize_ros1 if self.ros1 else self.typestore.serialize_cdr
        self._connections: dict[str, object] = {}

    def write(self, topic: str, msgtype: str, msg, stamp_ns: int) -> None:
        if topic not in self._connections:
            kwargs = {"latching": 1} if self.ros1 and topic == "/tf_static" else {}
            self._connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.typestore, **kwargs)
        self.writer.write(self._connections[topic], stamp_ns, self._serialize(msg, msgtype))

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def __enter__(self) -> "BagSink":
        self.writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self.writer.close()


def write_bag(frames: Iterable[Frame], path: str | Path, storage: str = "mcap",
              topics: BagTopics = BagTopics(), image_codec: str = "") -> Path:
    """Write ``frames`` to a new bag at ``path`` (a folder for ROS 2, a file for ROS 1);
    ``image_codec`` "jpeg" or "png" writes images compressed."""
    with BagSink(path, storage) as sink:
        _write_frames(sink, frames, topics, image_codec)
    return Path(path)


def _write_frames(sink: BagSink, frames: Iterable[Frame], topics: BagTopics, image_codec: str) -> None:
    write, factory = sink.write, sink.factory
    for frame in frames:
        stamp = frame.stamp_ns
        if frame.calib is not None and not sink.has_topic("/tf_static"):
            write("/tf_static", "tf2_msgs/msg/TFMessage", _tf_static(factory, frame, stamp), stamp)
        if "T_world_from_lidar" in frame.extra:
            stamped = transform_stamped_msg(frame.extra["T_world_from_lidar"], stamp, topics.world_frame,
                                            frame.lidar_frame, factory)
            write("/tf", "tf2_msgs/msg/TFMessage", factory.new("tf2_msgs/msg/TFMessage", transforms=[stamped]),
                  stamp)
        if frame.gt:
            write(topics.gt, "visualization_msgs/msg/MarkerArray",
                  boxes_to_marker_array(frame.gt, stamp, frame.lidar_frame, factory), stamp)
        if frame.image is not None and frame.calib is not None:
            height, width = frame.image.shape[:2]
            model = CameraModel(width, height, frame.calib.K, frame.calib.P, np.zeros(5))
            write(topics.camera_info, "sensor_msgs/msg/CameraInfo",
                  camera_info_msg(model, stamp, frame.camera_frame, factory), stamp)
            if image_codec:
                write(f"{topics.image}/compressed", "sensor_msgs/msg/CompressedImage",
                      compressed_image_msg(frame.image, stamp, frame.camera_frame, factory, image_codec), stamp)
            else:
                write(topics.image, "sensor_msgs/msg/Image",
                      image_msg(frame.image, "rgb8", stamp, frame.camera_frame, factory), stamp)
        write(topics.points, "sensor_msgs/msg/PointCloud2",
              cloud_msg(frame.points, stamp, frame.lidar_frame, factory), stamp)
