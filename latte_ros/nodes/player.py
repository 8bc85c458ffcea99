"""player: publishes a dataset's frames on the latte topics, at sensor rate or in lockstep.

Parameters: ``source`` (bag path, KITTI folder or ``synthetic``), ``mode`` (``rate`` or
``lockstep``), ``rate`` (real-time factor), ``loop``, ``start``, ``max_frames``,
``lockstep_timeout_s`` (send a frame again when its ack is this late: a stage that matched late lost it),
``wait_for_subscribers`` (rate mode: start once someone subscribes to the points),
``wait_timeout_s`` (give up if nobody subscribes/acks), ``settle_s`` (rate mode: after the last
frame, wait for the recorder's acks until this long passes without one), bag topic names ``points_topic_in``,
``image_topic_in``, ``camera_info_topic_in``, ``odom_topic_in`` (a nav_msgs/Odometry topic to
take the LiDAR's poses from, where the bag's /tf has none), a bag's ``world_frame`` (its odometry frame, when
not odom, map or world) and ``rectify`` (auto, yes, no), and ``synthetic_frames`` /
``synthetic_seed``.
Lockstep: frame k+1 goes out only after a std_msgs/Header on ``/latte/ack`` carries frame
k's stamp (``lockstep_window`` > 1: frame k+1-window's), so no frame is lost however slow the
consumers are; a window keeps every stage busy (the queues hold ``qos_depth`` frames).
A dataset whose frames know the LiDAR's pose (``has_poses``) has it published per frame as
nav_msgs/Odometry on ``/latte/odom`` (the tracker then tracks in that world frame).
A frame whose cloud cannot be read (``Frame.error``) is logged and announced on
``/latte/player/unreadable`` for the recorder to record, and play goes on.
Every stage keys a frame by its stamp, so a frame whose stamp an earlier frame of the run
already had (a sensor driver that stamps several clouds alike) goes out 1 ns later, with a
warning, instead of being taken for that frame.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import threading
import time
from collections import deque

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import Header, String, UInt32
from visualization_msgs.msg import MarkerArray

from latte_ros.datasets import DatasetError, Frame, bag_options_of_player, open_dataset
from latte_ros.msgs_util.convert import (CameraModel, camera_info_msg, cloud_msg, image_msg, odometry_msg,
                                        transform_stamped_msg)
from latte_ros.msgs_util.factory import stamp_fields, stamp_to_ns
from latte_ros.msgs_util.markers import boxes_to_marker_array
from latte_ros.nodes.common import TOPICS, control_qos, data_qos, latched_qos, spin_in_thread, stop_spinning



class PlayerNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("player", **kwargs)
        p = self.declare_parameters("", [
            ("source", "synthetic"), ("mode", "rate"), ("rate", 1.0), ("loop", False), ("start", 0),
            ("max_frames", -1), ("lockstep_timeout_s", 5.0), ("wait_timeout_s", 60.0),
            ("lockstep_peers", 1), ("points_topic_in", ""), ("image_topic_in", ""),
            ("camera_info_topic_in", ""), ("odom_topic_in", ""), ("world_frame", ""), ("rectify", ""),
            ("wait_for_subscribers", False), ("synthetic_frames", 30),
            ("synthetic_seed", 7), ("qos_depth", 5), ("ready_topics", [""]), ("lockstep_window", 1),
            ("settle_s", 5.0),
        ])
        self.params = {param.name: param.value for param in p}
        if self.params["mode"] not in ("rate", "lockstep"):
            raise ValueError(f"mode must be 'rate' or 'lockstep', got {self.params['mode']!r}")
        qos = data_qos(self.params["qos_depth"])
        self.pub_points = self.create_publisher(PointCloud2, TOPICS["points"], qos)
        self.pub_image = self.create_publisher(Image, TOPICS["image"], qos)
        self.pub_info = self.create_publisher(CameraInfo, TOPICS["camera_info"], qos)
        self.pub_gt = self.create_publisher(MarkerArray, TOPICS["gt_boxes"], qos)
        self.pub_done = self.create_publisher(UInt32, TOPICS["player_done"], latched_qos())
        self.pub_extrinsic = self.create_publisher(TransformStamped, TOPICS["extrinsic"], latched_qos())
        self.sent_extrinsic: np.ndarray | None = None
        self.pub_frame = self.create_publisher(Header, TOPICS["player_frame"], control_qos())
        self.pub_unreadable = self.create_publisher(String, TOPICS["player_unreadable"], control_qos())
        self.acked: set[int] = set()
        self.ack_event = threading.Event()
        self.create_subscription(Header, TOPICS["ack"], self._on_ack, control_qos())
        self.pub_odom = None  # created once the source is known to have poses
        self.odom_frame = "odom"
        self.published = self.unreadable = 0
        self.sent_stamps: set[int] = set()
        self.restamped = 0

    def unique_stamp(self, frame: Frame) -> Frame:
        """``frame``, its stamp moved past any stamp an earlier frame of this pass was sent with."""
        stamp = frame.stamp_ns
        while stamp in self.sent_stamps:
            stamp += 1
        self.sent_stamps.add(stamp)
        if stamp == frame.stamp_ns:
            return frame
        self.restamped += 1
        if self.restamped == 1:
            self.get_logger().warn(f"frame {frame.index} has the stamp {frame.stamp_ns} of an earlier frame: sent "
                                   f"at {stamp} (every repeat is moved the same way; counted at the end)")
        return dataclasses.replace(frame, stamp_ns=stamp)

    def _on_ack(self, msg: Header) -> None:
        self.acked.add(stamp_to_ns(msg.stamp))
        self.ack_event.set()
        self.ack_event.set()

    def open_source(self):
        source = self.params["source"]
        options: dict = {}
        if source == "synthetic":
            options = {"frames": self.params["synthetic_frames"], "seed": self.params["synthetic_seed"]}
        else:
            options = bag_options_of_player(self.params)
        return open_dataset(source, **options)

    def _send_extrinsic(self, frame: Frame, stamp: int) -> None:
        """The LiDAR -> camera transform, latched, whenever it changes (no tf in a pip install)."""
        T = frame.calib.T_cam_from_lidar
        if self.sent_extrinsic is None or not np.allclose(T, self.sent_extrinsic):
            self.pub_extrinsic.publish(transform_stamped_msg(T, stamp, frame.camera_frame, frame.lidar_frame))
            self.sent_extrinsic = T

    def publish_frame(self, frame: Frame, count: bool = True) -> None:
        stamp = frame.stamp_ns
        if frame.error:
            if count:
                self.get_logger().error(f"frame {frame.index} is unreadable, playing on: {frame.error}")
            self.pub_unreadable.publish(String(data=json.dumps(
                {"index": frame.index, "stamp_ns": stamp, "error": frame.error})))
            self.unreadable += int(count)
            return
        self.pub_frame.publish(Header(stamp=Time(**stamp_fields(stamp)), frame_id=str(frame.index)))
        pose = frame.extra.get("T_world_from_lidar")
        if self.pub_odom is not None and pose is not None:
            self.pub_odom.publish(odometry_msg(pose, stamp, self.odom_frame, frame.lidar_frame))
        elif self.pub_odom is not None:
            self.get_logger().warn(f"frame {frame.index}: no pose of the LiDAR; the tracker goes without")
        if frame.gt:
            self.pub_gt.publish(boxes_to_marker_array(frame.gt, stamp, frame.lidar_frame))
        if frame.image is not None:
            if frame.calib is not None:
                self._send_extrinsic(frame, stamp)
                height, width = frame.image.shape[:2]
                model = CameraModel(width, height, frame.calib.K, frame.calib.P, np.zeros(5))
                self.pub_info.publish(camera_info_msg(model, stamp, frame.camera_frame))
            self.pub_image.publish(image_msg(frame.image, "rgb8", stamp, frame.camera_frame))
        self.pub_points.publish(cloud_msg(frame.points, stamp, frame.lidar_frame))
        self.published += int(count)

    def wait_for_peers(self, ackers: int) -> str | None:
        """Wait up to ``wait_timeout_s`` for the graph; None once it is up, else what is missing."""
        deadline = time.monotonic() + self.params["wait_timeout_s"]
        while True:
            missing = self._graph_missing(ackers)
            if missing is None or time.monotonic() >= deadline or not rclpy.ok(context=self.context):
                return missing
            time.sleep(0.05)

    def _graph_missing(self, ackers: int) -> str | None:
        """What the graph lacks before frame 0 may go, or None. Every ``ready_topics`` entry must
        hold: "topic:node" (that node subscribes to the topic) or "topic:count" (that many
        subscribers), and on a topic this player publishes, its publisher must have matched as
        many (a subscriber of incompatible QoS is in the graph but gets nothing). Then frame 0
        reaches every stage: volatile topics do not replay, and a pose that reached no tracker
        is lost for good, as the frame's ack still comes. Naming the nodes keeps a viewer that
        subscribes early from counting as a stage."""
        if self.count_publishers(TOPICS["ack"]) < ackers:
            return f"{ackers} acker(s) on {TOPICS['ack']}"
        if self.pub_points.get_subscription_count() < 1:
            return f"a subscriber on {TOPICS['points']}"
        wanted: dict[str, int] = {}
        for entry in filter(None, self.params["ready_topics"]):
            topic, _, who = entry.rpartition(":")
            if who.isdigit():
                if self.count_subscribers(topic) < int(who):
                    return f"{who} subscriber(s) on {topic}"
                wanted[topic] = max(wanted.get(topic, 0), int(who))
            elif who not in {info.node_name for info in self.get_subscriptions_info_by_topic(topic)}:
                return f"{who} to subscribe to {topic}"
            else:
                wanted[topic] = wanted.get(topic, 0) + 1
        ours = {publisher.topic_name: publisher for publisher in self.publishers}
        for topic, count in wanted.items():
            if topic in ours and ours[topic].get_subscription_count() < count:
                return (f"{count} subscriber(s) of {topic} matched to this player "
                        f"({ours[topic].get_subscription_count()} so far: is a QoS incompatible?)")
        return None

    def wait_for_ack(self, frame: Frame) -> bool:
        """Wait for ``frame``'s ack; after ``lockstep_timeout_s`` send the frame again (a
        stage that matched its publisher late lost it; every stage treats a repeated stamp
        as the same frame) until ``wait_timeout_s``."""
        stamp_ns = frame.stamp_ns
        deadline = time.monotonic() + self.params["wait_timeout_s"]
        resend_at = time.monotonic() + self.params["lockstep_timeout_s"]
        while stamp_ns not in self.acked:
            if not rclpy.ok(context=self.context) or time.monotonic() > deadline:
                return False
            self.ack_event.wait(0.1)
            self.ack_event.clear()
            if time.monotonic() >= resend_at and stamp_ns not in self.acked:
                self.get_logger().warn(f"no ack for frame {frame.index} after "
                                       f"{self.params['lockstep_timeout_s']:.0f} s: sending it again")
                self.publish_frame(frame, count=False)
                resend_at = time.monotonic() + self.params["lockstep_timeout_s"]
        self.acked.discard(stamp_ns)
        return True

    def play(self) -> int:
        """Publish every frame; returns the process exit code."""
        try:
            dataset = self.open_source()
        except (DatasetError, FileNotFoundError, ValueError) as error:
            self.get_logger().error(f"cannot open source: {error}")
            return 2
        lockstep = self.params["mode"] == "lockstep"
        if getattr(dataset, "has_poses", False):
            self.pub_odom = self.create_publisher(Odometry, TOPICS["odom"], control_qos())
            self.odom_frame = getattr(dataset, "world_frame", "") or self.odom_frame
        self.get_logger().info(f"playing {dataset.name} ({len(dataset)} frames, mode {self.params['mode']})")
        if lockstep or self.params["wait_for_subscribers"]:
            missing = self.wait_for_peers(self.params["lockstep_peers"] if lockstep else 0)
            if missing is not None:
                self.get_logger().error(f"the graph is not up within {self.params['wait_timeout_s']} s: "
                                        f"still waiting for {missing}")
                return 3
            time.sleep(1.0)  # matched is not yet connected on every topic: let discovery settle
        while True:
            code = self._play_once(dataset, lockstep)
            if code or not self.params["loop"] or lockstep:
                break
        if not lockstep:
            self._await_last_frames()
        self.pub_done.publish(UInt32(data=self.published))
        self.get_logger().info(f"done: {self.published} frames published" +
                               (f", {self.unreadable} unreadable" if self.unreadable else "") +
                               (f", {self.restamped} moved off a repeated stamp" if self.restamped else ""))
        self.drain()
        return code

    def _await_last_frames(self) -> None:
        """Rate mode, with a recorder that acknowledges what it records: the graph finishes the
        frames still in it before the run ends, until each sent frame is acknowledged or none
        has been for ``settle_s`` (a graph slower than the rate skips frames)."""
        settle_s = self.params["settle_s"]
        if settle_s <= 0 or not self.count_publishers(TOPICS["ack"]):
            return
        acked, changed = len(self.acked), time.monotonic()
        while rclpy.ok(context=self.context) and not self.sent_stamps <= self.acked:
            self.ack_event.wait(0.1)
            self.ack_event.clear()
            if len(self.acked) != acked:
                acked, changed = len(self.acked), time.monotonic()
            elif time.monotonic() - changed > settle_s:
                break
        skipped = len(self.sent_stamps - self.acked)
        if skipped:
            self.get_logger().warn(f"{skipped} of the last pass's {len(self.sent_stamps)} frames were not recorded: "
                                   f"the graph skipped them, slower than rate {self.params['rate']:g} "
                                   "(latte-ros prelabel, in lockstep, labels every frame)")

    def drain(self, timeout_s: float = 5.0) -> None:
        """Wait until subscribers acknowledged every reliable message, so exiting loses none."""
        from rclpy.duration import Duration

        for publisher in (self.pub_gt, self.pub_info, self.pub_image, self.pub_points, self.pub_unreadable,
                          self.pub_odom, self.pub_done):
            if publisher is not None and publisher.get_subscription_count() \
                    and not publisher.wait_for_all_acked(Duration(seconds=timeout_s)):
                self.get_logger().warn(f"{publisher.topic_name}: not every message was acknowledged")
        time.sleep(0.1)

    def _play_once(self, dataset, lockstep: bool) -> int:
        start, limit = self.params["start"], self.params["max_frames"]
        wall_start = stamp_start = None
        sent = 0
        in_flight: deque = deque()  # lockstep: frames sent, not yet acknowledged
        self.sent_stamps = set()  # a loop replays the same stamps on purpose
        try:
            indexed = hasattr(dataset, "__getitem__") and hasattr(dataset, "__len__")
            frames = (dataset[k] for k in range(start, len(dataset))) if indexed and start > 0 else iter(dataset)
            for frame in frames:
                if frame.index < start:
                    continue
                if 0 <= limit <= sent or not rclpy.ok(context=self.context):
                    break
                if not lockstep:
                    if wall_start is None:
                        wall_start, stamp_start = time.monotonic(), frame.stamp_ns
                    due = wall_start + (frame.stamp_ns - stamp_start) * 1e-9 / max(self.params["rate"], 1e-6)
                    time.sleep(max(0.0, due - time.monotonic()))
                frame = self.unique_stamp(frame)
                self.publish_frame(frame)
                sent += 1
                if lockstep:
                    in_flight.append(frame)
                    # the first frame goes alone: a stage that matched late lost it, and its resend
                    # must not arrive behind later frames
                    window = max(1, self.params["lockstep_window"]) if sent > 1 else 1
                    if len(in_flight) >= window and not self._settle(in_flight, window - 1):
                        return 4
        except DatasetError as error:
            self.get_logger().error(str(error))
            return 2
        return 0 if not lockstep or self._settle(in_flight, 0) else 4

    def _settle(self, in_flight: deque, keep: int) -> bool:
        """Wait for acks, oldest first, until at most ``keep`` frames are unacknowledged."""
        while len(in_flight) > keep:
            frame = in_flight.popleft()
            if not self.wait_for_ack(frame):
                self.get_logger().error(f"lockstep: frame {frame.index} was never acknowledged")
                return False
        return True


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=sys.argv if args is None else args)
    node = PlayerNode()
    executor, thread = spin_in_thread(node)
    try:
        code = node.play()
    except KeyboardInterrupt:
        code = 130
    finally:
        stop_spinning(executor, thread, node)
    return code


if __name__ == "__main__":
    sys.exit(main())
