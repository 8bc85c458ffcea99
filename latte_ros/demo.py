"""``latte-ros demo``: the synthetic default sequence played through the real nodes.

The player (lockstep) and the ground_segmentation node run as separate processes; this
process subscribes to the non-ground cloud and the ground truth, acts as a simulated
annotator that clicks every object through the click_to_box core, acknowledges each frame,
and prints the one-click evaluation against the synthetic ground truth.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np


def run_demo(frames: int = 10, seed: int = 7) -> int:
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Header
    from visualization_msgs.msg import MarkerArray

    from latte_ros.evaluation import EVALUATED_CLASSES, ClassSummary, evaluate_click, format_table, report
    from latte_ros.msgs_util.factory import stamp_to_ns
    from latte_ros.msgs_util.markers import marker_array_to_boxes
    from latte_ros.msgs_util.pointcloud2 import decode_cloud, xyz_array
    from latte_ros.nodes.common import TOPICS, control_qos, data_qos, stop_spinning

    domain = str(os.environ.get("ROS_DOMAIN_ID", 42))
    env = dict(os.environ, ROS_DOMAIN_ID=domain)
    bin_dir = Path(sys.executable).parent
    children = [
        subprocess.Popen([str(bin_dir / "latte-ros-ground-segmentation")], env=env),
        subprocess.Popen([str(bin_dir / "latte-ros-player"), "--ros-args", "-p", "source:=synthetic",
                          "-p", "mode:=lockstep", "-p", f"synthetic_frames:={frames}",
                          "-p", f"synthetic_seed:={seed}"], env=env),
    ]
    rclpy.init(domain_id=int(domain))
    node = Node("demo_annotator")
    summaries: dict[str, ClassSummary] = {}
    lock = threading.Lock()
    state = {"gt": {}, "ground": {}, "frames": 0}
    ack = node.create_publisher(Header, TOPICS["ack"], control_qos())

    def on_gt(msg) -> None:
        boxes = marker_array_to_boxes(msg)
        if boxes:
            state["gt"][boxes[0].stamp_ns] = boxes

    def on_ground(msg) -> None:
        state["ground"][stamp_to_ns(msg.header.stamp)] = xyz_array(decode_cloud(msg)).astype(np.float64)

    def on_nonground(msg) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        nonground = xyz_array(decode_cloud(msg)).astype(np.float64)
        deadline = time.monotonic() + 5
        while (stamp not in state["gt"] or stamp not in state["ground"]) and time.monotonic() < deadline:
            time.sleep(0.01)
        ground = state["ground"].pop(stamp, None)
        with lock:
            for record in state["gt"].pop(stamp, []):
                if record.cls in EVALUATED_CLASSES and record.box.contains(nonground).sum() >= 10:
                    result = evaluate_click(record, state["frames"], nonground, ground)
                    summaries.setdefault(record.cls, ClassSummary()).results.append(result)
            state["frames"] += 1
        ack.publish(Header(stamp=msg.header.stamp, frame_id=msg.header.frame_id))
        print(f"frame {state['frames']}/{frames}: {len(nonground)} non-ground points", flush=True)

    from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
    node.create_subscription(MarkerArray, TOPICS["gt_boxes"], on_gt, data_qos(),
                             callback_group=MutuallyExclusiveCallbackGroup())
    node.create_subscription(PointCloud2, TOPICS["ground"], on_ground, data_qos(),
                             callback_group=MutuallyExclusiveCallbackGroup())
    node.create_subscription(PointCloud2, TOPICS["nonground"], on_nonground, data_qos(),
                             callback_group=MutuallyExclusiveCallbackGroup())
    from rclpy.executors import MultiThreadedExecutor
    executor = MultiThreadedExecutor(num_threads=4, context=node.context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    started = time.monotonic()
    try:
        code = children[1].wait(timeout=300)
    except subprocess.TimeoutExpired:
        code = -1
    finally:
        for child in children:
            if child.poll() is None:
                child.terminate()
                child.wait(timeout=10)
        stop_spinning(executor, thread, node)
    if code != 0 or state["frames"] != frames:
        print(f"demo failed: player exit {code}, {state['frames']}/{frames} frames processed", file=sys.stderr)
        return 1
    print(format_table(report("oneclick", f"synthetic:seed={seed} through the node graph", frames, summaries)))
    print(f"demo done in {time.monotonic() - started:.1f} s")
    return 0
