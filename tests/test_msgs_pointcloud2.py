import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latte_ros.msgs_util.convert import cloud_msg
from latte_ros.msgs_util.factory import RCLPY, RosbagsFactory
from latte_ros.msgs_util.pointcloud2 import (
    DATATYPES, MalformedMessageError, decode_cloud, make_xyz_points, xyz_array,
)


def _rosbags_factory():
    from rosbags.typesys import Stores, get_typestore
    return RosbagsFactory(get_typestore(Stores.ROS2_JAZZY))


def _random_cloud(rng, n):
    return make_xyz_points(rng.normal(size=(n, 3)).astype(np.float32),
                           intensity=rng.uniform(size=n).astype(np.float32),
                           ring=rng.integers(0, 64, n).astype(np.uint16),
                           t=rng.uniform(size=n).astype(np.float64))


@pytest.mark.parametrize("factory", [RCLPY, "rosbags"])
def test_round_trip_keeps_every_field(factory):
    factory = _rosbags_factory() if factory == "rosbags" else factory
    points = _random_cloud(np.random.default_rng(0), 1000)
    msg = cloud_msg(points, 1_500_000_000_123, "velodyne", factory)
    assert msg.width == 1000 and msg.height == 1 and msg.point_step == points.dtype.itemsize
    assert msg.header.frame_id == "velodyne" and msg.header.stamp.nanosec == 123
    decoded = decode_cloud(msg)
    assert decoded.dtype.names == points.dtype.names
    for name in points.dtype.names:
        assert np.array_equal(decoded[name], points[name])


def test_rclpy_message_survives_serialization():
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    points = _random_cloud(np.random.default_rng(1), 500)
    msg = deserialize_message(serialize_message(cloud_msg(points, 5, "lidar")), PointCloud2)
    assert np.array_equal(decode_cloud(msg)["ring"], points["ring"])


@st.composite
def layouts(draw):
    """Random field sets: any datatype and count, random order, gaps and tail padding."""
    names = draw(st.lists(st.sampled_from(["a", "b", "c", "d", "e", "f"]), min_size=0, max_size=4, unique=True))
    names = ["x", "y", "z"] + names
    order = draw(st.permutations(names))
    offset, fields = 0, []
    for name in order:
        code = 7 if name in "xyz" else draw(st.sampled_from(sorted(DATATYPES)))
        count = 1 if name in "xyz" else draw(st.integers(1, 3))
        offset += draw(st.integers(0, 3))  # padding before the field
        fields.append((name, offset, code, count))
        offset += DATATYPES[code].itemsize * count
    point_step = offset + draw(st.integers(0, 8))
    return fields, point_step, draw(st.booleans()), draw(st.integers(0, 40)), draw(st.integers(1, 3))


class _Field:
    def __init__(self, name, offset, datatype, count):
        self.name, self.offset, self.datatype, self.count = name, offset, datatype, count


class _Cloud:
    """A PointCloud2-shaped object built byte by byte, independent of the encoder under test."""

    def __init__(self, fields, point_step, big, width, height, values, row_pad=0):
        self.fields = [_Field(*f) for f in fields]
        self.point_step, self.is_bigendian, self.width, self.height = point_step, big, width, height
        self.row_step = point_step * width + row_pad
        buffer = bytearray(self.row_step * height)
        order = ">" if big else "<"
        for row in range(height):
            for col in range(width):
                base = row * self.row_step + col * point_step
                for (name, offset, code, count) in fields:
                    dtype = DATATYPES[code].newbyteorder(order)
                    chunk = np.asarray(values[name][row * width + col], dtype=dtype).tobytes()
                    buffer[base + offset: base + offset + dtype.itemsize * count] = chunk
        self.data = bytes(buffer)


@settings(max_examples=60, deadline=None)
@given(layouts(), st.integers(0, 2 ** 32 - 1), st.integers(0, 5))
def test_decode_random_layouts(layout, seed, row_pad):
    fields, point_step, big, width, height = layout
    rng = np.random.default_rng(seed)
    n = width * height
    values = {}
    for name, _, code, count in fields:
        dtype = DATATYPES[code]
        if dtype.kind == "f":
            raw = rng.normal(size=(n, count)) * 100
        else:
            info = np.iinfo(dtype)
            raw = rng.integers(info.min, info.max, size=(n, count), endpoint=True)
        values[name] = raw.astype(dtype).reshape(n) if count == 1 else raw.astype(dtype)
    cloud = _Cloud(fields, point_step, big, width, height, values, row_pad)
    decoded = decode_cloud(cloud)
    assert decoded.shape == (n,)
    for name, _, _, _ in fields:
        assert np.array_equal(decoded[name].reshape(values[name].shape), values[name])
    if n:
        # and re-encoding the decoded array is lossless
        again = decode_cloud(cloud_msg(decoded, 0, "f"))
        for name, *_ in fields:
            assert np.array_equal(again[name], decoded[name])


def test_organized_cloud_with_nans():
    points = make_xyz_points(np.arange(24, dtype=np.float32).reshape(8, 3))
    points["x"][[1, 5]] = np.nan
    msg = cloud_msg(points, 0, "lidar", organized_shape=(2, 4))
    assert msg.height == 2 and msg.width == 4 and msg.is_dense is False
    organized = decode_cloud(msg, keep_organized=True)
    assert organized.shape == (2, 4) and np.isnan(organized["x"][1, 1])
    dense = decode_cloud(msg, skip_nans=True)
    assert len(dense) == 6 and np.all(np.isfinite(xyz_array(dense)))


def test_malformed_clouds_get_clear_errors():
    points = make_xyz_points(np.zeros((10, 3), dtype=np.float32))
    msg = cloud_msg(points, 0, "lidar")
    msg.data = msg.data[:-4]
    with pytest.raises(MalformedMessageError, match="bytes"):
        decode_cloud(msg)
    msg = cloud_msg(points, 0, "lidar")
    msg.fields[1].datatype = 42
    with pytest.raises(MalformedMessageError, match="unknown PointField datatype 42"):
        decode_cloud(msg)
    msg = cloud_msg(points, 0, "lidar")
    msg.fields[1].offset = 2
    with pytest.raises(MalformedMessageError, match="overlap"):
        decode_cloud(msg)
    msg = cloud_msg(points, 0, "lidar")
    msg.fields[2].offset = 10
    with pytest.raises(MalformedMessageError, match="does not fit"):
        decode_cloud(msg)
    with pytest.raises(MalformedMessageError, match="no z"):
        xyz_array(np.zeros(3, dtype=[("x", "f4"), ("y", "f4")]))


def test_empty_cloud_round_trips():
    empty = make_xyz_points(np.zeros((0, 3), dtype=np.float32))
    decoded = decode_cloud(cloud_msg(empty, 0, "lidar"))
    assert len(decoded) == 0 and decoded.dtype.names == ("x", "y", "z")
