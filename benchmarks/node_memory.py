"""Peak resident memory and CPU time of the graph's node processes, sampled from /proc while a
run goes.

Each node runs as ``latte-ros-<node>`` (its console script); a process's VmHWM is its peak
RSS so far, so the last sample before it exits holds its peak within the sampling period, and
its utime + stime the CPU it has used (start-up included), up to a sampling period short.
The peer is a bare rclpy process (rclpy and one node, nothing else): what the ROS runtime
itself costs each process.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

PROC = Path("/proc")
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
BARE_NODE = ("import rclpy, time; rclpy.init(); node = rclpy.create_node('bare_peer'); time.sleep(0.5); "
             "print(next(l for l in open('/proc/self/status') if l.startswith('VmHWM')).split()[1])")


def peak_kib(status_text: str) -> int | None:
    """VmHWM (KiB) of a /proc/PID/status text."""
    line = next((line for line in status_text.splitlines() if line.startswith("VmHWM:")), None)
    return int(line.split()[1]) if line else None


def cpu_seconds(stat_text: str) -> float:
    """utime + stime (s) of a /proc/PID/stat text (the fields after the command's parenthesis)."""
    fields = stat_text.rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def _node_name(cmdline: bytes) -> str | None:
    for word in cmdline.split(b"\0")[:3]:
        name = Path(word.decode(errors="replace")).name
        if name.startswith("latte-ros-"):
            return name.removeprefix("latte-ros-")
    return None


class NodeMemory:
    """Samples every ``period_s`` until stopped: node name -> peak RSS (KiB), and -> CPU
    seconds used."""

    def __init__(self, period_s: float = 0.2) -> None:
        self.period_s, self.peaks, self.cpu_s = period_s, {}, {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> "NodeMemory":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.sample()

    def sample(self) -> None:
        for pid in PROC.glob("[0-9]*"):
            try:
                name = _node_name((pid / "cmdline").read_bytes())
                peak = peak_kib((pid / "status").read_text()) if name else None
                cpu = cpu_seconds((pid / "stat").read_text()) if name else None
            except OSError:  # the process ended between the listing and the read
                continue
            if peak:
                self.peaks[name] = max(self.peaks.get(name, 0), peak)
            if cpu is not None:
                self.cpu_s[name] = max(self.cpu_s.get(name, 0.0), cpu)


def bare_rclpy_kib() -> int:
    """Peak RSS (KiB) of a process that only starts rclpy and one node."""
    return int(subprocess.run([sys.executable, "-c", BARE_NODE], capture_output=True, text=True,
                              check=True).stdout.strip())
