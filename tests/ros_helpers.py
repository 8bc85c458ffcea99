"""Helpers for tests that run real nodes over real DDS."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from rclpy.executors import SingleThreadedExecutor

VENV_BIN = Path(sys.executable).parent


def node_process(command: str, ros_args: list[str], domain_id: int, log_path: Path) -> subprocess.Popen:
    """Start a console entry point of the venv as its own process on ``domain_id``."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1")
    log = open(log_path, "w")
    return subprocess.Popen([str(VENV_BIN / command), *ros_args], env=env, stdout=log, stderr=subprocess.STDOUT)


class Spinner:
    """Spins nodes of an isolated context in a thread; ``close`` tears down in the safe order."""

    def __init__(self, context, *nodes) -> None:
        self.nodes = list(nodes)
        self.executor = SingleThreadedExecutor(context=context)
        for node in self.nodes:
            self.executor.add_node(node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # shutdown races end the spin
            pass

    def close(self) -> None:
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
        self.thread.join(timeout=5)


def connected(publishers=(), subscriptions=()) -> bool:
    """Whether discovery has matched both ways: each of the test's publishers has a
    subscriber (the node hears the test) and each of its subscriptions a publisher (the test
    hears the node; what a node publishes before that match is lost, as a tracker's first
    boxes once were)."""
    return (all(p.get_subscription_count() >= 1 for p in publishers)
            and all(s.get_publisher_count() >= 1 for s in subscriptions))


# after the test's side has matched, the node's side may not have yet: its reader drops what a
# writer it has not matched sends (volatile QoS), and its writer sends nothing to a reader it
# has not matched. The test cannot see the node's side; a clean clone without ../shared lost a
# tracker's first answer to a click so, both ways matched on the test's side.
SETTLE_S = 1.0


def wait_connected(publishers=(), subscriptions=(), timeout_s: float = 30.0) -> bool:
    """Wait until ``connected`` (False after ``timeout_s``), then SETTLE_S for the node's side."""
    if not wait_until(lambda: connected(publishers, subscriptions), timeout_s):
        return False
    time.sleep(SETTLE_S)
    return True


def wait_until(predicate, timeout_s: float, interval_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval_s)
    return predicate()
