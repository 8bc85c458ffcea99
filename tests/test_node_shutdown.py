"""A node whose middleware teardown hangs still exits, once it has closed all it owns."""

from __future__ import annotations

import subprocess
import sys
import time

HANGING = """
import time, rclpy
from latte_ros.nodes import common
rclpy.ok = lambda: True
rclpy.shutdown = lambda: time.sleep(60)   # what a stuck DDS teardown looks like from here
common._shutdown_or_exit(timeout_s=1.0)
print("not reached")
"""


def test_a_hanging_middleware_shutdown_ends_in_a_plain_exit():
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-c", HANGING], capture_output=True, text=True, timeout=30)
    assert time.monotonic() - start < 15
    assert done.returncode == 0 and "not reached" not in done.stdout
    assert "shutdown took over 1 s: exiting without it" in done.stderr


def test_a_quick_shutdown_is_left_alone():
    quick = HANGING.replace("time.sleep(60)", "None").replace('print("not reached")', 'print("went on")')
    done = subprocess.run([sys.executable, "-c", quick], capture_output=True, text=True, timeout=30)
    assert done.returncode == 0 and "went on" in done.stdout and not done.stderr.strip()
