"""ClickToBox service latency over real DDS on 120k-point KITTI scans.

The click_to_box node runs as its own process (as in a deployment); this process publishes
each frame's non-ground and ground clouds, then calls the service once per object and times
request -> response: on the KITTI object frames a click per GT object (the evaluation's
click), on the kitti_raw scans a click per Euclidean cluster (the point nearest its centre). The same clicks are timed
through the core in this process, so the DDS + (de)serialization overhead is the difference.
A person looks at a frame before clicking on it: the clicks start ``--look-s`` (0.5 s) after
a frame's clouds are sent (0: at once, the worst case).
Run: .venv/bin/python benchmarks/bench_click_dds.py [--look-s S]
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PointStamped
from latte_interfaces.srv import ClickToBox
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from latte_ros.cluster import euclidean_clusters
from latte_ros.datasets.kitti import KittiObject, KittiRaw
from latte_ros.evaluation import click_point_for
from latte_ros.msgs_util.convert import cloud_msg
from latte_ros.msgs_util.factory import stamp_fields
from latte_ros.msgs_util.pointcloud2 import make_xyz_points, xyz_array
from latte_ros.nodes.common import TOPICS, data_qos
from latte_ros.oneclick import annotate_click, prepare

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def _wait(executor: SingleThreadedExecutor, predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        executor.spin_once(timeout_sec=0.005)
    return predicate()


def _request(point: np.ndarray, stamp_ns: int) -> ClickToBox.Request:
    return ClickToBox.Request(point=PointStamped(
        header=Header(stamp=Time(**stamp_fields(stamp_ns)), frame_id="velodyne"),
        point=Point(x=float(point[0]), y=float(point[1]), z=float(point[2]))))


def _clicks(frame, nonground: np.ndarray) -> list[np.ndarray]:
    if frame.gt:
        found = (click_point_for(r.box, nonground) for r in frame.gt if r.box is not None)
        return [c for c in found if c is not None]
    clicks = []
    for members in euclidean_clusters(nonground, min_points=20):
        cluster = nonground[members]
        clicks.append(cluster[np.argmin(np.linalg.norm(cluster - cluster.mean(axis=0), axis=1))])
    return clicks


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--look-s", type=float, default=0.5, help="pause between a frame's clouds and its clicks")
    look_s = parser.parse_args().look_s
    domain_id = random.randrange(150, 230)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    server = subprocess.Popen([str(Path(sys.executable).parent / "latte-ros-click-to-box")], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node("bench_click_dds", context=context)
    pub_nonground = node.create_publisher(PointCloud2, TOPICS["nonground"], data_qos())
    pub_ground = node.create_publisher(PointCloud2, TOPICS["ground"], data_qos())
    client = node.create_client(ClickToBox, "/latte/click_to_box")
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    dds_ms, core_ms, first_ms = [], [], []
    try:
        if not client.wait_for_service(timeout_sec=30):
            print("click_to_box did not come up", file=sys.stderr)
            return 1
        _wait(executor, lambda: pub_nonground.get_subscription_count() >= 1, 10)
        frames = list(KittiObject(SHARED / "kitti_object")) + list(KittiRaw(SHARED / "kitti_raw_2011_09_26"))[:5]
        for frame in frames:
            prepared = prepare(xyz_array(frame.points).astype(np.float64))
            nonground, ground = prepared.nonground_xyz, prepared.points_xyz[prepared.ground.ground]
            stamp = frame.stamp_ns or (frame.index + 1) * 100_000_000
            pub_ground.publish(cloud_msg(make_xyz_points(ground.astype(np.float32)), stamp, "velodyne"))
            pub_nonground.publish(cloud_msg(make_xyz_points(nonground.astype(np.float32)), stamp, "velodyne"))
            clicks = _clicks(frame, nonground)
            _wait(executor, lambda: False, look_s)
            for number, click in enumerate(clicks):
                for attempt in range(50):  # the first call may beat the cloud to the node
                    start = time.perf_counter()
                    future = client.call_async(_request(click, stamp))
                    _wait(executor, future.done, 10)
                    elapsed = (time.perf_counter() - start) * 1e3
                    if future.done() and "no cloud" not in future.result().message:
                        break
                dds_ms.append(elapsed)
                if number == 0:
                    first_ms.append(elapsed)
                start = time.perf_counter()
                try:
                    annotate_click(nonground, click, ground)
                except ValueError:
                    pass
                core_ms.append((time.perf_counter() - start) * 1e3)
            print(f"frame {frame.index}: {len(nonground)} non-ground of {len(prepared.points_xyz)} points, "
                  f"{len(clicks)} clicks")
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        server.terminate()
        server.wait(timeout=10)
    print(f"clicks from {look_s:.1f} s after each frame's clouds were sent")
    for name, values in (("service round trip (DDS)", dds_ms), ("core in-process", core_ms)):
        print(f"click {name:<26} p50 {np.percentile(values, 50):6.1f} ms  p95 {np.percentile(values, 95):6.1f} ms "
              f"over {len(values)} clicks")
    print(f"first click on each frame (DDS): median {np.median(first_ms):.1f} ms over {len(first_ms)} frames "
          f"(the others {np.median([v for v in dds_ms if v not in first_ms]):.1f} ms)")
    print(f"DDS overhead ratio (p50 round trip / p50 core): {np.percentile(dds_ms, 50) / np.percentile(core_ms, 50):.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
