"""ground_segmentation: /latte/points -> /latte/points/nonground, /latte/points/ground.

Every input field is kept in both outputs; the non-ground cloud also carries
``height_above_ground`` (float32, m above the local ground plane), so the stages after it
(fusion, tracker) stand boxes on the ground. The parameters are GroundConfig's fields
(``sectors``, ``range_edges_m``, ``distance_threshold_m``, ...).
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from latte_ros.ground import HEIGHT_FIELD, GroundConfig, segment_ground
from latte_ros.msgs_util.convert import cloud_msg
from latte_ros.msgs_util.pointcloud2 import with_fields
from latte_ros.msgs_util.factory import stamp_to_ns
from latte_ros.nodes.common import TOPICS, data_qos, decode_points, run_node
from latte_ros.nodes.params import declare_config


class GroundSegmentationNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("ground_segmentation", **kwargs)
        self.config = declare_config(self, GroundConfig)
        self.pub_nonground = self.create_publisher(PointCloud2, TOPICS["nonground"], data_qos())
        self.pub_ground = self.create_publisher(PointCloud2, TOPICS["ground"], data_qos())
        self.create_subscription(PointCloud2, TOPICS["points"], self.on_cloud, data_qos())

    def on_cloud(self, msg: PointCloud2) -> None:
        decoded = decode_points(self, msg)
        if decoded is None:
            return
        points, xyz = decoded
        stamp = stamp_to_ns(msg.header.stamp)
        result = segment_ground(xyz, self.config)
        heights = result.heights_m[~result.ground].astype(np.float32)
        frame_id = msg.header.frame_id
        self.pub_ground.publish(cloud_msg(points[result.ground], stamp, frame_id))
        self.pub_nonground.publish(cloud_msg(with_fields(points[~result.ground], **{HEIGHT_FIELD: heights}),
                                             stamp, frame_id))


def main(args: list[str] | None = None) -> int:
    return run_node(GroundSegmentationNode, args)


if __name__ == "__main__":
    sys.exit(main())
