"""What every node shares: QoS profiles, default topic names, the process entry helper."""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
from collections import OrderedDict
from typing import Callable

import numpy as np
import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from latte_ros.msgs_util.factory import stamp_to_ns
from latte_ros.msgs_util.pointcloud2 import MalformedMessageError, decode_cloud, xyz_array

TOPICS = {
    "points": "/latte/points", "image": "/latte/image", "camera_info": "/latte/camera_info",
    "gt_boxes": "/latte/gt/boxes", "ack": "/latte/ack", "player_done": "/latte/player/done",
    "nonground": "/latte/points/nonground", "ground": "/latte/points/ground",
    "labeled": "/latte/points/labeled", "proposals": "/latte/fusion/proposals",
    "overlay": "/latte/fusion/overlay", "click_boxes": "/latte/click/boxes", "crop": "/latte/click/crop",
    "tracker_boxes": "/latte/tracker/boxes", "tracker_predictions": "/latte/tracker/predictions",
    "corrections": "/latte/corrections", "clicked_point": "/clicked_point",
    "extrinsic": "/latte/camera/extrinsic", "player_frame": "/latte/player/frame",
    "player_unreadable": "/latte/player/unreadable", "odom": "/latte/odom",
}


def decode_points(node: Node, msg, what: str = "cloud") -> tuple[np.ndarray, np.ndarray] | None:
    """(structured points, Nx3 float64 xyz) of a PointCloud2 without NaN points; a malformed
    message is logged with its stamp and gives None (the node goes on)."""
    try:
        points = np.array(decode_cloud(msg, skip_nans=True))
        return points, xyz_array(points).astype(np.float64)
    except MalformedMessageError as error:
        node.get_logger().error(f"ignoring malformed {what} at stamp {stamp_to_ns(msg.header.stamp)}: {error}")
        return None


def remember(store: OrderedDict, stamp_ns: int, value, limit: int) -> None:
    """Keep ``value`` under ``stamp_ns`` in a history of the ``limit`` latest."""
    store[stamp_ns] = value
    while len(store) > limit:
        store.popitem(last=False)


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


TEARDOWN_REPORT_S = 6.0      # a node's teardown taking longer prints where it is stuck
DDS_SHUTDOWN_TIMEOUT_S = 3.0  # the middleware's part of a teardown taking longer is given up


_STOP = threading.Event()


def _request_stop(signum, frame) -> None:
    _STOP.set()


def run_node(make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """Standard process entry: init with ``--ros-args``, spin (on one thread, or on
    ``node.executor_threads``) until Ctrl-C or SIGTERM, clean shutdown. A signal only asks the
    spin loop to end, which it sees within a spin's timeout:
    raised as KeyboardInterrupt, it cut a callback off halfway (the recorder's bag write, after
    which its bag could not be closed: no index, no metadata). rclpy's own SIGINT handler, which
    shuts the context down, calls the one set before it; its SIGTERM handling left nodes
    hanging in about 1 of 4 stops (measured)."""
    _STOP.clear()
    signal.signal(signal.SIGINT, _request_stop)
    rclpy.init(args=sys.argv if args is None else args, signal_handler_options=SignalHandlerOptions.SIGINT)
    signal.signal(signal.SIGTERM, _request_stop)
    node = None
    executor = None
    name = getattr(make_node, "__name__", "node")  # until the node has its own
    try:
        try:
            node = make_node()
        except ValueError as error:  # a parameter out of its range or choices: say which, no traceback
            print(f"{name}: cannot start: {error}", file=sys.stderr, flush=True)
            return 2
        # a node whose callback groups may run side by side says how many threads it wants
        threads = int(getattr(node, "executor_threads", 1))
        executor = MultiThreadedExecutor(threads) if threads > 1 else SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not _STOP.is_set():
            executor.spin_once(timeout_sec=0.2)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except RCLError as error:
        if rclpy.ok():
            raise
        # rclpy's SIGINT handler shut the context down under a callback (a publish after the
        # work it acknowledges, a wait set being made): a stop, not a failure
        name = node.get_name() if node is not None else name
        print(f"{name}: stopped in a callback ({error})", file=sys.stderr, flush=True)
        return 0
    finally:
        # a second Ctrl-C or SIGTERM during teardown must not cut short a node's close (the
        # recorder writes its files there); a stuck teardown is still ended by SIGKILL
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        # a teardown this slow is stuck: where, in the node's log (a launcher waits 10 s)
        faulthandler.dump_traceback_later(TEARDOWN_REPORT_S, exit=False)
        try:
            if executor is not None:
                executor.shutdown()
        finally:  # the node closes what it owns (the recorder's files) even if that failed
            if node is not None and callable(getattr(node, "close", None)):
                node.close()  # however long it takes: the files must be whole
        _destroy_or_exit(node)
        faulthandler.cancel_dump_traceback_later()


def _destroy_or_exit(node, timeout_s: float = DDS_SHUTDOWN_TIMEOUT_S) -> None:
    """``node.destroy_node()`` and ``rclpy.shutdown()``, or, when the middleware's teardown
    hangs in either (seen under load: box_tracker in rclpy's ``destroy_when_not_in_use``,
    outliving SIGINT and SIGTERM), a plain exit: the node has closed all it owns before
    (``close()``, where it has one)."""
    watchdog = threading.Timer(timeout_s, _exit_stuck, args=(timeout_s,))
    watchdog.daemon = True
    watchdog.start()
    try:
        if node is not None:
            node.destroy_node()
    finally:
        if rclpy.ok():
            rclpy.shutdown()
        watchdog.cancel()


def _exit_stuck(timeout_s: float) -> None:
    print(f"the middleware's teardown took over {timeout_s:g} s: exiting without it", file=sys.stderr, flush=True)
    sys.stdout.flush()
    os._exit(0)
