"""ground_segmentation and click_to_box as separate processes; the test publishes a cloud and
calls the ClickToBox service over real DDS."""

from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import Point, PointStamped
from latte_interfaces.srv import ClickToBox
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from latte_ros.geometry import bev_iou
from latte_ros.msgs_util.convert import cloud_msg
from latte_ros.msgs_util.factory import stamp_fields
from latte_ros.msgs_util.markers import marker_array_to_boxes, marker_to_record
from latte_ros.msgs_util.pointcloud2 import decode_cloud
from latte_ros.nodes.common import TOPICS, control_qos, data_qos
from ros_helpers import Spinner, node_process, wait_connected, wait_until


def _stamped(point, stamp_ns, frame_id="velodyne") -> PointStamped:
    from builtin_interfaces.msg import Time

    return PointStamped(header=Header(stamp=Time(**stamp_fields(stamp_ns)), frame_id=frame_id),
                        point=Point(x=float(point[0]), y=float(point[1]), z=float(point[2])))


def _call(node, client, point, stamp_ns, frame_id="velodyne", label=""):
    future = client.call_async(ClickToBox.Request(point=_stamped(point, stamp_ns, frame_id), label=label))
    assert wait_until(future.done, 20), "service did not answer"
    return future.result()


def _set_label(node, label: str) -> None:
    """What `ros2 param set /click_to_box label ...` does."""
    client = node.create_client(SetParameters, "/click_to_box/set_parameters")
    assert client.wait_for_service(timeout_sec=20)
    value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=label)
    future = client.call_async(SetParameters.Request(parameters=[Parameter(name="label", value=value)]))
    assert wait_until(future.done, 20) and future.result().results[0].successful


def test_click_service_over_dds(tmp_path, small_synthetic, ros_context, domain_id):
    frame = small_synthetic[0]
    node = Node("click_tester", context=ros_context)
    boxes_seen = []
    nonground_seen = []
    pub = node.create_publisher(PointCloud2, TOPICS["points"], data_qos())
    outputs = [node.create_subscription(MarkerArray, TOPICS["click_boxes"],
                                        lambda m: boxes_seen.extend(marker_array_to_boxes(m)), control_qos()),
               node.create_subscription(PointCloud2, TOPICS["nonground"], nonground_seen.append, data_qos())]
    client = node.create_client(ClickToBox, "/latte/click_to_box")
    spinner = Spinner(ros_context, node)
    processes = [node_process("latte-ros-ground-segmentation", [], domain_id, tmp_path / "ground.log"),
                 node_process("latte-ros-click-to-box", [], domain_id, tmp_path / "click.log")]
    try:
        assert client.wait_for_service(timeout_sec=30), (tmp_path / "click.log").read_text()
        assert wait_connected([pub], outputs, timeout_s=20)
        pub.publish(cloud_msg(frame.points, frame.stamp_ns, "velodyne"))
        assert wait_until(lambda: nonground_seen, 20), (tmp_path / "ground.log").read_text()
        target = max((r for r in frame.gt if r.cls == "Car"), key=lambda r: r.extra["num_points"])
        nonground = decode_cloud(nonground_seen[0])
        # every input field, and each point's height above the local ground (the synthetic
        # scene's ground truth: non-ground points of the car stand 0.2-1.6 m above it)
        assert set(frame.points.dtype.names) < set(nonground.dtype.names)
        car = target.box.contains(np.stack([nonground[n] for n in "xyz"], 1).astype(float))
        heights = nonground["height_above_ground"][car]
        assert heights.dtype == np.float32 and np.all(heights > 0.05) and np.all(heights < 2.0)
        assert abs(float(np.max(heights)) - target.box.size[2]) < 0.25
        inside = np.stack([nonground[n] for n in "xyz"], 1)[target.box.contains(
            np.stack([nonground[n] for n in "xyz"], 1).astype(float))]
        # the ground node publishes first; give click_to_box a moment to have stored the frame too
        response = None
        for attempt in range(40):
            response = _call(node, client, inside[0], frame.stamp_ns)
            if response.success or "no cloud" not in response.message:
                break
            if attempt % 8 == 7:  # click_to_box matched the ground node late and lost it: send again
                pub.publish(cloud_msg(frame.points, frame.stamp_ns, "velodyne"))
            wait_until(lambda: False, 0.25)
        assert response.success, response.message
        record = marker_to_record(response.box)
        assert record.cls == "Car" and bev_iou(record.box, target.box) > 0.7
        assert response.cluster.width > 50
        assert wait_until(lambda: boxes_seen, 10)
        empty = _call(node, client, (0.0, 30.0, 5.0), frame.stamp_ns)
        assert not empty.success and empty.message
        unknown = _call(node, client, inside[0], frame.stamp_ns + 10 ** 9)
        assert not unknown.success and "no cloud with stamp" in unknown.message
        nan = _call(node, client, (float("nan"), 0.0, 0.0), frame.stamp_ns)
        assert not nan.success and "finite" in nan.message
        wrong_frame = _call(node, client, inside[0], frame.stamp_ns, frame_id="map")
        assert not wrong_frame.success and "frame" in wrong_frame.message
        # the class the annotator chose: in the request, or the node's parameter for RViz's clicks
        van = _call(node, client, inside[0], frame.stamp_ns, label="van")
        assert van.success and marker_to_record(van.box).cls == "Van", van.message
        dog = _call(node, client, inside[0], frame.stamp_ns, label="Dog")
        assert not dog.success and "'Dog'" in dog.message and "Cyclist" in dog.message
        _set_label(node, "Truck")
        clicked = node.create_publisher(PointStamped, TOPICS["clicked_point"], control_qos())
        assert wait_connected([clicked], timeout_s=20)
        clicked.publish(_stamped(inside[0], frame.stamp_ns))
        assert wait_until(lambda: any(r.cls == "Truck" for r in boxes_seen), 10), [r.cls for r in boxes_seen]
        # RViz stamps a click with the wall clock's time of the click: it is answered against the
        # cloud that came last before it (the one on screen), not refused for want of a cloud of its stamp
        trucks = sum(r.cls == "Truck" for r in boxes_seen)
        clicked.publish(_stamped(inside[0], time.time_ns()))
        assert wait_until(lambda: sum(r.cls == "Truck" for r in boxes_seen) > trucks, 10), \
            (tmp_path / "click.log").read_text()
        assert boxes_seen[-1].stamp_ns == frame.stamp_ns
        clicked.publish(_stamped(inside[0], time.time_ns() - 3600 * 10 ** 9))  # before any cloud came
        assert wait_until(lambda: "click not answered: no cloud with stamp" in (tmp_path / "click.log").read_text(), 10)
        assert _call(node, client, inside[0], frame.stamp_ns, label="Car").box.ns == "Car"  # the request's wins
        for process in processes:
            assert process.poll() is None, "a node died on bad input"
    finally:
        for process in processes:
            process.terminate()
            process.wait(timeout=20)
        spinner.close()


def test_click_to_box_sorts_a_frames_lines_of_sight_before_its_first_click(small_synthetic, ros_context):
    """The first click on each frame waited 12-35 ms more than the others (kitti_raw, over
    DDS) while the frame's rays were sorted; now they are sorted as its clouds arrive."""
    from rclpy.parameter import Parameter as NodeParameter

    from latte_ros.msgs_util.pointcloud2 import make_xyz_points
    from latte_ros.nodes.click_to_box import ClickToBoxNode
    from latte_ros.oneclick import prepare

    frame = small_synthetic[0]
    prepared = prepare(np.stack([frame.points[n] for n in "xyz"], 1).astype(np.float64))
    clouds = [cloud_msg(make_xyz_points(xyz.astype(np.float32)), frame.stamp_ns, "velodyne")
              for xyz in (prepared.nonground_xyz, prepared.ground_xyz)]
    for eager in (True, False):
        node = ClickToBoxNode(context=ros_context,
                              parameter_overrides=[NodeParameter("prepare_views", value=eager)])
        try:
            node.on_nonground(clouds[0])
            node.on_ground(clouds[1])
            view = node.nonground[frame.stamp_ns][2]
            assert (view is not None and "_ordered" in vars(view)) == eager
            assert eager == (view is not None and len(view.ground_xyz) == len(prepared.ground_xyz))
            inside = prepared.nonground_xyz[max((r for r in frame.gt if r.cls == "Car"),
                                                key=lambda r: r.extra["num_points"]).box.contains(prepared.nonground_xyz)]
            answer = node.answer(_stamped(inside[0], frame.stamp_ns))
            assert answer.record is not None and answer.record.cls == "Car", answer.message
        finally:
            node.destroy_node()
