"""What a data source is, as a run sets itself up for it: how many frames, whether they follow
each other in time, whether they know the LiDAR's pose (else scan odometry gives it)."""

from __future__ import annotations

from dataclasses import dataclass

from latte_ros.datasets import is_sequence, open_dataset


@dataclass(frozen=True)
class SourceInfo:
    frames: int
    sequential: bool  # the frames follow each other in time (not a KITTI object split's snapshots)
    frame_names: list[str] | None = None  # the source's own names of its frames, for the label files
    has_poses: bool = True  # its frames know the LiDAR's pose (OXTS, /tf odometry)
    odometry_topic: str = ""  # a bag's nav_msgs/Odometry topic those poses come from (else /tf)


def describe_source(source: str, synthetic_frames: int, bag_options: dict[str, str] | None = None) -> SourceInfo:
    """Opens ``source`` (a bag's index and transforms are read) to tell what it is."""
    if source == "synthetic":
        return SourceInfo(synthetic_frames, True)
    dataset = open_dataset(source, **(bag_options or {}))
    return SourceInfo(len(dataset), is_sequence(dataset), getattr(dataset, "frame_names", None),
                      bool(getattr(dataset, "has_poses", False)), getattr(dataset, "odometry_topic", ""))


def use_scan_odometry(choice: str, info: SourceInfo) -> bool:
    """``choice`` auto: a sequence whose frames do not know the LiDAR's pose; on; off."""
    if choice not in ("auto", "on", "off"):
        raise ValueError(f"scan odometry must be auto, on or off, got {choice!r}")
    return info.sequential and (choice == "on" or choice == "auto" and not info.has_poses)

