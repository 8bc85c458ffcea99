"""box_tracker: accepted, clicked and proposed boxes -> tracks with stable ids.

In: MarkerArray measurement topics (``measurement_topics``; the boxes' own ``source`` is
kept, except on ``correction_topics``, whose boxes are a person's corrections and may name
the track they fix by marker id), the non-ground cloud (with ``refit``: each frame's
predictions are re-fitted on it, so tracks move with their points even before anyone
clicks), and optionally nav_msgs/Odometry (``odom_topic``: tracking then runs in the odometry
frame, its pose taken as the sensor's, interpolated to each frame's stamp; with ``step_topic``
a frame waits up to ``pose_wait_s`` for the pose at or after its stamp; with ``refit``, for its
cloud, and at start-up, before discovery has matched the cloud's publisher, for the node's
first ``pose_wait_s``). With
``scan_odometry`` (a source without poses) the poses come from the non-ground clouds
themselves instead (``odometry.ScanOdometry``, parameters ``odometry.*``), and what comes on
``odom_topic`` is ignored.
Out: ``/latte/tracker/boxes`` (this frame's boxes, marker id = track id) and
``/latte/tracker/predictions`` (the next frame's, stamped with it). With ``step_topic``
(pre-labelling, and live.yaml: the proposals topic) a frame is stepped once, when that topic's
message for it arrives, with its boxes plus the re-fits of tracks they do not cover; a click or
correction on a frame not yet stepped waits for that step and joins it (for ``pose_wait_s`` at
most); otherwise every message steps. A click or correction on a frame stepped already (one of
the last ``replay_depth`` steps) joins that frame's step, which is redone with the steps after
it (``latte_ros.tracking_replay``): their boxes are published again, and the label recorder
writes those frames again. Tracker parameters: TrackerConfig's fields (``max_coast_s``, ``gate_m.Car``,
``noise.Car.jerk_std``, ``measurement_std_m.proposal``, ...), and ``sight.sensor_xyz``: where
the LiDAR is in the cloud's frame, for the re-fits' lines of sight and the corner a resized
box keeps.
"""

from __future__ import annotations

import sys
import time
from collections import OrderedDict
from dataclasses import replace

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from latte_ros.datasets.transforms import pose_at, pose_matrix
from latte_ros.msgs_util.factory import stamp_to_ns
from latte_ros.msgs_util.markers import boxes_to_marker_array, marker_array_to_boxes
from latte_ros.nodes.common import TOPICS, control_qos, data_qos, decode_points, remember, run_node
from latte_ros.nodes.params import declare_config
from latte_ros.occlusion import SightConfig
from latte_ros.odometry import ScanOdometry, ScanOdometryConfig
from latte_ros.tracking import BoxTracker, TrackerConfig, TrackerStep
from latte_ros.tracking_refit import RefitConfig
from latte_ros.tracking_replay import LateError, ReplayTracker, StepInputs


class BoxTrackerNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("box_tracker", **kwargs)
        topics = self.declare_parameter(
            "measurement_topics", [TOPICS["click_boxes"], TOPICS["proposals"], TOPICS["corrections"]]).value
        corrections = set(self.declare_parameter("correction_topics", [TOPICS["corrections"]]).value)
        self.refit_enabled = self.declare_parameter("refit", True).value
        self.step_topic = self.declare_parameter("step_topic", "").value
        self.clouds: OrderedDict[int, np.ndarray] = OrderedDict()
        self.pending: dict[int, tuple[list, str]] = {}
        # with step_topic: clicks and corrections awaiting their frame's step (since when, boxes)
        self.held: dict[int, tuple[float, list]] = {}
        self.stepped: OrderedDict[int, TrackerStep] = OrderedDict()
        self.odom_topic = self.declare_parameter("odom_topic", "").value
        self.pose_tolerance_ns = int(self.declare_parameter("pose_tolerance_s", 0.05).value * 1e9)
        self.pose_wait_s = self.declare_parameter("pose_wait_s", 2.0).value
        self.pending_since: dict[int, float] = {}
        self.first_frame_s: float | None = None  # when the first frame came (discovery may lag it)
        self.odometry = None
        if self._scan_odometry_wanted():
            self.odometry = ScanOdometry(declare_config(self, ScanOdometryConfig, "odometry"))
            self.get_logger().info("scan_odometry: the LiDAR's poses come from its non-ground clouds"
                                   + (f", not {self.odom_topic}" if self.odom_topic else ""))
        sight = declare_config(self, SightConfig, "sight")  # sight.sensor_xyz: the LiDAR in the cloud's frame
        self.tracker = BoxTracker(declare_config(self, TrackerConfig), sight.sensor_xyz)
        self.tracker.next_id = max(1, self.declare_parameter("first_track_id", 1).value)  # resumed runs go on
        defaults = RefitConfig()
        self.refit_config = replace(defaults, oneclick=replace(defaults.oneclick, sight=sight))
        self.near_m = self.declare_parameter("refit_skip_near_m", 2.0).value
        # a click or correction on a frame already tracked joins that frame's step, and the
        # steps since are redone: as many as click_to_box's history_size keeps frames
        self.replay = ReplayTracker(self.tracker, self.declare_parameter("replay_depth", 20).value, self.near_m,
                                    self.refit_config)
        self.frame_id = ""
        self.poses: OrderedDict[int, np.ndarray] = OrderedDict()
        self.pub_boxes = self.create_publisher(MarkerArray, TOPICS["tracker_boxes"], control_qos())
        self.pub_predictions = self.create_publisher(MarkerArray, TOPICS["tracker_predictions"], control_qos())
        for topic in topics:
            self.create_subscription(MarkerArray, topic, self._measurement_callback(topic, topic in corrections),
                                     control_qos())
        self.create_subscription(PointCloud2, TOPICS["nonground"], self.on_nonground, data_qos())
        if self.odom_topic:
            self.create_subscription(Odometry, self.odom_topic, self.on_odometry, control_qos())
        if self.odom_topic or self.odometry is not None or self.refit_enabled or self.step_topic:
            self.create_timer(0.2, self._step_overdue)

    def _scan_odometry_wanted(self) -> bool:
        """``scan_odometry``: true, false, or auto (``latte-ros launch`` makes that true or false
        from the player's source; a node started otherwise has nothing to tell, so off)."""
        value = self.declare_parameter("scan_odometry", False, ParameterDescriptor(dynamic_typing=True)).value
        if isinstance(value, bool):
            return value
        choice = str(value).lower()
        if choice not in ("auto", "true", "false"):
            raise ValueError(f"scan_odometry must be true, false or auto, got {value!r}")
        if choice == "auto":
            self.get_logger().info("scan_odometry auto, not set by latte-ros launch from a player's source: off "
                                   + (f"(the poses come from {self.odom_topic})" if self.odom_topic else "(no poses)"))
        return choice == "true"

    def _measurement_callback(self, topic: str, is_correction: bool):
        def on_markers(msg: MarkerArray) -> None:
            errors: list[str] = []
            records = marker_array_to_boxes(msg, errors)
            for error in errors:
                self.get_logger().warn(f"{topic}: skipping {error}")
            if is_correction:
                records = [replace(r, source="correction") for r in records]
            is_step = topic == self.step_topic
            if not records and not is_step:
                return
            # an empty step-topic array still stands for its frame: its DELETEALL carries the stamp
            stamps = {r.stamp_ns for r in records} or {stamp_to_ns(m.header.stamp) for m in msg.markers[:1]}
            if len(stamps) > 1:
                self.get_logger().warn(f"{topic}: one MarkerArray with {len(stamps)} stamps; using each")
            for stamp in sorted(stamps):
                frame_id = next((r.box.frame_id for r in records if r.box.frame_id), self.frame_id)
                measured = [r for r in records if r.stamp_ns == stamp]
                if is_step:
                    self._step_frame(stamp, measured, frame_id)
                elif self.step_topic and (self.tracker.stamp_ns is None or stamp > self.tracker.stamp_ns):
                    # a click on a frame not yet stepped joins its step: stepped now, it would
                    # leave that frame's proposals, and those of the frames before, behind the
                    # tracker, and ignored
                    self.held.setdefault(stamp, (time.monotonic(), []))[1].extend(measured)
                elif self.replay.is_late(stamp, measured):
                    self._late(stamp, measured, frame_id)
                else:
                    self._step(stamp, measured, frame_id)
        return on_markers

    def _late(self, stamp: int, measured, frame_id: str) -> None:
        """A person's boxes for a frame already tracked: into its step, which is redone with
        the steps after it; the label recorder writes those frames again."""
        cloud = self.clouds.get(stamp) if self.refit_enabled else None
        try:
            redone = self.replay.late(stamp, measured, cloud, self._pose_at(stamp))
        except LateError as error:
            self.get_logger().warn(f"{len(measured)} boxes of a person ignored: {error}")
            return
        self.get_logger().info(f"{len(measured)} boxes of a person for the frame at {stamp}: "
                               f"{len(redone)} frames tracked again")
        for result in redone:
            self._publish_step(stamp=result.stamp_ns, frame_id=frame_id, result=result,
                               predictions=result is redone[-1])

    def _step_frame(self, stamp: int, measured, frame_id: str) -> None:
        """One step per frame (pre-labelling): its step-topic boxes plus the re-fits of the
        tracks they leave uncovered, once its cloud is here."""
        self.first_frame_s = self.first_frame_s or time.monotonic()
        if stamp in self.stepped:
            self._publish(self.stepped[stamp])  # the frame came again (a lockstep resend)
        elif self._awaits_cloud(stamp) or self._awaits_pose(stamp):
            self.pending[stamp] = (measured, frame_id)
            self.pending_since.setdefault(stamp, time.monotonic())
        else:
            self.pending_since.pop(stamp, None)
            for earlier in sorted(s for s in self.held if s < stamp):  # frames whose proposals never came
                self._step_held(earlier, frame_id)
            measured = measured + self.held.pop(stamp, (0.0, []))[1]
            cloud = self.clouds.get(stamp) if self.refit_enabled else None
            self._publish_step(stamp, frame_id, self.replay.step(StepInputs(stamp, measured, cloud,
                                                                            self._pose_at(stamp))))

    def _awaits_cloud(self, stamp: int) -> bool:
        """Its non-ground cloud is on the way: re-fit once it is here. While the cloud's
        publisher is not yet seen, frames wait too, for the graph's first ``pose_wait_s``: a
        frame may come before discovery has matched the cloud's publisher, and a re-fit
        without its cloud makes the graph's labels differ from the in-process run's."""
        if not self.refit_enabled or stamp in self.clouds:
            return False
        starting = self.first_frame_s is not None and time.monotonic() - self.first_frame_s <= self.pose_wait_s
        return self.count_publishers(TOPICS["nonground"]) > 0 or starting

    def _awaits_pose(self, stamp: int) -> bool:
        """Its pose is on the way: odometry is published but has not yet reached this stamp
        (not for longer than pose_wait_s) or, with scan odometry, its cloud is not yet here
        (while the cloud's publisher is not yet seen, a graph starting up, for pose_wait_s)."""
        overdue = time.monotonic() - self.pending_since.get(stamp, time.monotonic()) > self.pose_wait_s
        if self.odometry is not None:
            return stamp not in self.poses and (self.count_publishers(TOPICS["nonground"]) > 0 or not overdue)
        if not self.odom_topic or (self.poses and max(self.poses) >= stamp):
            return False
        return not overdue and self.count_publishers(self.odom_topic) > 0

    def _step_overdue(self) -> None:
        """Step the waiting frames that need wait no more, oldest first (the tracker goes forward),
        and the clicks whose frame's step has not come within ``pose_wait_s`` (no proposals come)."""
        for stamp in sorted(self.pending):
            if self._awaits_cloud(stamp) or self._awaits_pose(stamp):
                break
            self._step_frame(stamp, *self.pending.pop(stamp))
        for stamp in sorted(self.held):
            if stamp in self.pending or time.monotonic() - self.held[stamp][0] <= self.pose_wait_s:
                break
            self._step_held(stamp, self.frame_id)

    def _step_held(self, stamp: int, frame_id: str) -> None:
        """A frame stepped with the clicks held for it alone (its step-topic message never came)."""
        self._step(stamp, self.held.pop(stamp)[1], frame_id)

    def on_nonground(self, msg: PointCloud2) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        if not self.refit_enabled and self.odometry is None:
            return
        decoded = decode_points(self, msg, "non-ground cloud")
        if decoded is None:
            return
        if self.odometry is not None and stamp not in self.poses:
            self._register(stamp, decoded[1])
        if self.refit_enabled:
            remember(self.clouds, stamp, decoded[1], 10)
        self.frame_id = msg.header.frame_id or self.frame_id
        if stamp in self.pending:
            self._step_frame(stamp, *self.pending.pop(stamp))
        elif not self.step_topic and self.refit_enabled:  # else stepped when its step_topic message comes
            self._step_frame(stamp, [], msg.header.frame_id)

    def _register(self, stamp: int, nonground_xyz: np.ndarray) -> None:
        failures = self.odometry.failures
        remember(self.poses, stamp, self.odometry.register(nonground_xyz, stamp), 200)
        if self.odometry.failures > failures:  # (a planar scanner's every cloud: once in 5 s)
            self.get_logger().warning(f"scan odometry: the cloud at {stamp} is not registered "
                                      f"({self.odometry.last_failure}); its pose is the last motion's prediction "
                                      f"({self.odometry.failures} clouds so far)", throttle_duration_sec=5.0)

    def on_odometry(self, msg: Odometry) -> None:
        if self.odometry is not None:
            return
        remember(self.poses, stamp_to_ns(msg.header.stamp), pose_matrix(msg.pose.pose), 200)
        self._step_overdue()  # frames that waited for this pose

    def _pose_at(self, stamp: int) -> np.ndarray | None:
        if self.odometry is not None and (not self.poses or stamp > max(self.poses)):  # its cloud never came
            self._register(stamp, np.zeros((0, 3)))
        if not self.poses:
            if self.odom_topic and self.count_publishers(self.odom_topic) > 0:
                self.get_logger().warn(f"no pose has come on {self.odom_topic} for the frame at {stamp}: "
                                       "it is tracked in the sensor frame")
            return None
        stamps = sorted(self.poses)
        pose = pose_at(np.array(stamps), [self.poses[s] for s in stamps], stamp, self.pose_tolerance_ns)
        if pose is None:
            self.get_logger().warn(f"no odometry around {stamp} (tolerance {self.pose_tolerance_ns / 1e9} s): "
                                   "this frame is tracked in the sensor frame")
        return pose

    def _step(self, stamp: int, measurements, frame_id: str) -> TrackerStep:
        return self._publish_step(stamp, frame_id, self.replay.step(StepInputs(stamp, measurements,
                                                                               T_world_from_sensor=self._pose_at(stamp))))

    def _publish_step(self, stamp: int, frame_id: str, result: TrackerStep, predictions: bool = True) -> TrackerStep:
        self.frame_id = frame_id or self.frame_id
        for warning in result.warnings:
            self.get_logger().warn(warning)
        remember(self.stepped, stamp, result, 20)
        self._publish(result, predictions)
        return result

    def _publish(self, result: TrackerStep, predictions: bool = True) -> None:
        """The step's boxes, and its predictions for the next frame (not for a step redone
        before the last: the next frame of that one is tracked already)."""
        self.pub_boxes.publish(boxes_to_marker_array(result.boxes, result.stamp_ns, self.frame_id))
        if predictions:
            self.pub_predictions.publish(boxes_to_marker_array(result.predictions, result.next_stamp_ns,
                                                               self.frame_id))


def main(args: list[str] | None = None) -> int:
    return run_node(BoxTrackerNode, args)


if __name__ == "__main__":
    sys.exit(main())
