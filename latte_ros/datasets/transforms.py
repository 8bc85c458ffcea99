"""Static transform lookup from tf messages: find T_target_from_source through the tree."""

from __future__ import annotations

from collections import deque
from typing import Any, Iterable

import numpy as np


def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    q = np.array([x, y, z, w], dtype=float)
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"invalid quaternion {q}")
    x, y, z, w = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _rigid(q: Any, t: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quaternion_matrix(q.x, q.y, q.z, q.w)
    T[:3, 3] = (t.x, t.y, t.z)
    return T


def transform_matrix(transform: Any) -> np.ndarray:
    """4x4 of a geometry_msgs/Transform."""
    return _rigid(transform.rotation, transform.translation)


def pose_matrix(pose: Any) -> np.ndarray:
    """4x4 of a geometry_msgs/Pose (T_frame_from_body)."""
    return _rigid(pose.orientation, pose.position)


class TransformTree:
    """Edges parent -> child (T_parent_from_child) from TransformStamped messages."""

    def __init__(self) -> None:
        self.edges: dict[str, dict[str, np.ndarray]] = {}

    def add(self, parent: str, child: str, T_parent_from_child: np.ndarray) -> None:
        parent, child = parent.lstrip("/"), child.lstrip("/")
        self.edges.setdefault(parent, {})[child] = T_parent_from_child
        self.edges.setdefault(child, {})[parent] = np.linalg.inv(T_parent_from_child)

    def has_edge(self, parent: str, child: str) -> bool:
        return child.lstrip("/") in self.edges.get(parent.lstrip("/"), {})

    def add_messages(self, transforms: Iterable[Any]) -> None:
        for stamped in transforms:
            self.add(stamped.header.frame_id, stamped.child_frame_id, transform_matrix(stamped.transform))

    def lookup(self, target: str, source: str) -> np.ndarray | None:
        """T_target_from_source, or None when the frames are not connected."""
        target, source = target.lstrip("/"), source.lstrip("/")
        if target == source:
            return np.eye(4)
        queue = deque([(target, np.eye(4))])
        seen = {target}
        while queue:
            frame, T_target_from_frame = queue.popleft()
            for neighbour, T_frame_from_neighbour in self.edges.get(frame, {}).items():
                if neighbour in seen:
                    continue
                T = T_target_from_frame @ T_frame_from_neighbour
                if neighbour == source:
                    return T
                seen.add(neighbour)
                queue.append((neighbour, T))
        return None
