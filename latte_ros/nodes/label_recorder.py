"""label_recorder: every box topic -> label files and an output mcap bag; acks each frame.

Labels come from ``label_topic`` (default the tracker's boxes): per frame JSON lines, KITTI
object and KITTI tracking files under ``out_dir`` (see ``latte_ros.recording``), written
atomically. The output bag (``out_dir``/bags/prelabel_NNN, mcap) holds ``bag_topics``: input
and labelled clouds, every box topic and the overlay, as RViz-style viewers open them. A frame
is acknowledged on ``/latte/ack`` (lockstep) once every topic of ``ack_requires`` has
arrived for its stamp and its labels are on disk. The frame index of a stamp comes from the
player's ``/latte/player/frame``. A frame the player could not read (``/latte/player/unreadable``,
JSON ``{"index", "stamp_ns", "error"}``) is recorded as unreadable in progress.json and acknowledged.
"""

from __future__ import annotations

import json
import sys
from collections import OrderedDict
from dataclasses import replace

from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Image, PointCloud2
from std_msgs.msg import Header, String, UInt32
from visualization_msgs.msg import MarkerArray

from latte_ros.msgs_util.factory import stamp_fields, stamp_to_ns
from latte_ros.msgs_util.markers import marker_array_to_boxes
from latte_ros.nodes.camera_input import CameraInput
from latte_ros.nodes.common import TOPICS, control_qos, data_qos, latched_qos, remember, run_node
from latte_ros.recording import DEFAULT_OUT_DIR, LabelStore

MSG_TYPES = {"sensor_msgs/msg/PointCloud2": PointCloud2, "sensor_msgs/msg/Image": Image,
             "visualization_msgs/msg/MarkerArray": MarkerArray}
DEFAULT_BAG_TOPICS = [f"{TOPICS[k]}:{t}" for k, t in (
    ("points", "sensor_msgs/msg/PointCloud2"), ("labeled", "sensor_msgs/msg/PointCloud2"),
    ("proposals", "visualization_msgs/msg/MarkerArray"), ("tracker_boxes", "visualization_msgs/msg/MarkerArray"),
    ("click_boxes", "visualization_msgs/msg/MarkerArray"), ("gt_boxes", "visualization_msgs/msg/MarkerArray"),
    ("overlay", "sensor_msgs/msg/Image"))]


class BagOut:
    """An mcap bag written as messages arrive (rosbags; CDR from rclpy's serializer)."""

    def __init__(self, path) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections: dict[str, object] = {}
        self.count = 0

    def write(self, topic: str, msgtype: str, msg, stamp_ns: int) -> None:
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.typestore)
        self.writer.write(self.connections[topic], stamp_ns, serialize_message(msg))
        self.count += 1

    def close(self) -> None:
        self.writer.close()


class LabelRecorderNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("label_recorder", **kwargs)
        self._closed = False
        declare = self.declare_parameter
        out_dir = declare("out_dir", DEFAULT_OUT_DIR).value
        self.label_topic = declare("label_topic", TOPICS["tracker_boxes"]).value
        self.ack_requires = set(declare("ack_requires", [self.label_topic]).value)
        bag_topics = list(declare("bag_topics", DEFAULT_BAG_TOPICS).value)
        # a coasting track's box has no points of this frame behind it: not a label by default
        self.include_predicted = declare("include_predicted", False).value
        self.store = LabelStore(out_dir)
        self.store.source = declare("source", "").value or self.store.source
        self.bag = BagOut(self.store.bag_path()) if declare("write_bag", True).value else None
        self.frame_of: OrderedDict[int, int] = OrderedDict()
        self.seen: OrderedDict[int, set[str]] = OrderedDict()
        self.labels: dict[int, list] = {}
        self.camera = CameraInput(self)
        self.pub_ack = self.create_publisher(Header, TOPICS["ack"], control_qos())
        self.create_subscription(Header, TOPICS["player_frame"], self.on_frame, control_qos())
        self.create_subscription(String, TOPICS["player_unreadable"], self.on_unreadable, control_qos())
        # the player is done once every frame is acknowledged: the run's files are complete
        # before the graph is stopped, whatever happens to this process then
        self.create_subscription(UInt32, TOPICS["player_done"], self.on_player_done, latched_qos())
        subscribed = set()
        for entry in bag_topics + [f"{self.label_topic}:visualization_msgs/msg/MarkerArray"]:
            topic, _, msgtype = entry.rpartition(":")
            if topic in subscribed:
                continue
            if msgtype not in MSG_TYPES:
                raise ValueError(f"bag_topics entry {entry!r}: type must be one of {', '.join(MSG_TYPES)}")
            subscribed.add(topic)
            qos = data_qos() if msgtype != "visualization_msgs/msg/MarkerArray" else control_qos()
            self.create_subscription(MSG_TYPES[msgtype], topic, self._callback(topic, msgtype), qos)
        self.get_logger().info(f"recording to {out_dir} ({len(self.store.done)} frames already done)")

    def on_player_done(self, msg: UInt32) -> None:
        self.store.write_tracking()
        self.get_logger().info(f"player done after {msg.data} frames: KITTI tracking labels written")

    def on_frame(self, msg: Header) -> None:
        stamp = stamp_to_ns(msg.stamp)
        remember(self.frame_of, stamp, int(msg.frame_id), 1000)
        self._maybe_complete(stamp)

    def on_unreadable(self, msg: String) -> None:
        try:
            notice = json.loads(msg.data)
            frame, stamp, reason = int(notice["index"]), int(notice["stamp_ns"]), str(notice["error"])
        except (ValueError, KeyError, TypeError) as error:
            self.get_logger().error(f"{TOPICS['player_unreadable']}: not a notice ({error}): {msg.data[:200]}")
            return
        if not self.store.accounted(frame):
            self.store.write_unreadable(frame, reason)
            self.get_logger().warn(f"frame {frame} recorded as unreadable: {reason}")
        self.pub_ack.publish(Header(stamp=_stamp(stamp), frame_id=str(frame)))

    def _callback(self, topic: str, msgtype: str):
        def on_message(msg) -> None:
            stamp = stamp_to_ns(msg.markers[0].header.stamp if msgtype.endswith("MarkerArray") and msg.markers
                                else getattr(msg, "header", Header()).stamp)
            revised = False
            if topic == self.label_topic:
                errors: list[str] = []
                self.labels[stamp] = marker_array_to_boxes(msg, errors)
                for error in errors:
                    self.get_logger().warn(f"{topic}: skipping {error}")
                revised = self._revises(stamp, self.labels[stamp])
            # a frame done already comes again when the player sends it again (its ack was
            # late): the bag has it; but a revision (a click on a frame tracked already) goes in
            if self.bag is not None and (revised or self._frame(stamp, quiet=True) not in self.store.done):
                self.bag.write(topic, msgtype, msg, stamp)
            self.seen.setdefault(stamp, set()).add(topic)
            self._maybe_complete(stamp)
        return on_message

    def _revises(self, stamp: int, records: list) -> bool:
        """Whether these labels differ from the ones written for the frame of ``stamp``."""
        frame = self._frame(stamp, quiet=True)
        if frame not in self.store.done or self.store.done[frame] != stamp:
            return False
        kept = [replace(r, frame=frame) for r in self._labels(records)]
        if kept == self.store.frame_records(frame):
            return False
        self.get_logger().info(f"frame {frame}: labels revised ({len(kept)} boxes), written again")
        return True

    def _labels(self, records: list) -> list:
        return [r for r in records if r.box is not None and (self.include_predicted or r.source != "predicted")]

    def _frame(self, stamp: int, quiet: bool = False) -> int | None:
        frame = self.frame_of.get(stamp)
        if frame is None and not quiet:
            self.get_logger().warn(f"no frame index for stamp {stamp} (is the player publishing "
                                   f"{TOPICS['player_frame']}?): numbering after the last frame")
        return frame

    def _maybe_complete(self, stamp: int) -> None:
        if not self.ack_requires <= self.seen.get(stamp, set()) or stamp not in self.labels:
            return
        frame = self._frame(stamp, quiet=True)
        if frame is None:
            if self.count_publishers(TOPICS["player_frame"]):
                return  # its index is on the way
            frame = self._frame(stamp) or self.store.next_frame
        records = self._labels(self.labels.pop(stamp))
        # KITTI files need the camera: the frame's own (an object split's frames have each theirs)
        self.store.write_frame(frame, stamp, records, self.camera.calibration(stamp_ns=stamp))
        self.seen.pop(stamp, None)
        self.pub_ack.publish(Header(stamp=_stamp(stamp), frame_id=str(frame)))

    def close(self) -> None:
        """Write what is left and close the bag (once: ``run_node`` calls it before the
        middleware's teardown, ``destroy_node`` for whoever else destroys the node)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.store.write_tracking()
        finally:  # whatever fails, the bag gets its index and metadata
            if self.bag is not None:
                self.bag.close()
        summary = self.store.summary()
        # printed, not logged: at shutdown the context that carries log messages is gone
        print(f"label_recorder: {summary['frames']} frames, {summary['boxes']} boxes, {summary['tracks']} tracks "
              f"in {self.store.root}", flush=True)

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def _stamp(stamp_ns: int):
    from builtin_interfaces.msg import Time

    return Time(**stamp_fields(stamp_ns))


def main(args: list[str] | None = None) -> int:
    return run_node(LabelRecorderNode, args)


if __name__ == "__main__":
    sys.exit(main())
