"""What every node shares: QoS profiles, default topic names, the process entry helper."""

from __future__ import annotations

import sys
import threading
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

TOPICS = {
    "points": "/latte/points", "image": "/latte/image", "camera_info": "/latte/camera_info",
    "gt_boxes": "/latte/gt/boxes", "ack": "/latte/ack", "player_done": "/latte/player/done",
    "nonground": "/latte/points/nonground", "ground": "/latte/points/ground",
    "labeled": "/latte/points/labeled", "proposals": "/latte/fusion/proposals",
    "overlay": "/latte/fusion/overlay", "click_boxes": "/latte/click/boxes", "crop": "/latte/click/crop",
    "tracker_boxes": "/latte/tracker/boxes", "tracker_predictions": "/latte/tracker/predictions",
    "corrections": "/latte/corrections", "clicked_point": "/clicked_point",
    "extrinsic": "/latte/camera/extrinsic", "player_frame": "/latte/player/frame",
}


def data_qos(depth: int = 5) -> QoSProfile:
    """RELIABLE: best-effort drops most large clouds on the default transport."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=depth,
                      durability=DurabilityPolicy.VOLATILE)


def control_qos() -> QoSProfile:
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=50)


def latched_qos() -> QoSProfile:
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def spin_in_thread(node: Node) -> tuple[SingleThreadedExecutor, threading.Thread]:
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)

    def spin() -> None:
        try:
            executor.spin()
        except (ExternalShutdownException, rclpy.executors.ShutdownException):
            pass

    thread = threading.Thread(target=spin, name=f"{node.get_name()}-spin", daemon=True)
    thread.start()
    return executor, thread


def stop_spinning(executor: SingleThreadedExecutor, thread: threading.Thread, node: Node) -> None:
    """Tear down in the order rclpy needs: wake and end the spin, then nodes, then the context."""
    context = node.context
    if context.ok():
        rclpy.shutdown(context=context)  # wakes the executor's wait set
    thread.join(timeout=5.0)
    executor.remove_node(node)
    node.destroy_node()
    executor.shutdown()


def run_node(make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """Standard process entry: init with ``--ros-args``, spin until Ctrl-C, clean shutdown."""
    rclpy.init(args=sys.argv if args is None else args)
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
