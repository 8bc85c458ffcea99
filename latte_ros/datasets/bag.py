"""Bags (ROS 1 ``.bag``, ROS 2 sqlite3 or mcap) as a dataset, through rosbags' AnyReader.

The cloud topic drives the frames; an image (Image, or CompressedImage as image_transport
records it) is paired to each cloud by nearest log time within ``tolerance_s``. The camera
model comes from CameraInfo (raw images of a distorted camera are rectified to its P, see
``rectify``), the LiDAR-to-camera extrinsic from ``/tf_static``, else from ``/tf`` edges
that never move (or the ``T_cam_from_lidar`` argument). When ``/tf`` connects a world frame
(``world_frame``, else the first of ``WORLD_FRAMES`` there) to the cloud's frame, each frame
carries the LiDAR's pose at its stamp as ``extra["T_world_from_lidar"]`` (the tracker then
works in that frame). Where ``/tf`` does not, a nav_msgs/Odometry topic whose child frame
the mounts connect to the cloud's gives those poses (``odom_topic`` names one, and then
wins over ``/tf``). A bag its recorder never closed is read up to its last whole record
(see ``bag_salvage``).
"""

from __future__ import annotations

import logging
from bisect import bisect_left
from dataclasses import replace
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from latte_ros.calibration import Calibration
from latte_ros.datasets.bag_salvage import reader_paths, salvage_unclosed
from latte_ros.datasets.base import POINT_DTYPE, DatasetError, Frame
from latte_ros.datasets.transforms import TransformHistory, TransformTree, pose_matrix
from latte_ros.msgs_util.convert import decode_camera_info
from latte_ros.msgs_util.factory import stamp_to_ns
from latte_ros.msgs_util.image import rgb_from_msg
from latte_ros.msgs_util.markers import marker_array_to_boxes
from latte_ros.msgs_util.pointcloud2 import MalformedMessageError, decode_cloud
from latte_ros.rectification import Rectifier, needs_rectification

CLOUD, INFO = "sensor_msgs/msg/PointCloud2", "sensor_msgs/msg/CameraInfo"
IMAGES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")  # raw first: lossless, no decoding
LOG = logging.getLogger(__name__)
MARKERS, TF = "visualization_msgs/msg/MarkerArray", "tf2_msgs/msg/TFMessage"
ODOMETRY = "nav_msgs/msg/Odometry"
WORLD_FRAMES = ("odom", "map", "world")  # odometry first: smooth, where a map frame may jump
PACKET_TYPE_WORDS = ("packet", "scan_msgs", "velodynescan", "udpframe", "custommsg")  # drivers' raw LiDAR data


def _open_reader(path: Path):
    from rosbags.highlevel import AnyReader

    if not path.exists():
        raise DatasetError(f"bag not found: {path}")
    try:
        reader = AnyReader(reader_paths(path))
        salvage_unclosed(reader)
        reader.open()
    except Exception as error:  # rosbags raises several reader errors; all mean "unreadable bag"
        raise DatasetError(f"{path}: cannot open bag ({type(error).__name__}: {error})") from None
    return reader


def _pick(connections: list, topic: str | None, msgtype: str | tuple[str, ...], path: Path, required: bool) -> Any:
    """The connection of ``topic``, or else of the busiest topic of ``msgtype`` (of a tuple of
    types, an earlier type wins a tie)."""
    msgtypes = (msgtype,) if isinstance(msgtype, str) else msgtype
    if topic:
        matches = [c for c in connections if c.topic == topic]
        if not matches:
            raise DatasetError(f"{path}: no topic {topic!r} (topics: {sorted({c.topic for c in connections})})")
        if matches[0].msgtype not in msgtypes:
            raise DatasetError(f"{path}: topic {topic!r} is {matches[0].msgtype}, expected {' or '.join(msgtypes)}")
        return matches[0]
    candidates = sorted((c for c in connections if c.msgtype in msgtypes),
                        key=lambda c: (-c.msgcount, msgtypes.index(c.msgtype)))
    if not candidates and required:
        raise DatasetError(f"{path}: no {' or '.join(msgtypes)} topic "
                           f"(topics: {sorted({c.topic for c in connections})}){_packets_hint(connections)}")
    return candidates[0] if candidates else None


def _odometry_poses(reader, connection) -> tuple[tuple[str, str] | None, list[int], list[np.ndarray]]:
    """((frame, child frame) or None where its messages name several, stamps, T_frame_from_child)."""
    edges, stamps, poses = set(), [], []
    for _, _, raw in reader.messages(connections=[connection]):
        msg = reader.deserialize(raw, connection.msgtype)
        edges.add((msg.header.frame_id.lstrip("/"), msg.child_frame_id.lstrip("/")))
        try:
            poses.append(pose_matrix(msg.pose.pose))
        except ValueError:  # an invalid quaternion: that message alone is left out
            continue
        stamps.append(stamp_to_ns(msg.header.stamp))
    return (edges.pop() if len(edges) == 1 else None), stamps, poses


def _odometry_problem(edge: tuple[str, str] | None, count: int) -> str:
    if count == 0:
        return "no message with a valid pose"
    if edge is None:
        return "its messages name several frames"
    parent, child = edge
    if not parent or not child:
        return f"frame {parent!r} -> child frame {child!r}: both must be named"
    return ""


def _packets_hint(connections: list) -> str:
    """What to do when a bag holds a LiDAR driver's raw packets instead of its clouds."""
    packets = sorted({f"{c.msgtype} on {c.topic}" for c in connections
                      if any(word in c.msgtype.lower() for word in PACKET_TYPE_WORDS)})
    if not packets:
        return ""
    return (f"; it holds LiDAR packets ({', '.join(packets)}), not clouds: replay it through the driver's "
            "point cloud conversion (e.g. velodyne_pointcloud's transform node) and record the PointCloud2 it "
            "publishes, then pre-label that bag")


def _pick_lidar(reader, connections: list, path: Path) -> Any:
    """The PointCloud2 topic whose first message holds the most points: a LiDAR beside
    radars or detections publishing more, smaller clouds (ties: the one with more messages)."""
    candidates = [c for c in connections if c.msgtype == CLOUD]
    if len(candidates) <= 1:
        return _pick(connections, None, CLOUD, path, required=True)

    def first_cloud_points(connection) -> int:
        for _, _, raw in reader.messages(connections=[connection]):
            cloud = reader.deserialize(raw, connection.msgtype)
            return int(cloud.width) * int(cloud.height)
        return 0

    return max(candidates, key=lambda c: (first_cloud_points(c), c.msgcount))


class Bag:
    sequential = True

    def __init__(self, path: str | Path, points_topic: str | None = None, image_topic: str | None = None,
                 camera_info_topic: str | None = None, gt_topic: str | None = None, tolerance_s: float = 0.05,
                 T_cam_from_lidar: np.ndarray | None = None, skip_nans: bool = True,
                 world_frame: str | None = None, rectify: str = "auto", odom_topic: str | None = None) -> None:
        """``rectify``: "auto" remaps a distorted camera's images to its P unless the image
        topic's name says they are rectified already ("rect"); "yes"; "no". ``odom_topic``: a
        nav_msgs/Odometry topic to take the poses from (default: ``/tf``, else the Odometry
        topic that connects to the cloud's frame)."""
        self.path = Path(path)
        if rectify not in ("auto", "yes", "no"):
            raise ValueError(f"rectify must be auto, yes or no, got {rectify!r}")
        self.rectify = rectify
        self.world_frame_param = world_frame
        self.tolerance_ns = int(tolerance_s * 1e9)
        self.skip_nans = skip_nans
        reader = _open_reader(self.path)
        try:
            connections = list(reader.connections)
            self.cloud_conn = _pick(connections, points_topic, CLOUD, self.path, required=True) if points_topic \
                else _pick_lidar(reader, connections, self.path)
            self.image_conn = _pick(connections, image_topic, IMAGES, self.path, required=False)
            self.info_conn = _pick(connections, camera_info_topic, INFO, self.path, required=False)
            gt_default = next((c.topic for c in connections if c.msgtype == MARKERS and "gt" in c.topic), None)
            self.gt_conn = _pick(connections, gt_topic or gt_default, MARKERS, self.path, False) \
                if (gt_topic or gt_default) else None
            self._index(reader, connections, T_cam_from_lidar, odom_topic)
        except DatasetError:
            raise
        except Exception as error:
            raise DatasetError(f"{self.path}: cannot index bag ({type(error).__name__}: {error})") from None
        finally:
            reader.close()
        self.name = f"bag:{self.path} ({self.cloud_conn.topic})"
        self.has_gt = self.gt_conn is not None

    def _index(self, reader, connections: list, T_cam_from_lidar: np.ndarray | None,
               odom_topic: str | None) -> None:
        wanted = [c for c in (self.cloud_conn, self.image_conn) if c is not None]
        self.cloud_times, self.image_times = [], []
        for connection, timestamp, _ in reader.messages(connections=wanted):
            (self.cloud_times if connection.topic == self.cloud_conn.topic else self.image_times).append(timestamp)
        self.camera_model = None
        self.camera_frame = ""
        if self.info_conn is not None:
            for connection, _, raw in reader.messages(connections=[self.info_conn]):
                info = reader.deserialize(raw, connection.msgtype)
                self.camera_model, self.camera_frame = decode_camera_info(info), info.header.frame_id
                break
        self.rectifier = self._rectifier()
        tree = TransformTree()
        tf_static = [c for c in connections if c.msgtype == TF and c.topic == "/tf_static"]
        for connection, _, raw in (reader.messages(connections=tf_static) if tf_static else ()):
            tree.add_messages(reader.deserialize(raw, connection.msgtype).transforms)
        tf = [c for c in connections if c.msgtype == TF and c.topic == "/tf"]
        self.history = TransformHistory(tree)
        for connection, _, raw in reader.messages(connections=tf) if tf else ():
            self.history.add_messages(reader.deserialize(raw, connection.msgtype).transforms)
        # older recordings publish fixed sensor mounts on /tf: an edge that never moves there
        # fills what /tf_static lacks (a static edge is never replaced)
        for (parent, child), T_parent_from_child in self.history.fixed_edges().items():
            if not tree.has_edge(parent, child):
                tree.add(parent, child, T_parent_from_child)
        self.world_frame = self.world_frame_param or next(
            (f for f in WORLD_FRAMES if f in self.history.frames), "")
        self.odometry_topic = ""
        first = self._first_cloud_header(reader)
        if first is not None and (odom_topic or not self._pose_at(first)):
            self._take_odometry(reader, connections, odom_topic, first)
        self.has_poses = first is not None and self._pose_at(first)
        self.tree = tree
        self.T_cam_from_lidar_param = T_cam_from_lidar

    def _rectifier(self) -> Rectifier | None:
        model = self.camera_model
        if model is None or self.image_conn is None or self.rectify == "no" or not needs_rectification(model) \
                or (self.rectify == "auto" and "rect" in self.image_conn.topic):
            return None
        try:
            rectifier = Rectifier(model)
        except ValueError as error:
            LOG.warning("%s: images on %s are left as recorded: %s", self.path, self.image_conn.topic, error)
            return None
        LOG.info("%s: images on %s are raw (%s distortion): rectified to the camera info's P", self.path,
                 self.image_conn.topic, model.distortion_model)
        return rectifier

    def _first_cloud_header(self, reader) -> Any | None:
        for connection, _, raw in reader.messages(connections=[self.cloud_conn]):
            return reader.deserialize(raw, connection.msgtype).header
        return None

    def _pose_at(self, header: Any, world_frame: str | None = None) -> bool:
        """Whether the world frame is connected to the cloud's frame at the cloud's stamp."""
        world_frame = world_frame or self.world_frame
        return bool(world_frame) and self.history.lookup(world_frame, header.frame_id,
                                                         stamp_to_ns(header.stamp)) is not None

    def _take_odometry(self, reader, connections: list, topic: str | None, first_cloud: Any) -> None:
        """The LiDAR's poses from a nav_msgs/Odometry topic (``topic``, else the one with the
        most messages that connects to the cloud's frame): its poses become the moving edge
        from its frame to its child frame, which the mounts link to the cloud's."""
        candidates = [_pick(connections, topic, ODOMETRY, self.path, required=True)] if topic else sorted(
            (c for c in connections if c.msgtype == ODOMETRY), key=lambda c: -c.msgcount)
        for connection in candidates:
            edge, stamps, poses = _odometry_poses(reader, connection)
            problem = _odometry_problem(edge, len(stamps))
            if not problem:
                parent, child = edge
                replaced = self.history.series.get(edge)
                self.history.set_edge(parent, child, stamps, poses)
                world_frame = self.world_frame_param or parent
                if self._pose_at(first_cloud, world_frame):
                    self.world_frame, self.odometry_topic = world_frame, connection.topic
                    LOG.info("%s: the LiDAR's poses from %s (%s -> %s, %d messages)", self.path, connection.topic,
                             parent, child, len(stamps))
                    return
                if replaced is None:
                    self.history.drop_edge(parent, child)
                else:
                    self.history.set_edge(parent, child, *replaced)
                problem = (f"{parent} -> {child}, and no mount in /tf_static or /tf connects {child} to the "
                           f"cloud's frame {first_cloud.frame_id!r}" if world_frame == parent else
                           f"{parent} -> {child}, not connected to world frame {world_frame!r}")
            message = f"{self.path}: odometry on {connection.topic} not used: {problem}"
            if topic:
                raise DatasetError(message)
            LOG.warning("%s", message)

    def _calibration(self, lidar_frame: str) -> Calibration | None:
        if self.camera_model is None:
            return None
        T = self.T_cam_from_lidar_param
        if T is None:
            T = self.tree.lookup(self.camera_frame, lidar_frame)
        if T is None:
            return None
        return Calibration.from_camera(self.camera_model.P, T, (self.camera_model.width, self.camera_model.height),
                                       self.camera_model.R)

    def _paired_image_index(self, cloud_time: int) -> int | None:
        if not self.image_times:
            return None
        i = bisect_left(self.image_times, cloud_time)
        best = min((j for j in (i - 1, i) if 0 <= j < len(self.image_times)),
                   key=lambda j: abs(self.image_times[j] - cloud_time))
        return best if abs(self.image_times[best] - cloud_time) <= self.tolerance_ns else None

    def __len__(self) -> int:
        return len(self.cloud_times)

    def __iter__(self) -> Iterator[Frame]:
        reader = _open_reader(self.path)
        try:
            yield from self._frames(reader)
        finally:
            reader.close()

    def points_at(self, indices) -> dict[int, np.ndarray]:
        """The clouds (structured points) of the frames ``indices``, reading no images; a cloud
        that cannot be decoded, or lies past where a truncated bag can be read, is left out."""
        wanted = set(indices)
        out: dict[int, np.ndarray] = {}
        if not wanted:
            return out
        reader = _open_reader(self.path)
        try:
            clouds = [c for c in reader.connections if c.topic == self.cloud_conn.topic]
            for index, (connection, _, raw) in enumerate(reader.messages(connections=clouds)):
                if index in wanted:
                    try:
                        out[index] = np.array(decode_cloud(reader.deserialize(raw, connection.msgtype),
                                                           skip_nans=self.skip_nans))
                    except MalformedMessageError:
                        pass
                    if index >= max(wanted):
                        break
        except Exception as error:  # rosbags raises several reader errors; the rest of the bag is lost
            LOG.warning("%s: clouds unreadable after %d of the %d asked for (%s: %s)", self.path, len(out),
                        len(wanted), type(error).__name__, error)
        finally:
            reader.close()
        return out

    def _frames(self, reader) -> Iterator[Frame]:
        pairing = [self._paired_image_index(t) for t in self.cloud_times]
        needed = {j for j in pairing if j is not None}
        images: dict[int, np.ndarray] = {}
        gt_by_stamp: dict[int, list] = {}
        pending: list[tuple[int, Any]] = []
        cloud_index = image_index = 0
        topics = {c.topic for c in (self.cloud_conn, self.image_conn, self.gt_conn) if c is not None}
        image_topic = self.image_conn.topic if self.image_conn else None
        gt_topic = self.gt_conn.topic if self.gt_conn else None
        try:
            for connection, _, raw in reader.messages(connections=[c for c in reader.connections if c.topic in topics]):
                if connection.topic == image_topic:
                    if image_index in needed:
                        images[image_index] = self._image(reader.deserialize(raw, connection.msgtype), image_index)
                    image_index += 1
                elif connection.topic == gt_topic:
                    msg = reader.deserialize(raw, connection.msgtype)
                    boxes = marker_array_to_boxes(msg)
                    stamp = boxes[0].stamp_ns if boxes else None
                    if stamp is not None:
                        gt_by_stamp[stamp] = boxes
                else:
                    pending.append((cloud_index, reader.deserialize(raw, connection.msgtype)))
                    cloud_index += 1
                while pending and (pairing[pending[0][0]] is None or pairing[pending[0][0]] in images):
                    yield self._frame(*pending.pop(0), images, pairing, gt_by_stamp)
        except DatasetError:
            raise
        except Exception as error:
            raise DatasetError(f"{self.path}: cannot read message after frame {cloud_index} "
                               f"({type(error).__name__}: {error}); the bag may be truncated") from None
        for item in pending:  # images that never arrived (truncated or missing)
            pairing[item[0]] = None
            yield self._frame(*item, images, pairing, gt_by_stamp)

    def _image(self, msg: Any, index: int) -> np.ndarray | None:
        """RGB of an image message; a bad one is logged and its frames go without (never lost)."""
        try:
            rgb = rgb_from_msg(msg)
            return self.rectifier(rgb) if self.rectifier is not None else rgb
        except (MalformedMessageError, ValueError) as error:
            LOG.warning("%s: topic %s image %d skipped: %s", self.path, self.image_conn.topic, index, error)
            return None

    def _frame(self, index: int, msg: Any, images: dict, pairing: list, gt_by_stamp: dict) -> Frame:
        stamp = stamp_to_ns(msg.header.stamp)
        try:
            points, error = decode_cloud(msg, skip_nans=self.skip_nans), ""
        except MalformedMessageError as malformed:
            points = np.zeros(0, dtype=POINT_DTYPE)
            error = f"{self.path}: topic {self.cloud_conn.topic} message {index}: {malformed}"
            LOG.warning("frame %d unreadable: %s", index, error)
        image = images.get(pairing[index]) if pairing[index] is not None else None
        for stale in [j for j in images if pairing[index] is not None and j < pairing[index]]:
            del images[stale]
        lidar_frame = msg.header.frame_id
        gt = gt_by_stamp.pop(stamp, [])
        T_world_from_lidar = self.history.lookup(self.world_frame, lidar_frame, stamp) if self.world_frame else None
        return Frame(index=index, stamp_ns=stamp, points=np.array(points), image=image,
                     calib=self._calibration(lidar_frame) if image is not None else None,
                     gt=[replace(r, frame=index, source="gt") for r in gt],
                     lidar_frame=lidar_frame, camera_frame=self.camera_frame, error=error,
                     extra={} if T_world_from_lidar is None else {"T_world_from_lidar": T_world_from_lidar})
