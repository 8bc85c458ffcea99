"""click_to_box: the ClickToBox service and RViz's /clicked_point -> a fitted box.

Keeps the last ``history_size`` non-ground (and ground) clouds by stamp, so a click on an
earlier frame is answered against that frame (a click on ``/clicked_point`` whose stamp
matches no cloud, as RViz's, stamped with the wall clock's time of the click, against the
cloud that came last before it). The box is fitted as the class the annotator
chose: the request's ``label``, else the ``label`` parameter (settable while running, for
RViz's clicks, which carry none), else the class the points' shape suggests. Parameters:
``label``, ``history_size``,
``stamp_tolerance_s`` (a click's stamp matches a cloud within this), ``prepare_views`` (sort
a frame's lines of sight as soon as its clouds arrive, while the annotator looks at it, not at
its first click; false: at the first click, for a live stream no one clicks on), the cluster, box-fit and
line-of-sight parameters under ``cluster.*``, ``boxfit.*`` and ``sight.*`` (``sight.sensor_xyz``:
the LiDAR's position in the cloud's frame).
"""

from __future__ import annotations

import sys
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import PointStamped
from latte_interfaces.srv import ClickToBox
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from latte_ros.boxfit import TYPICAL_SIZE, BoxFitConfig
from latte_ros.cluster import ClickError, ClusterConfig
from latte_ros.labels import LabelRecord
from latte_ros.msgs_util.convert import cloud_msg
from latte_ros.msgs_util.factory import RCLPY, header, stamp_to_ns
from latte_ros.msgs_util.markers import box_marker, boxes_to_marker_array
from latte_ros.msgs_util.pointcloud2 import make_xyz_points
from latte_ros.nodes.common import TOPICS, control_qos, data_qos, decode_points, remember, run_node
from latte_ros.nodes.params import declare_config
from latte_ros.occlusion import ScanView, SightConfig
from latte_ros.oneclick import OneClickConfig, annotate_click


@dataclass
class ClickAnswer:
    """What a click gets: the record is set only on success; stamp/frame are the cloud's."""

    message: str
    stamp_ns: int
    frame_id: str
    record: LabelRecord | None = None
    cluster_xyz: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


def chosen_class(label: str) -> str | None:
    """The annotation class an annotator's label names (any case), or None."""
    return next((cls for cls in TYPICAL_SIZE if cls.lower() == label.lower()), None) if label else None


class ClickToBoxNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("click_to_box", **kwargs)
        self.declare_parameter("label", "")  # read at every click: `ros2 param set` changes it
        self.history_size = self.declare_parameter("history_size", 20).value
        self.tolerance_ns = int(self.declare_parameter("stamp_tolerance_s", 0.05).value * 1e9)
        self.prepare_views = self.declare_parameter("prepare_views", True).value
        self.config = OneClickConfig(cluster=declare_config(self, ClusterConfig, "cluster"),
                                     boxfit=declare_config(self, BoxFitConfig, "boxfit"),
                                     sight=declare_config(self, SightConfig, "sight"))
        # by stamp: frame id, points and their lines of sight (with its ground cloud: the road
        # behind an object shows where rays passed it), made when both clouds are in or at the
        # frame's first click
        self.nonground: OrderedDict[int, tuple[str, np.ndarray, ScanView | None]] = OrderedDict()
        self.ground: OrderedDict[int, np.ndarray] = OrderedDict()
        self.arrived: OrderedDict[int, int] = OrderedDict()  # stamp -> the wall clock's ns when it came
        self.next_id = 0
        self.pub_boxes = self.create_publisher(MarkerArray, TOPICS["click_boxes"], control_qos())
        self.create_subscription(PointCloud2, TOPICS["nonground"], self.on_nonground, data_qos())
        self.create_subscription(PointCloud2, TOPICS["ground"], self.on_ground, data_qos())
        self.create_subscription(PointStamped, TOPICS["clicked_point"], self.on_clicked_point, control_qos())
        self.create_service(ClickToBox, "/latte/click_to_box", self.on_service)

    def _decode(self, msg: PointCloud2, what: str) -> np.ndarray | None:
        decoded = decode_points(self, msg, f"{what} cloud")
        return None if decoded is None else decoded[1]

    def on_nonground(self, msg: PointCloud2) -> None:
        xyz = self._decode(msg, "non-ground")
        if xyz is not None:
            stamp = stamp_to_ns(msg.header.stamp)
            remember(self.nonground, stamp, (msg.header.frame_id, xyz, None), self.history_size)
            remember(self.arrived, stamp, time.time_ns(), self.history_size)
            self._prepare(stamp)

    def on_ground(self, msg: PointCloud2) -> None:
        xyz = self._decode(msg, "ground")
        if xyz is not None:
            stamp = stamp_to_ns(msg.header.stamp)
            remember(self.ground, stamp, xyz, self.history_size)
            frame_id, nonground, view = self.nonground.get(stamp, ("", None, None))
            if view is not None and not len(view.ground_xyz):  # made before its ground came
                self.nonground[stamp] = (frame_id, nonground, None)
            self._prepare(stamp)

    def _prepare(self, stamp: int) -> None:
        """Sort the frame's lines of sight once both of its clouds are in (its ground, when a
        node publishes ground clouds), so its first click does not wait for it."""
        if not self.prepare_views or stamp not in self.nonground:
            return
        if stamp not in self.ground and self.count_publishers(TOPICS["ground"]):
            return
        self._view(stamp).prepare()

    def _view(self, stamp: int) -> ScanView:
        frame_id, nonground, view = self.nonground[stamp]
        if view is None:
            view = ScanView(nonground, self.config.sight, self.ground.get(stamp))
            self.nonground[stamp] = (frame_id, nonground, view)
        return view

    def _frame_for(self, stamp: int) -> int | None:
        if not self.nonground:
            return None
        if stamp == 0:
            return next(reversed(self.nonground))  # an unstamped click means "the latest frame"
        best = min(self.nonground, key=lambda s: abs(s - stamp))
        return best if abs(best - stamp) <= self.tolerance_ns else None

    def answer(self, point: PointStamped, label: str = "") -> ClickAnswer:
        click = np.array([point.point.x, point.point.y, point.point.z])
        stamp = stamp_to_ns(point.header.stamp)
        chosen = label.strip() or str(self.get_parameter("label").value).strip()
        cls = chosen_class(chosen)
        if chosen and cls is None:
            return ClickAnswer(f"unknown label {chosen!r}: one of {', '.join(TYPICAL_SIZE)}, or empty to guess",
                               stamp, point.header.frame_id)
        key = self._frame_for(stamp)
        if key is None:
            known = f"{len(self.nonground)} frames held" if self.nonground else "no cloud received yet"
            return ClickAnswer(f"no cloud with stamp {stamp} (within {self.tolerance_ns / 1e9} s; {known})",
                               stamp, point.header.frame_id)
        view = self._view(key)
        frame_id, nonground, _ = self.nonground[key]
        if point.header.frame_id and frame_id and point.header.frame_id.lstrip("/") != frame_id.lstrip("/"):
            return ClickAnswer(f"click is in frame {point.header.frame_id!r}, the cloud in {frame_id!r}", key, frame_id)
        try:
            result = annotate_click(nonground, click, self.ground.get(key), self.config, cls=cls, view=view)
        except (ClickError, ValueError) as error:
            return ClickAnswer(str(error), key, frame_id)
        self.next_id += 1
        record = LabelRecord(frame=-1, cls=result.cls, box=result.box, track_id=self.next_id, score=1.0,
                             source="click", stamp_ns=key, extra={"num_points": len(result.cluster_xyz)})
        box = result.box
        message = (f"{result.cls} {box.size[0]:.2f} x {box.size[1]:.2f} x {box.size[2]:.2f} m at "
                   f"({box.center[0]:.2f}, {box.center[1]:.2f}) yaw {np.rad2deg(box.yaw):.1f} deg, "
                   f"{len(result.cluster_xyz)} points")
        return ClickAnswer(message, key, frame_id, record, result.cluster_xyz)

    def _publish(self, answer: ClickAnswer) -> bool:
        """Publish a successful answer's box; log and report False otherwise."""
        if answer.record is None:
            self.get_logger().warn(f"click not answered: {answer.message}")
            return False
        self.get_logger().info(answer.message)
        self.pub_boxes.publish(boxes_to_marker_array([answer.record], answer.stamp_ns, answer.frame_id))
        return True

    def on_service(self, request, response):
        answer = self.answer(request.point, request.label)
        response.success, response.message = self._publish(answer), answer.message
        if answer.record is not None:
            response.box = box_marker(answer.record, answer.stamp_ns, answer.frame_id)
            response.cluster = cloud_msg(make_xyz_points(answer.cluster_xyz.astype(np.float32)), answer.stamp_ns,
                                         answer.frame_id)
        return response

    def on_clicked_point(self, msg: PointStamped) -> None:
        """RViz's *Publish Point* stamps a click with the wall clock's time of the click
        (``rclcpp::Clock().now()``), not with the stamp of the cloud clicked on. A stamp that
        matches no cloud is taken for that: the click is answered against the cloud that came
        last before it, the one on screen."""
        stamp = stamp_to_ns(msg.header.stamp)
        if stamp and self._frame_for(stamp) is None:
            shown = [key for key, wall_ns in self.arrived.items() if wall_ns <= stamp and key in self.nonground]
            if shown:
                msg = PointStamped(header=header(RCLPY, shown[-1], msg.header.frame_id), point=msg.point)
        self._publish(self.answer(msg))


def main(args: list[str] | None = None) -> int:
    return run_node(ClickToBoxNode, args)


if __name__ == "__main__":
    sys.exit(main())
