"""The player in its own process publishes bags over real DDS; the test subscribes and acks."""

from __future__ import annotations

import time

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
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


class SlowRecorder(Collector):
    """Acknowledges each cloud ``delay_s`` after it came, as a graph slower than the rate
    does, except the ones it ``skips`` (a live graph drops what it cannot keep up with)."""

    def __init__(self, context, delay_s: float, skips: int) -> None:
        super().__init__(context, ack=False)
        self.delay_s, self.skips = delay_s, skips
        self.due: list[tuple[float, Header]] = []
        self.acked: list[tuple[float, int]] = []
        self.done_at: list[float] = []
        self.create_subscription(UInt32, TOPICS["player_done"], lambda m: self.done_at.append(time.monotonic()),
                                 latched_qos())
        self.create_timer(0.05, self._ack_due)

    def _on_cloud(self, msg) -> None:
        super()._on_cloud(msg)
        if stamp_to_ns(msg.header.stamp) not in self.skips:
            self.due.append((time.monotonic() + self.delay_s, msg.header))

    def _ack_due(self) -> None:
        while self.due and self.due[0][0] <= time.monotonic():
            header = self.due.pop(0)[1]
            self.ack_pub.publish(Header(stamp=header.stamp, frame_id=header.frame_id))
            self.acked.append((time.monotonic(), stamp_to_ns(header.stamp)))


def test_player_at_rate_ends_once_the_graph_has_recorded_the_frames_still_in_it(tmp_path, small_synthetic,
                                                                               ros_context, domain_id):
    """At the sensor's rate the player used to end the run right after its last frame, and the
    frames a slower graph still held were lost: it now waits for the recorder's acks until
    none has come for ``settle_s``, then says how many frames went unrecorded."""
    bag = write_bag(small_synthetic, tmp_path / "seq_mcap")
    skipped = small_synthetic[1].stamp_ns
    recorder = SlowRecorder(ros_context, delay_s=1.5, skips={skipped})
    spinner = Spinner(ros_context, recorder)
    process = node_process("latte-ros-player", ["--ros-args", "-p", f"source:={bag}", "-p", "rate:=4.0",
                                                "-p", "wait_for_subscribers:=true", "-p", "settle_s:=2.5"],
                           domain_id, tmp_path / "player.log")
    try:
        assert process.wait(timeout=60) == 0, (tmp_path / "player.log").read_text()
        assert wait_until(lambda: recorder.done_at, 5)
    finally:
        if process.poll() is None:
            process.kill()
        spinner.close()
    log = (tmp_path / "player.log").read_text()
    assert sorted(stamp for _, stamp in recorder.acked) == sorted(f.stamp_ns for f in small_synthetic
                                                                   if f.stamp_ns != skipped)
    assert recorder.done_at[0] >= max(t for t, _ in recorder.acked), log  # done only after every late ack
    assert "1 of the last pass's 4 frames were not recorded" in log, log


def test_player_reports_bad_source(tmp_path, domain_id):
    process = node_process("latte-ros-player", ["--ros-args", "-p", f"source:={tmp_path / 'missing.bag'}"],
                           domain_id, tmp_path / "player.log")
    assert process.wait(timeout=60) == 2
    assert "data source not found" in (tmp_path / "player.log").read_text()


class PoseListener(Collector):
    """A lockstep consumer that also takes the player's poses, as box_tracker does; with
    ``durability`` TRANSIENT_LOCAL its subscription is in the graph but matches no volatile
    publisher (a stage that discovery has not yet connected looks the same to the player)."""

    def __init__(self, context, durability: DurabilityPolicy) -> None:
        super().__init__(context)
        self.poses: dict[int, Odometry] = {}
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=durability, depth=50)
        self.create_subscription(Odometry, TOPICS["odom"], lambda m: self._keep(self.poses, m), qos)


@pytest.mark.parametrize("durability", [DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL])
def test_player_starts_once_its_publishers_reach_the_stages_it_waits_for(tmp_path, small_synthetic, ros_context,
                                                                        domain_id, durability):
    """Frame 0's pose goes to the tracker once: the player waits until its odometry publisher
    has matched the named stage, not only until that stage's subscription is in the graph."""
    bag = write_bag(small_synthetic, tmp_path / "seq.mcap", "mcap")
    listener = PoseListener(ros_context, durability)
    spinner = Spinner(ros_context, listener)
    process = node_process("latte-ros-player", ["--ros-args", "-p", f"source:={bag}", "-p", "mode:=lockstep",
                                                "-p", "wait_timeout_s:=8.0",
                                                "-p", "ready_topics:=['/latte/odom:collector']"],
                           domain_id, tmp_path / "player.log")
    try:
        code = process.wait(timeout=90)
    finally:
        if process.poll() is None:
            process.kill()
        spinner.close()
    log = (tmp_path / "player.log").read_text()
    if durability == DurabilityPolicy.VOLATILE:
        assert code == 0, log
        assert sorted(listener.poses) == [frame.stamp_ns for frame in small_synthetic]
    else:
        assert code == 3 and not listener.clouds, log
        assert f"still waiting for 1 subscriber(s) of {TOPICS['odom']} matched to this player" in log, log
