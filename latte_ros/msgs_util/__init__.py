"""The one place that knows ROS message layouts: PointCloud2, Image, CameraInfo, MarkerArray.

Decoders are duck-typed, so they read rclpy messages and rosbags messages alike; encoders
build rclpy messages (``ros_msgs``) or rosbags messages (``bag_msgs``).
"""

from latte_ros.msgs_util.pointcloud2 import (  # noqa: F401
    MalformedMessageError, cloud_dtype, decode_cloud, encode_cloud_bytes, xyz_array,
)
