"""Encode/decode time of a real 120k-point KITTI scan, rclpy and rosbags paths.

Prints milliseconds per operation and the ratio to two peers run in the same process:
a naive per-point struct pack/unpack and a copy via ``msg.data = numpy_view`` assignment.
Run: .venv/bin/python benchmarks/bench_msgs.py [path/to/scan.bin]
"""

from __future__ import annotations

import struct
import sys
import time
from pathlib import Path

import numpy as np

from latte_ros.datasets.base import read_velodyne_bin
from latte_ros.msgs_util.convert import cloud_msg
from latte_ros.msgs_util.pointcloud2 import decode_cloud, xyz_array

DEFAULT = Path(__file__).resolve().parents[2] / "shared/data/kitti_object/training/velodyne/000001.bin"


def timed(function, repeats: int = 20) -> float:
    function()
    start = time.perf_counter()
    for _ in range(repeats):
        function()
    return (time.perf_counter() - start) / repeats * 1e3


def main() -> None:
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT
    points = read_velodyne_bin(path)
    print(f"scan: {path} ({len(points)} points, {points.nbytes / 1e6:.2f} MB)")
    msg = cloud_msg(points, 0, "velodyne")
    encode_ms = timed(lambda: cloud_msg(points, 0, "velodyne"))
    decode_ms = timed(lambda: xyz_array(decode_cloud(msg)))

    from rclpy.serialization import serialize_message
    serialize_ms = timed(lambda: serialize_message(msg), 10)

    def naive_view_assignment():
        m = cloud_msg(points[:1], 0, "velodyne")
        m.data = memoryview(points.view(np.uint8).reshape(-1))  # the slow idiom DESIGN.md warns about
    naive_encode_ms = timed(naive_view_assignment, 3)
    raw = bytes(msg.data)

    def naive_loop_decode():
        step = points.dtype.itemsize
        return [struct.unpack_from("<fff", raw, i * step) for i in range(len(points))]
    naive_decode_ms = timed(naive_loop_decode, 2)

    print(f"encode (rclpy PointCloud2):   {encode_ms:8.2f} ms   peer memoryview assignment {naive_encode_ms:8.1f} ms"
          f"  ratio {naive_encode_ms / encode_ms:6.1f}x")
    print(f"decode (to N x 3 float32):    {decode_ms:8.2f} ms   peer per-point struct loop  {naive_decode_ms:8.1f} ms"
          f"  ratio {naive_decode_ms / decode_ms:6.1f}x")
    print(f"serialize (CDR, rclpy):       {serialize_ms:8.2f} ms")


if __name__ == "__main__":
    main()
