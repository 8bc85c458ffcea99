"""Transform lookup from tf messages: T_target_from_source through the tree of fixed mounts
(``TransformTree``) and, at a stamp, of moving transforms too (``TransformHistory``)."""

from __future__ import annotations

from collections import deque
from itertools import chain
from typing import Any, Iterable, Iterator

import numpy as np

from latte_ros.msgs_util.factory import stamp_to_ns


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


def interpolate_pose(T_a: np.ndarray, T_b: np.ndarray, fraction: float) -> np.ndarray:
    """The rigid transform ``fraction`` of the way from ``T_a`` to ``T_b`` (translation linear,
    rotation along the shortest arc)."""
    from scipy.spatial.transform import Rotation, Slerp

    T = np.eye(4)
    T[:3, :3] = Slerp([0.0, 1.0], Rotation.from_matrix([T_a[:3, :3], T_b[:3, :3]]))(fraction).as_matrix()
    T[:3, 3] = (1.0 - fraction) * T_a[:3, 3] + fraction * T_b[:3, 3]
    return T


def pose_at(stamps_ns: np.ndarray, poses: list[np.ndarray], stamp_ns: int, tolerance_ns: int) -> np.ndarray | None:
    """The pose at ``stamp_ns`` from a time-sorted series: interpolated between the two around
    it, or the nearest within ``tolerance_ns`` past either end; None beyond."""
    if len(stamps_ns) == 0:
        return None
    i = int(np.searchsorted(stamps_ns, stamp_ns))
    if i < len(stamps_ns) and stamps_ns[i] == stamp_ns:
        return poses[i]
    if 0 < i < len(stamps_ns):
        before, after = int(stamps_ns[i - 1]), int(stamps_ns[i])
        return interpolate_pose(poses[i - 1], poses[i], (stamp_ns - before) / (after - before))
    nearest = 0 if i == 0 else len(stamps_ns) - 1
    return poses[nearest] if abs(int(stamps_ns[nearest]) - stamp_ns) <= tolerance_ns else None


class TransformHistory:
    """Moving transforms from ``/tf`` over time, beside the fixed ones of a ``TransformTree``:
    T_target_from_source at a stamp, each moving edge interpolated there."""

    def __init__(self, static: TransformTree, tolerance_ns: int = 100_000_000) -> None:
        self.static, self.tolerance_ns = static, tolerance_ns
        self.series: dict[tuple[str, str], tuple[list[int], list[np.ndarray]]] = {}
        self._sorted: dict[tuple[str, str], tuple[np.ndarray, list[np.ndarray]]] = {}

    def add_messages(self, transforms: Iterable[Any]) -> None:
        for stamped in transforms:
            edge = (stamped.header.frame_id.lstrip("/"), stamped.child_frame_id.lstrip("/"))
            stamps, poses = self.series.setdefault(edge, ([], []))
            stamps.append(stamp_to_ns(stamped.header.stamp))
            poses.append(transform_matrix(stamped.transform))
        self._sorted.clear()

    def set_edge(self, parent: str, child: str, stamps_ns: list[int], T_parent_from_child: list[np.ndarray]) -> None:
        """A moving edge from elsewhere than ``/tf`` (an odometry topic's poses), in place of
        whatever ``/tf`` said of it."""
        self.series[(parent.lstrip("/"), child.lstrip("/"))] = (list(stamps_ns), list(T_parent_from_child))
        self._sorted.clear()

    def drop_edge(self, parent: str, child: str) -> None:
        self.series.pop((parent.lstrip("/"), child.lstrip("/")), None)
        self._sorted.clear()

    def fixed_edges(self, tolerance: float = 1e-4) -> dict[tuple[str, str], np.ndarray]:
        """T_parent_from_child of the edges whose every message holds the same transform (to
        ``tolerance`` m, and about as many radians)."""
        return {edge: poses[0] for edge, (_, poses) in self.series.items()
                if all(np.abs(T - poses[0]).max() <= tolerance for T in poses)}

    @property
    def frames(self) -> set[str]:
        return {frame for edge in self.series for frame in edge}

    def _edge_at(self, parent: str, child: str, stamp_ns: int) -> np.ndarray | None:
        if (parent, child) not in self._sorted:
            stamps, poses = self.series[(parent, child)]
            order = np.argsort(stamps, kind="stable")
            self._sorted[(parent, child)] = (np.asarray(stamps)[order], [poses[k] for k in order])
        return pose_at(*self._sorted[(parent, child)], stamp_ns, self.tolerance_ns)

    def _moving_steps(self, frame: str, stamp_ns: int) -> Iterator[tuple[str, np.ndarray]]:
        """(neighbour, T_frame_from_neighbour) over the moving edges at ``frame`` known at the stamp."""
        for parent, child in self.series:
            if frame in (parent, child):
                T_parent_from_child = self._edge_at(parent, child, stamp_ns)
                if T_parent_from_child is None:
                    continue
                yield (child, T_parent_from_child) if frame == parent else (parent, np.linalg.inv(T_parent_from_child))

    def lookup(self, target: str, source: str, stamp_ns: int) -> np.ndarray | None:
        """T_target_from_source at ``stamp_ns``, or None when the frames are not connected then."""
        target, source = target.lstrip("/"), source.lstrip("/")
        queue, seen = deque([(target, np.eye(4))]), {target}
        while queue:
            frame, T_target_from_frame = queue.popleft()
            if frame == source:
                return T_target_from_frame
            for neighbour, T_frame_from_neighbour in chain(self.static.edges.get(frame, {}).items(),
                                                           self._moving_steps(frame, stamp_ns)):
                if neighbour not in seen:
                    seen.add(neighbour)
                    queue.append((neighbour, T_target_from_frame @ T_frame_from_neighbour))
        return None
