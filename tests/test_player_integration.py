"""The player in its own process publishes bags over real DDS; the test subscribes and acks."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import Header, UInt32
from visualization_msgs.msg import MarkerArray

from latte_ros.datasets.bag_writer import write_bag
from latte_ros.msgs_util.convert import decode_camera_info
from latte_ros.msgs_util.factory import stamp_to_ns
from latte_ros.msgs_util.image import decode_image
from latte_ros.msgs_util.markers import marker_array_to_boxes
from latte_ros.msgs_util.pointcloud2 import decode_cloud
from latte_ros.nodes.common import TOPICS, control_qos, data_qos, latched_qos
from ros_helpers import Spinner, node_process, wait_until


class Collector(Node):
    """Receives what the player sends and acknowledges each cloud (the lockstep consumer)."""

    def __init__(self, context, ack: bool = True) -> None:
        super().__init__("collector", context=context)
        self.clouds, self.images, self.infos, self.gt, self.done = {}, {}, {}, {}, []
        self.ack = ack
        self.ack_pub = self.create_publisher(Header, TOPICS["ack"], control_qos())
        self.create_subscription(PointCloud2, TOPICS["points"], self._on_cloud, data_qos())
        self.create_subscription(Image, TOPICS["image"], lambda m: self._keep(self.images, m), data_qos())
        self.create_subscription(CameraInfo, TOPICS["camera_info"], lambda m: self._keep(self.infos, m), data_qos())
        self.create_subscription(MarkerArray, TOPICS["gt_boxes"], self._on_gt, data_qos())
        self.create_subscription(UInt32, TOPICS["player_done"], lambda m: self.done.append(m.data), latched_qos())

    def _keep(self, store, msg) -> None:
        store[stamp_to_ns(msg.header.stamp)] = msg

    def _on_gt(self, msg) -> None:
        boxes = marker_array_to_boxes(msg)
        if boxes:
            self.gt[boxes[0].stamp_ns] = boxes

    def _on_cloud(self, msg) -> None:
        self._keep(self.clouds, msg)
        if self.ack:
            self.ack_pub.publish(Header(stamp=msg.header.stamp, frame_id=msg.header.frame_id))


@pytest.mark.parametrize("storage,name", [("mcap", "seq_mcap"), ("ros1", "seq.bag")])
def test_player_lockstep_delivers_every_message_intact(tmp_path, small_synthetic, ros_context, domain_id,
                                                       storage, name):
    bag = write_bag(small_synthetic, tmp_path / name, storage)
    collector = Collector(ros_context)
    spinner = Spinner(ros_context, collector)
    process = node_process("latte-ros-player", ["--ros-args", "-p", f"source:={bag}", "-p", "mode:=lockstep",
                                                "-p", "wait_timeout_s:=30.0"], domain_id, tmp_path / "player.log")
    try:
        assert process.wait(timeout=90) == 0, (tmp_path / "player.log").read_text()
        assert wait_until(lambda: collector.done == [4], 5), collector.done
    finally:
        if process.poll() is None:
            process.kill()
        spinner.close()
    assert len(collector.clouds) == 4
    for frame in small_synthetic:
        cloud = collector.clouds[frame.stamp_ns]
        assert cloud.header.frame_id == "velodyne"
        assert np.array_equal(decode_cloud(cloud), frame.points)
        assert np.array_equal(decode_image(collector.images[frame.stamp_ns]), frame.image)
        assert np.allclose(decode_camera_info(collector.infos[frame.stamp_ns]).P, frame.calib.P)
        assert [r.box for r in collector.gt[frame.stamp_ns]] == [r.box for r in frame.gt]


def test_player_rate_mode_on_real_ros1_bag(tmp_path, ros_context, domain_id):
    from conftest import shared_path

    bag = shared_path("bags", "sick_lms1xx_rms1xxx_ros1.bag")
    collector = Collector(ros_context, ack=False)
    spinner = Spinner(ros_context, collector)
    process = node_process("latte-ros-player", ["--ros-args", "-p", f"source:={bag}", "-p", "points_topic_in:=/cloud",
                                                "-p", "rate:=4.0", "-p", "max_frames:=20",
                                                "-p", "wait_for_subscribers:=true"],
                           domain_id, tmp_path / "player.log")
    try:
        assert wait_until(lambda: collector.done, 60), (tmp_path / "player.log").read_text()
        assert process.wait(timeout=30) == 0
    finally:
        if process.poll() is None:
            process.kill()
        spinner.close()
    # reliable QoS at 40 Hz on loopback: all 20 arrive, with the data's own stamps
    assert len(collector.clouds) == 20
    for msg in collector.clouds.values():
        points = decode_cloud(msg)
        assert points.dtype.names == ("x", "y", "z", "intensity") and len(points) <= 541


def test_player_reports_bad_source(tmp_path, domain_id):
    process = node_process("latte-ros-player", ["--ros-args", "-p", f"source:={tmp_path / 'missing.bag'}"],
                           domain_id, tmp_path / "player.log")
    assert process.wait(timeout=60) == 2
    assert "data source not found" in (tmp_path / "player.log").read_text()
