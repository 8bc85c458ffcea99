"""Pluggable data sources; each yields ``Frame`` records (see ``base``)."""

from __future__ import annotations

from pathlib import Path

from latte_ros.datasets.base import DatasetError, Frame, is_sequence  # noqa: F401

# a bag's topic options (``open_dataset(bag, points_topic=...)``); the player's parameters
# are these names with ``_in``
BAG_TOPIC_OPTIONS = ("points_topic", "image_topic", "camera_info_topic", "odom_topic")
# every option a bag takes from the player or ``prelabel`` (the others keep their names)
BAG_OPTIONS = BAG_TOPIC_OPTIONS + ("world_frame", "rectify")


def player_parameter(option: str) -> str:
    """The player's parameter for a bag option."""
    return f"{option}_in" if option in BAG_TOPIC_OPTIONS else option


def bag_options_of_player(parameters: dict) -> dict:
    """The bag options a player node's parameters set (the empty ones left out)."""
    return {option: parameters[player_parameter(option)] for option in BAG_OPTIONS
            if parameters.get(player_parameter(option))}


def open_dataset(source: str | Path, **options):
    """A dataset from a path: a bag (file or ROS 2 folder), a KITTI object split, raw drive or
    tracking folder (``sequence`` option), or ``synthetic`` for the embedded scene."""
    kind = dataset_type(source)
    if str(source) == "synthetic":
        from latte_ros.datasets.synthetic import SyntheticConfig
        return kind(SyntheticConfig(**options))
    from latte_ros.datasets.kitti import KittiObject, KittiRaw, KittiTracking

    path = Path(source)
    if kind in (KittiObject, KittiRaw, KittiTracking):
        for option in set(BAG_OPTIONS) & set(options):
            raise DatasetError(f"{path}: {option} applies to bags only, and this is not a bag")
    if kind is KittiTracking:
        sequence = options.pop("sequence", None) or kind.sequences(path)[0]
        return kind(path, sequence, **options)
    return kind(path, **options)


def dataset_type(source: str | Path) -> type:
    """The dataset class that reads ``source``, told from its path alone (nothing is read:
    a bag's index is not opened), so a caller can ask, e.g., whether its frames are a
    sequence (``sequential``) before a player opens it."""
    if str(source) == "synthetic":
        from latte_ros.datasets.synthetic import Synthetic
        return Synthetic
    from latte_ros.datasets.bag_salvage import storage_files

    path = Path(source)
    if not path.exists():
        raise DatasetError(f"data source not found: {path}")
    if path.is_file() and path.suffix in (".bag", ".mcap", ".db3") or (path / "metadata.yaml").is_file() \
            or path.is_dir() and storage_files(path):
        from latte_ros.datasets.bag import Bag
        return Bag
    from latte_ros.datasets.kitti import KittiObject, KittiRaw, KittiTracking
    base = path / "training" if (path / "training").is_dir() else path
    if (base / "label_02").is_dir() or ((base / "velodyne").is_dir() and any((base / "velodyne").glob("*/"))):
        return KittiTracking
    if (base / "velodyne").is_dir():
        return KittiObject
    if (path / "velodyne_points").is_dir():
        return KittiRaw
    raise DatasetError(f"{path}: not a bag, KITTI object/raw/tracking folder")


def points_at(dataset, indices) -> dict:
    """Frame index -> structured points, for the frames ``indices`` of any dataset (a bag
    reads its clouds alone)."""
    if hasattr(dataset, "points_at"):
        return dataset.points_at(indices)
    return {index: dataset[index].points for index in indices if 0 <= index < len(dataset)}
