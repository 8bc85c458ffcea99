"""Shared fixtures: the real data in ../shared (skipped cleanly when absent), isolated ROS
contexts with their own domain id, small synthetic sequences."""

from __future__ import annotations

import fcntl
import itertools
import os
import random
import tempfile
from pathlib import Path

import numpy as np
import pytest

SHARED = Path(os.environ.get("LATTE_SHARED", Path(__file__).resolve().parents[2] / "shared"))
DATA = SHARED / "data"
MODELS = SHARED / "models"

_domain_ids = itertools.count(random.Random(os.getpid()).randrange(1, 150))


def shared_path(*parts: str) -> Path:
    path = DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real data not available: {path} (../shared is absent on this machine)")
    return path


def box_surface(centre_xy, size_lwh, bottom_z: float, step_m: float = 0.08) -> np.ndarray:
    """Points on the two faces and the top of an upright box that face a sensor at the origin."""
    (cx, cy), (length, width, height) = centre_xy, size_lwh
    near_x, near_y = cx - np.sign(cx) * length / 2, cy - np.sign(cy) * width / 2
    xs, ys, zs = (np.arange(-s / 2, s / 2 + 1e-9, step_m) for s in (length, width, height))
    face_x = np.array([(near_x, cy + y, bottom_z + height / 2 + z) for y in ys for z in zs])
    face_y = np.array([(cx + x, near_y, bottom_z + height / 2 + z) for x in xs for z in zs])
    top = np.array([(cx + x, cy + y, bottom_z + height) for x in xs for y in ys])
    return np.vstack([face_x, face_y, top])


def rewrite_bag(source, target, edit) -> None:
    """Copy a ROS 2 mcap bag; ``edit(topic, msgtype, msg, count)`` returns (topic, msg) to
    write, ``count`` numbering the messages of that topic."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(source) as reader, Writer(target, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        out, counts = {}, {}
        for connection, stamp, raw in reader.messages():
            count = counts[connection.topic] = counts.get(connection.topic, -1) + 1
            topic, msg = edit(connection.topic, connection.msgtype, store.deserialize_cdr(raw, connection.msgtype),
                              count)
            if topic not in out:
                out[topic] = writer.add_connection(topic, connection.msgtype, typestore=store)
            writer.write(out[topic], stamp, store.serialize_cdr(msg, connection.msgtype))


def cut_cloud(number: int):
    """A ``rewrite_bag`` edit: cloud ``number``'s data cut short (a malformed PointCloud2)."""
    def edit(topic, msgtype, msg, count):
        if msgtype == "sensor_msgs/msg/PointCloud2" and count == number:
            msg.data = msg.data[:-7]
        return topic, msg
    return edit


def distorted_view(image, K, D):
    """What a lens with distortion D shows of a scene whose undistorted view is ``image``."""
    import cv2
    import numpy as np

    height, width = image.shape[:2]
    u, v = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    raw = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    ideal = cv2.undistortPoints(raw, K, D, P=K).reshape(height, width, 2)
    return cv2.remap(image, ideal[..., 0], ideal[..., 1], cv2.INTER_LINEAR)


DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "latte_ros_test_domains"


def next_domain_id() -> tuple[int, object]:
    """(a ROS domain id no other test uses, its lock): ids 1..200 (0..232 are valid) are taken
    in turn, skipping those another test run on this machine holds, so two suites run at once
    (two CI jobs, or a developer's and CI's) never see each other's nodes."""
    DOMAIN_LOCKS.mkdir(exist_ok=True)
    for _ in range(200):
        candidate = 1 + (next(_domain_ids) % 200)
        lock = open(DOMAIN_LOCKS / f"{candidate}.lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        return candidate, lock
    raise RuntimeError(f"every ROS domain id 1..200 is held by other test runs ({DOMAIN_LOCKS})")


@pytest.fixture
def domain_id():
    candidate, lock = next_domain_id()
    yield candidate
    lock.close()  # releases the id


@pytest.fixture
def ros_context(domain_id):
    """An isolated rclpy context on its own domain; shut down after the test."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    yield context
    if context.ok():
        rclpy.shutdown(context=context)


@pytest.fixture(scope="session")
def small_synthetic():
    from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig

    return Synthetic(SyntheticConfig(frames=4, azimuth_steps=900, seed=3))


def detector_fusion(frame, model):
    """A real frame through ground removal, ``model`` and fusion as the pipeline runs them:
    (the non-ground points, their PointLabels, the proposals)."""
    import numpy as np

    from latte_ros.fusion import FusionConfig, label_points, project, proposals
    from latte_ros.ground import ground_under, segment_ground
    from latte_ros.msgs_util.pointcloud2 import xyz_array

    points = xyz_array(frame.points, np.float64)
    points = points[np.all(np.isfinite(points), axis=1)]
    ground = segment_ground(points)
    nonground = points[~ground.ground]
    under = ground_under(nonground, ground.heights_m[~ground.ground].astype(np.float32))
    height, width = frame.image.shape[:2]
    labels = label_points(nonground, model(frame.image), project(nonground, frame.calib, width, height))
    return nonground, labels, proposals(nonground, labels, None, 0, FusionConfig(), under)


@pytest.fixture(scope="session")
def yolox():
    from latte_ros.segmentation import open_model

    path = MODELS / "yolox_nano" / "yolox_nano.onnx"
    if not path.is_file():
        pytest.skip(f"model not available: {path}")
    return open_model(str(path))
