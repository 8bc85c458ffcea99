"""box_tracker as its own process over real DDS: stable ids across frames, predictions for
the next frame, a person's correction naming its track, broken markers logged and skipped,
and refitting on the non-ground cloud."""

from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from latte_ros.geometry import Box3D
from latte_ros.labels import LabelRecord
from latte_ros.msgs_util.convert import cloud_msg
from latte_ros.msgs_util.markers import boxes_to_marker_array, marker_array_to_boxes
from latte_ros.msgs_util.pointcloud2 import make_xyz_points
from latte_ros.nodes.common import TOPICS, control_qos, data_qos
from ros_helpers import Spinner, node_process, wait_connected, wait_until

NS = 1_000_000_000


def _car(x: float, y: float, source: str = "click", track_id: int = 0) -> LabelRecord:
    return LabelRecord(frame=-1, cls="Car", box=Box3D((x, y, -0.9), (4.0, 1.8, 1.5), 0.0), source=source,
                       track_id=track_id)


def _latest(received: list, stamp: int) -> list[LabelRecord] | None:
    for msg in reversed(received):
        boxes = marker_array_to_boxes(msg)
        if msg.markers and msg.markers[0].header.stamp.sec * NS + msg.markers[0].header.stamp.nanosec == stamp:
            return boxes
    return None


def _stop(process, spinner: Spinner) -> None:
    process.terminate()
    process.wait(timeout=20)
    spinner.close()


def test_box_tracker_node_over_dds(tmp_path, ros_context, domain_id):
    node = Node("tracker_tester", context=ros_context)
    boxes_seen: list[MarkerArray] = []
    predictions_seen: list[MarkerArray] = []
    clicks = node.create_publisher(MarkerArray, TOPICS["click_boxes"], control_qos())
    corrections = node.create_publisher(MarkerArray, TOPICS["corrections"], control_qos())
    clouds = node.create_publisher(PointCloud2, TOPICS["nonground"], data_qos())
    outputs = [node.create_subscription(MarkerArray, TOPICS["tracker_boxes"], boxes_seen.append, control_qos()),
               node.create_subscription(MarkerArray, TOPICS["tracker_predictions"], predictions_seen.append,
                                        control_qos())]
    spinner = Spinner(ros_context, node)
    log = tmp_path / "tracker.log"
    process = node_process("latte-ros-box-tracker", ["--ros-args", "-p", "max_coast_s:=0.35", "-p", "gate_m.Car:=3.0", "-p", "noise.Car.jerk_std:=16.0"], domain_id, log)
    try:
        assert wait_connected([clicks, clouds], outputs, timeout_s=30), log.read_text()
        ids = None
        for k in range(5):  # two cars driving at 10 m/s, one frame every 0.1 s
            stamp = (k + 1) * NS // 10
            clicks.publish(boxes_to_marker_array([_car(10 + k, 0), _car(-5 - k, 6)], stamp, "velodyne"))
            assert wait_until(lambda: _latest(boxes_seen, stamp) is not None, 10), log.read_text()
            current = {round(b.box.center[1]): b.track_id for b in _latest(boxes_seen, stamp)}
            ids = ids or current
            assert current == ids, "track ids changed between frames"
        next_stamp = 6 * NS // 10
        assert wait_until(lambda: _latest(predictions_seen, next_stamp) is not None, 10)
        ahead = {round(b.box.center[1]): b for b in _latest(predictions_seen, next_stamp)}
        assert abs(ahead[0].box.center[0] - 15.0) < 0.3 and abs(ahead[6].box.center[0] + 10.0) < 0.3

        # a person moves track ids[0] and a broken (NaN) marker rides along: logged, skipped
        stamp = next_stamp
        broken = boxes_to_marker_array([_car(1, 1)], stamp, "velodyne")
        broken.markers[1].pose.position.x = float("nan")
        corrections.publish(broken)
        fix = boxes_to_marker_array([_car(15.6, 0.4, track_id=ids[0])], stamp, "velodyne")
        corrections.publish(fix)
        assert wait_until(lambda: any(abs(b.box.center[0] - 15.6) < 0.05 and b.track_id == ids[0]
                                      for b in (_latest(boxes_seen, stamp) or [])), 10), log.read_text()

        # refit: the cloud of the next frame holds car ids[0]'s points 0.5 m ahead of its prediction
        stamp = 7 * NS // 10
        # the prediction for the next frame follows the corrected boxes on its own topic
        assert wait_until(lambda: any(b.track_id == ids[0] for b in (_latest(predictions_seen, stamp) or [])),
                          10), log.read_text()
        predicted = next(b for b in _latest(predictions_seen, stamp) if b.track_id == ids[0]).box
        face = predicted.center[0] + 0.5 + 2.0  # the car's front face, seen from behind
        ends = [(face - d, y) for d in (0.0, 4.0) for y in np.arange(-0.9, 0.91, 0.1)]
        side = [(face - d, -0.9) for d in np.arange(0.0, 4.01, 0.1)]
        points = np.array([(x, y, z) for x, y in ends + side for z in np.arange(-1.5, -0.3, 0.1)], dtype=np.float32)
        clouds.publish(cloud_msg(make_xyz_points(points), stamp, "velodyne"))
        assert wait_until(lambda: _latest(boxes_seen, stamp) is not None, 10), log.read_text()
        refitted = next(b for b in _latest(boxes_seen, stamp) if b.track_id == ids[0])
        # reported where the re-fit on the points puts it (the car moved 0.5 m beyond its
        # prediction), with the track's id and size
        assert abs(refitted.box.center[0] - (predicted.center[0] + 0.5)) < 0.05
        assert refitted.box.size == pytest.approx(predicted.size, abs=1e-3)
        assert process.poll() is None, "the node died"
        text = log.read_text()
        assert "skipping" in text and "non-finite" in text.lower()
    finally:
        _stop(process, spinner)


def test_box_tracker_takes_the_lidars_place_in_the_clouds_frame(ros_context):
    """``sight.sensor_xyz`` (prelabel ``--sensor-xyz``): re-fits see along rays from the LiDAR,
    and a resized box keeps the corner it saw."""
    from rclpy.parameter import Parameter

    from latte_ros.nodes.box_tracker import BoxTrackerNode

    node = BoxTrackerNode(context=ros_context, parameter_overrides=[
        Parameter("sight.sensor_xyz", Parameter.Type.DOUBLE_ARRAY, [1.2, 0.0, 1.9])])
    try:
        assert node.refit_config.oneclick.sight.sensor_xyz == (1.2, 0.0, 1.9)
        assert tuple(node.tracker.sensor_xyz) == (1.2, 0.0, 1.9) and node.tracker.sensor_xy == (1.2, 0.0)
        assert node.refit_config.oneclick.cluster.stray_snap_m == 0.0  # the re-fit defaults stand
    finally:
        node.destroy_node()


def _stepping_tester(name: str, ros_context):
    """(a test node, its publisher of step-topic proposals, the tracker boxes it has seen, its
    spinner, its subscription of the tracker's boxes)."""
    node = Node(name, context=ros_context)
    boxes_seen: list[MarkerArray] = []
    proposals = node.create_publisher(MarkerArray, TOPICS["proposals"], control_qos())
    boxes = node.create_subscription(MarkerArray, TOPICS["tracker_boxes"], boxes_seen.append, control_qos())
    return node, proposals, boxes_seen, Spinner(ros_context, node), boxes


def _stepping_args(*parameters: str) -> list[str]:
    """box_tracker's arguments: stepped by the proposals, a track reported from its first hit."""
    args = ["--ros-args", "-p", f"step_topic:={TOPICS['proposals']}", "-p", "min_hits:=1"]
    for parameter in parameters:
        args += ["-p", parameter]
    return args


def _assert_stepped_at_once(proposals, boxes_seen: list, stamp: int, timeout_s: float, log) -> None:
    """A car proposed for the frame at ``stamp`` is stepped within ``timeout_s``."""
    proposals.publish(boxes_to_marker_array([_car(10, 0, source="proposal")], stamp, "velodyne"))
    assert wait_until(lambda: _latest(boxes_seen, stamp) is not None, timeout_s), log.read_text()


def test_box_tracker_stepped_by_proposals_takes_a_click_into_its_frames_step(tmp_path, ros_context, domain_id):
    """Live, a click on the newest cloud comes before that frame's (slower) proposals. It
    waits for the frame's step and joins it: stepped at once, it put the tracker ahead of the
    proposals of that frame and the ones before, and they were ignored. A click on a frame
    whose proposals never come is stepped before the next frame, or after ``pose_wait_s``. A
    click on a proposed object measures its track; the proposal of it in that step is dropped."""
    node, proposals, boxes_seen, spinner, tracker_boxes = _stepping_tester("held_click_tester", ros_context)
    clicks = node.create_publisher(MarkerArray, TOPICS["click_boxes"], control_qos())
    log = tmp_path / "tracker.log"
    process = node_process("latte-ros-box-tracker", _stepping_args("refit:=false", "pose_wait_s:=1.0"), domain_id,
                           log)
    stamps = [k * NS // 10 for k in range(7)]

    def propose(k: int) -> None:
        proposals.publish(boxes_to_marker_array([_car(10 + k, 0, source="proposal")], stamps[k], "velodyne"))
        assert wait_until(lambda: _latest(boxes_seen, stamps[k]) is not None, 10), log.read_text()

    try:
        assert wait_connected([proposals, clicks], [tracker_boxes], timeout_s=30), log.read_text()
        propose(1)
        clicks.publish(boxes_to_marker_array([_car(-5, 6)], stamps[3], "velodyne"))
        assert not wait_until(lambda: _latest(boxes_seen, stamps[3]) is not None, 1.0), "the click stepped its frame"
        propose(2)
        propose(3)
        assert sorted(round(b.box.center[1]) for b in _latest(boxes_seen, stamps[3])) == [0, 6]
        # a click on the car the proposals follow, held for frame 4: the click measures the
        # car's track and frame 4's proposal of it is dropped (not a second box of the car)
        clicks.publish(boxes_to_marker_array([_car(14.3, 0.1)], stamps[4], "velodyne"))
        time.sleep(0.3)
        propose(4)
        on_car = [b for b in _latest(boxes_seen, stamps[4]) if round(b.box.center[1]) == 0]
        assert [(b.extra["measured_by"], b.box.center[0]) for b in on_car] == [("click", 14.3)]
        clicks.publish(boxes_to_marker_array([_car(-5, 9)], stamps[5], "velodyne"))  # frame 5's proposals are lost
        time.sleep(0.5)
        propose(6)
        assert 9 in [round(b.box.center[1]) for b in _latest(boxes_seen, stamps[5])]
        assert [round(b.box.center[0]) for b in _latest(boxes_seen, stamps[6]) if round(b.box.center[1]) == 0] == [16]
        assert "older than the tracker" not in log.read_text(), log.read_text()
        last = 8 * NS // 10  # no proposals come any more: the click is stepped after pose_wait_s (1 s)
        clicks.publish(boxes_to_marker_array([_car(-5, 12)], last, "velodyne"))
        assert not wait_until(lambda: _latest(boxes_seen, last) is not None, 0.5)
        assert wait_until(lambda: _latest(boxes_seen, last) is not None, 5), log.read_text()
        assert 12 in [round(b.box.center[1]) for b in _latest(boxes_seen, last)]
        assert process.poll() is None, "the node died"
    finally:
        _stop(process, spinner)


def test_box_tracker_waits_for_the_first_frames_cloud_before_it_sees_the_clouds_publisher(tmp_path, ros_context,
                                                                                           domain_id):
    """A graph starting up: the first frame's proposals may come before discovery has matched
    the non-ground cloud's publisher. The frame waits for its cloud (its re-fits need it) for
    the first ``pose_wait_s``; once that has passed, a frame with no cloud publisher in sight
    is stepped at once (once seen, a publisher's cloud is waited for as before)."""
    node, proposals, boxes_seen, spinner, tracker_boxes = _stepping_tester("refit_wait_tester", ros_context)
    log = tmp_path / "tracker.log"
    process = node_process("latte-ros-box-tracker", _stepping_args("pose_wait_s:=3.0"), domain_id, log)
    try:
        assert wait_connected([proposals], [tracker_boxes], timeout_s=30), log.read_text()
        proposals.publish(boxes_to_marker_array([_car(10, 0, source="proposal")], NS, "velodyne"))
        assert not wait_until(lambda: _latest(boxes_seen, NS) is not None, 1.0), "stepped without its cloud"
        clouds = node.create_publisher(PointCloud2, TOPICS["nonground"], data_qos())
        assert wait_connected([clouds], timeout_s=30)
        clouds.publish(cloud_msg(make_xyz_points(np.array([[10.0, 0.0, -1.0]], dtype=np.float32)), NS, "velodyne"))
        assert wait_until(lambda: _latest(boxes_seen, NS) is not None, 10), log.read_text()

        node.destroy_publisher(clouds)
        assert wait_until(lambda: node.count_publishers(TOPICS["nonground"]) == 0, 10)
        time.sleep(3.0)  # the start-up window is over
        _assert_stepped_at_once(proposals, boxes_seen, NS + NS // 10, 2.0, log)
        assert process.poll() is None, "the node died"
    finally:
        _stop(process, spinner)


def test_box_tracker_with_scan_odometry_waits_for_each_frames_cloud(tmp_path, ros_context, domain_id):
    """With ``scan_odometry`` a frame's step waits for its cloud (the pose comes from it),
    even while the node has not yet seen the cloud's publisher (a graph starting up); with no
    publisher of clouds, a frame is stepped after ``pose_wait_s`` with the pose its last
    motion predicts, and the node says so."""
    from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
    from latte_ros.ground import GroundConfig, segment_ground
    from latte_ros.msgs_util.pointcloud2 import xyz_array

    node, proposals, boxes_seen, spinner, tracker_boxes = _stepping_tester("odometry_tester", ros_context)
    log = tmp_path / "tracker.log"
    process = node_process("latte-ros-box-tracker", _stepping_args("scan_odometry:=true", "pose_wait_s:=1.0"),
                           domain_id, log)
    frame = next(iter(Synthetic(SyntheticConfig(frames=1, seed=7))))
    xyz = xyz_array(frame.points, np.float64)
    nonground = xyz[~segment_ground(xyz, GroundConfig()).ground].astype(np.float32)
    try:
        assert wait_connected([proposals], [tracker_boxes], timeout_s=30), log.read_text()
        proposals.publish(boxes_to_marker_array([_car(10, 0, source="proposal")], NS, "velodyne"))
        assert not wait_until(lambda: _latest(boxes_seen, NS) is not None, 0.5), "stepped without its pose"
        clouds = node.create_publisher(PointCloud2, TOPICS["nonground"], data_qos())
        assert wait_connected([clouds], timeout_s=30)
        clouds.publish(cloud_msg(make_xyz_points(nonground), NS, "velodyne"))
        assert wait_until(lambda: _latest(boxes_seen, NS) is not None, 10), log.read_text()
        assert "not registered" not in log.read_text()

        node.destroy_publisher(clouds)  # and no cloud for the next frame
        assert wait_until(lambda: node.count_publishers(TOPICS["nonground"]) == 0, 10)
        later = NS + NS // 10
        proposals.publish(boxes_to_marker_array([_car(10, 0, source="proposal")], later, "velodyne"))
        assert not wait_until(lambda: _latest(boxes_seen, later) is not None, 0.5)
        assert wait_until(lambda: _latest(boxes_seen, later) is not None, 10), log.read_text()
        assert wait_until(lambda: "not registered" in log.read_text() and "min_points" in log.read_text(), 5)
        assert process.poll() is None, "the node died"
    finally:
        _stop(process, spinner)


def test_box_tracker_waits_for_a_frames_pose_then_says_it_tracks_without_one(tmp_path, ros_context, domain_id):
    """With odometry published, a frame waits for its pose up to ``pose_wait_s``; a pose that
    never comes (lost before discovery connected its publisher) leaves the frame in the sensor
    frame, and the log says so; a frame whose pose is here is stepped at once."""
    from nav_msgs.msg import Odometry

    from latte_ros.msgs_util.convert import odometry_msg

    node, proposals, boxes_seen, spinner, tracker_boxes = _stepping_tester("pose_wait_tester", ros_context)
    odometry = node.create_publisher(Odometry, TOPICS["odom"], control_qos())
    log = tmp_path / "tracker.log"
    process = node_process("latte-ros-box-tracker", _stepping_args("refit:=false", "pose_wait_s:=1.5",
                                                                   f"odom_topic:={TOPICS['odom']}"), domain_id, log)
    try:
        assert wait_connected([proposals, odometry], [tracker_boxes], timeout_s=30), log.read_text()
        proposals.publish(boxes_to_marker_array([_car(10, 0, source="proposal")], NS, "velodyne"))
        assert not wait_until(lambda: _latest(boxes_seen, NS) is not None, 0.7), "stepped without waiting"
        assert wait_until(lambda: _latest(boxes_seen, NS) is not None, 10), log.read_text()
        assert wait_until(lambda: f"no pose has come on {TOPICS['odom']}" in log.read_text(), 5), log.read_text()

        odometry.publish(odometry_msg(np.eye(4), NS + NS // 10, "odom", "velodyne"))
        _assert_stepped_at_once(proposals, boxes_seen, NS + NS // 10, 1.0, log)
        assert process.poll() is None, "the node died"
    finally:
        _stop(process, spinner)
