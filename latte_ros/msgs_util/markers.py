"""MarkerArray <-> label records: the box encoding of DESIGN.md.

A box is a CUBE marker (ns = class, id = track or instance id, pose = centre and yaw,
scale = l/w/h, colour by class, stamp = its frame). A TEXT_VIEW_FACING marker in namespace
``<class>/text`` beside it shows class, id and score. The CUBE's own ``text`` field (ignored
by viewers) carries ``score=..;source=..;frame=..`` (and ``points=..`` when the box was fitted
to that many points, ``lidar_only=1`` and ``moving_only=1`` for the LiDAR's own proposals) so
decoding never depends on the text marker.
A DELETEALL marker leads each array so viewers drop the previous frame's boxes.
"""

from __future__ import annotations

import math
from typing import Any, Iterable

from latte_ros.geometry import Box3D
from latte_ros.labels import LabelRecord
from latte_ros.msgs_util.factory import RCLPY, MessageFactory, header, stamp_to_ns

CUBE, TEXT_VIEW_FACING = 1, 9
ADD, DELETEALL = 0, 3
TEXT_SUFFIX = "/text"
# a proposal only its motion will confirm (a person-sized cluster: or a pole) is this much as opaque
TENTATIVE_ALPHA_SHARE = 0.4

CLASS_COLOURS: dict[str, tuple[float, float, float]] = {
    "Car": (0.1, 0.6, 1.0), "Van": (0.2, 0.9, 0.9), "Truck": (0.6, 0.3, 1.0),
    "Pedestrian": (1.0, 0.3, 0.2), "Cyclist": (1.0, 0.8, 0.1), "Misc": (0.7, 0.7, 0.7),
}


def class_colour(cls: str) -> tuple[float, float, float]:
    if cls in CLASS_COLOURS:
        return CLASS_COLOURS[cls]
    hashed = sum(ord(c) * 31 ** i for i, c in enumerate(cls)) % 360
    return _hue_to_rgb(hashed / 360.0)


def _hue_to_rgb(hue: float) -> tuple[float, float, float]:
    k = [(n + hue * 6) % 6 for n in (5, 3, 1)]
    return tuple(1 - max(0.0, min(x, 4 - x, 1.0)) for x in k)  # type: ignore[return-value]


def _pose(factory: MessageFactory, center: tuple[float, float, float], yaw: float) -> Any:
    return factory.new("geometry_msgs/msg/Pose",
                       position=factory.new("geometry_msgs/msg/Point", x=center[0], y=center[1], z=center[2]),
                       orientation=factory.new("geometry_msgs/msg/Quaternion", x=0.0, y=0.0,
                                               z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw)))


def box_marker(record: LabelRecord, stamp_ns: int, frame_id: str, factory: MessageFactory = RCLPY,
               alpha: float = 0.5) -> Any:
    box = record.box
    r, g, b = class_colour(record.cls)
    if record.extra.get("moving_only"):
        alpha *= TENTATIVE_ALPHA_SHARE  # only its motion will tell it from a pole: drawn faint
    return factory.new(
        "visualization_msgs/msg/Marker", header=header(factory, stamp_ns, frame_id), ns=record.cls,
        id=int(record.track_id), type=CUBE, action=ADD, pose=_pose(factory, box.center, box.yaw),
        scale=factory.new("geometry_msgs/msg/Vector3", x=box.size[0], y=box.size[1], z=box.size[2]),
        color=factory.new("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=alpha),
        text=f"score={record.score:.6g};source={record.source};frame={record.frame}"
             + (f";points={int(record.extra['num_points'])}" if "num_points" in record.extra else "")
             + (";visible={:.3f},{:.3f}".format(*record.extra["visible_lw"]) if "visible_lw" in record.extra else "")
             + (f";measured_by={record.extra['measured_by']}" if "measured_by" in record.extra else "")
             + (f";hits={int(record.extra['hits'])}" if "hits" in record.extra else "")
             + (";lidar_only=1" if record.extra.get("lidar_only") else "")
             + (";moving_only=1" if record.extra.get("moving_only") else ""))


def text_marker(record: LabelRecord, stamp_ns: int, frame_id: str, factory: MessageFactory = RCLPY) -> Any:
    box = record.box
    top = (box.center[0], box.center[1], box.center[2] + 0.5 * box.size[2] + 0.4)
    return factory.new(
        "visualization_msgs/msg/Marker", header=header(factory, stamp_ns, frame_id), ns=record.cls + TEXT_SUFFIX,
        id=int(record.track_id), type=TEXT_VIEW_FACING, action=ADD, pose=_pose(factory, top, 0.0),
        scale=factory.new("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.6),
        color=factory.new("std_msgs/msg/ColorRGBA", r=1.0, g=1.0, b=1.0, a=1.0),
        text=f"{record.cls} {record.track_id} {record.score:.2f}")


def boxes_to_marker_array(records: Iterable[LabelRecord], stamp_ns: int, frame_id: str,
                          factory: MessageFactory = RCLPY, with_text: bool = True) -> Any:
    markers = [factory.new("visualization_msgs/msg/Marker", header=header(factory, stamp_ns, frame_id),
                           action=DELETEALL)]
    for record in records:
        if record.box is None:
            continue
        markers.append(box_marker(record, stamp_ns, frame_id, factory))
        if with_text:
            markers.append(text_marker(record, stamp_ns, frame_id, factory))
    return factory.new("visualization_msgs/msg/MarkerArray", markers=markers)


def _parse_text(text: str) -> dict[str, str]:
    pairs = (item.split("=", 1) for item in text.split(";") if "=" in item)
    return {key: value for key, value in pairs}


def marker_to_record(marker: Any, frame: int = -1) -> LabelRecord:
    q = marker.pose.orientation
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    p = marker.pose.position
    box = Box3D((p.x, p.y, p.z), (marker.scale.x, marker.scale.y, marker.scale.z), yaw, marker.header.frame_id)
    meta = _parse_text(str(marker.text))
    extra = {"num_points": int(meta["points"])} if "points" in meta else {}
    if "visible" in meta:
        extra["visible_lw"] = [float(v) for v in meta["visible"].split(",")[:2]]
    if "measured_by" in meta:
        extra["measured_by"] = meta["measured_by"]
    if "hits" in meta:  # a track's measurements so far, those before it was reported too (backfill)
        extra["hits"] = int(meta["hits"])
    if meta.get("lidar_only") == "1":  # proposed by the LiDAR alone, no image looked (lidar_proposals)
        extra["lidar_only"] = True
    if meta.get("moving_only") == "1":  # a person-sized cluster: a track of it is reported once it moves
        extra["moving_only"] = True
    return LabelRecord(frame=int(meta.get("frame", frame)), cls=str(marker.ns), box=box, track_id=int(marker.id),
                       score=float(meta.get("score", 1.0)), source=meta.get("source", "manual"),
                       stamp_ns=stamp_to_ns(marker.header.stamp), extra=extra)


def marker_array_to_boxes(msg: Any, errors: list[str] | None = None) -> list[LabelRecord]:
    """Box records of a MarkerArray: CUBE markers with action ADD; text and deletes skipped.

    With ``errors`` a broken marker (NaN pose, negative scale) is skipped and described there;
    without it the first one raises ValueError."""
    records = []
    for marker in msg.markers:
        if int(marker.type) != CUBE or int(marker.action) != ADD:
            continue
        try:
            records.append(marker_to_record(marker))
        except ValueError as error:
            if errors is None:
                raise
            errors.append(f"marker {marker.ns}/{marker.id}: {error}")
    return records
