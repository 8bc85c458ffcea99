"""A node whose middleware teardown hangs still exits, once it has closed all it owns."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

HANGING = """
import time, rclpy
from latte_ros.nodes import common
rclpy.ok = lambda: True
rclpy.shutdown = lambda: time.sleep(60)   # what a stuck DDS teardown looks like from here
common._destroy_or_exit(None, timeout_s=1.0)
print("not reached")
"""

HANGING_DESTROY = """
import time, rclpy
from latte_ros.nodes import common
rclpy.ok = lambda: False

class Stuck:  # rclpy's destroy_node waiting on a node handle the middleware never lets go
    def destroy_node(self):
        time.sleep(60)

common._destroy_or_exit(Stuck(), timeout_s=1.0)
print("not reached")
"""


@pytest.mark.parametrize("script", [HANGING, HANGING_DESTROY], ids=["shutdown", "destroy_node"])
def test_a_hanging_middleware_teardown_ends_in_a_plain_exit(script):
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=30)
    assert time.monotonic() - start < 15
    assert done.returncode == 0 and "not reached" not in done.stdout
    assert "teardown took over 1 s: exiting without it" in done.stderr


def test_a_quick_shutdown_is_left_alone():
    quick = HANGING.replace("time.sleep(60)", "None").replace('print("not reached")', 'print("went on")')
    done = subprocess.run([sys.executable, "-c", quick], capture_output=True, text=True, timeout=30)
    assert done.returncode == 0 and "went on" in done.stdout and not done.stderr.strip()


BUSY = """
import sys, time
from pathlib import Path
from rclpy.node import Node
from latte_ros.nodes.common import run_node

marks = Path(sys.argv[1])

class Busy(Node):
    def __init__(self):
        super().__init__("busy_writer")
        self.create_timer(0.05, self.work)

    def work(self):  # a callback in the middle of writing, as the recorder's bag write
        (marks / "started").write_text("")
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            pass
        (marks / "finished").write_text("")

    def close(self):  # what it owns, closed before the middleware's teardown
        (marks / "owned").write_text("")

    def destroy_node(self):
        assert (marks / "owned").exists()
        (marks / "closed").write_text("")
        super().destroy_node()

sys.exit(run_node(Busy, []))
"""


def _stopped_in_its_callback(script: str, marks, stop: int, domain_id: int) -> tuple[int, str]:
    """Run ``script`` (a node writing ``marks``), send ``stop`` once its callback has begun:
    (exit code, stderr)."""
    process = subprocess.Popen([sys.executable, "-c", script, str(marks)],
                               env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 20
    while not (marks / "started").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    process.send_signal(stop)
    _, stderr = process.communicate(timeout=20)
    return process.returncode, stderr


def test_a_stop_signal_lets_the_callback_running_finish_and_the_node_close(tmp_path, domain_id):
    """A SIGINT or SIGTERM was raised inside whatever callback was running (rclpy chains to
    Python's KeyboardInterrupt): the recorder, cut off in a bag write, could not close its bag."""
    for number, stop in enumerate((signal.SIGINT, signal.SIGTERM)):
        marks = tmp_path / str(number)
        marks.mkdir()
        returncode, stderr = _stopped_in_its_callback(BUSY, marks, stop, domain_id)
        assert returncode == 0, stderr
        assert (marks / "finished").exists(), f"{stop!r} cut the callback off: {stderr[-2000:]}"
        assert (marks / "owned").exists() and (marks / "closed").exists()


PUBLISHING = BUSY.replace("""        (marks / "finished").write_text("")
""", """        (marks / "finished").write_text("")
        self.pub.publish(String(data="done"))  # as the recorder's ack, after its write
""").replace("""        self.create_timer(0.05, self.work)
""", """        self.create_timer(0.05, self.work)
        self.pub = self.create_publisher(String, "busy_done", 1)
""").replace("from rclpy.node import Node", "from rclpy.node import Node\nfrom std_msgs.msg import String")


def test_a_callback_publishing_after_sigint_shut_the_context_down_is_a_clean_stop(tmp_path, domain_id):
    """rclpy's SIGINT handler shuts the context down at once: a callback that publishes after
    it (the recorder's ack of a frame the player sent again, the tracker's boxes) met an
    invalid context, and prelabel runs on kitti_raw ended in three nodes' tracebacks."""
    returncode, stderr = _stopped_in_its_callback(PUBLISHING, tmp_path, signal.SIGINT, domain_id)
    assert returncode == 0 and "Traceback" not in stderr, stderr[-2000:]
    assert (tmp_path / "finished").exists() and (tmp_path / "closed").exists()
    assert "busy_writer: stopped in a callback" in stderr
