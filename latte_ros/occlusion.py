"""What the sensor saw along a line of the scene: free space, something in front, or no telling.

A box fitted to a partial view is completed to its class's size on the side the sensor
cannot see (``boxfit``). Where the sensor could have seen that side, the scan tells whether
it is there: a van's side face that ends in free space ends there, and completing it to a
truck's 10 m makes a box twice too long. Its continuation is hidden only when something
stands in front of it (or on it: the same object split into two clusters), when the rays
graze it too flatly to tell, or when it lies outside the scan's field of view.

Everything is in the sensor's frame, the sensor at the origin; angles are azimuths
(atan2(y, x), rad), ranges are horizontal (m).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from functools import cached_property

import numpy as np


class Sight(Enum):
    FREE = "free"          # seen empty: the object ends before it
    BLOCKED = "blocked"    # something nearer, or on it: it may go on
    UNKNOWN = "unknown"    # too grazing, or outside the field of view


@dataclass(frozen=True)
class SightConfig:
    min_angle_deg: float = 0.6        # a continuation subtending less cannot be told from beam spacing
    skip_m: float = 0.15              # of the continuation next to the object: its own points' noise
    on_line_m: float = 0.5            # a point this near the continuation's range is on it
    min_points: int = 2               # points in front of or on it that hide it
    min_height_m: float = 0.3         # above the object's bottom: lower points are ground clutter
    fov_gap_deg: float = 30.0         # a gap in azimuth this wide is the edge of a cropped scan
    top_beam_tolerance_deg: float = 0.25  # a point this near the highest beam's elevation is on it


class ScanView:
    """The scan's points ordered by azimuth, for questions about lines of sight (ordered at
    the first question: most frames ask none)."""

    def __init__(self, points_xyz: np.ndarray, config: SightConfig = SightConfig()) -> None:
        self.points_xyz = points_xyz
        self.config = config

    @cached_property
    def _ordered(self) -> tuple[np.ndarray, np.ndarray, tuple[float, float] | None]:
        """(sorted azimuths, points in that order, the widest gap if it is a crop's)."""
        points = np.asarray(self.points_xyz)[:, :3]
        points = points[np.all(np.isfinite(points), axis=1)]
        azimuth = np.arctan2(points[:, 1], points[:, 0])
        order = np.argsort(azimuth)
        azimuth = azimuth[order]
        return azimuth, points[order], _widest_gap(azimuth, np.deg2rad(self.config.fov_gap_deg))

    @cached_property
    def top_elevation(self) -> float:
        """The highest beam's elevation (rad): the highest any point of the scan lies as seen
        from the sensor."""
        points = np.asarray(self.points_xyz)[:, :3]
        elevation = np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1]))
        elevation = elevation[np.isfinite(elevation)]
        return float(elevation.max()) if len(elevation) else np.inf

    def top_cut(self, points_xyz: np.ndarray) -> bool:
        """Whether the object's top lies beyond the highest beam: its highest points are where
        that beam hit it, so how tall it is was not seen (a truck's roof from 20 m)."""
        points = np.asarray(points_xyz)[:, :3]
        if len(points) == 0:
            return False
        elevation = np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1]))
        return float(np.nanmax(elevation)) >= self.top_elevation - np.deg2rad(self.config.top_beam_tolerance_deg)

    def sight(self, start_xy, end_xy, z_low: float, z_high: float) -> Sight:
        """What lies along the segment ``start_xy`` -> ``end_xy`` (a face's continuation from
        the object's last point) between heights ``z_low`` and ``z_high``."""
        start, end = np.asarray(start_xy, dtype=float), np.asarray(end_xy, dtype=float)
        direction = end - start
        length = float(np.linalg.norm(direction))
        if length <= self.config.skip_m:
            return Sight.UNKNOWN
        start = start + direction * (self.config.skip_m / length)
        a0, a1 = float(np.arctan2(start[1], start[0])), float(np.arctan2(end[1], end[0]))
        span = _wrap(a1 - a0)
        if abs(span) < np.deg2rad(self.config.min_angle_deg) or self._outside_view(a0, span):
            return Sight.UNKNOWN
        candidates = self._between(a0, span)
        candidates = candidates[(candidates[:, 2] >= z_low + self.config.min_height_m) & (candidates[:, 2] <= z_high)]
        if len(candidates) == 0:
            return Sight.FREE
        seg_range = _range_on_line(candidates[:, :2], start, direction)
        ranges = np.hypot(candidates[:, 0], candidates[:, 1])
        hiding = ranges < seg_range + self.config.on_line_m
        return Sight.BLOCKED if int(hiding.sum()) >= self.config.min_points else Sight.FREE

    def _between(self, a0: float, span: float) -> np.ndarray:
        low, high = (a0, a0 + span) if span >= 0 else (a0 + span, a0)
        pieces = [(low, high)]
        if low < -np.pi:
            pieces = [(low + 2 * np.pi, np.pi), (-np.pi, high)]
        elif high > np.pi:
            pieces = [(low, np.pi), (-np.pi, high - 2 * np.pi)]
        azimuth, xyz, _ = self._ordered
        chunks = [xyz[np.searchsorted(azimuth, lo):np.searchsorted(azimuth, hi, side="right")] for lo, hi in pieces]
        return np.concatenate(chunks) if len(chunks) > 1 else chunks[0]

    def _outside_view(self, a0: float, span: float) -> bool:
        blind = self._ordered[2]
        if blind is None:
            return False
        gap_start, gap_width = blind
        for angle in np.linspace(a0, a0 + span, 5):
            if _wrap(angle - gap_start) % (2 * np.pi) < gap_width:
                return True
        return False


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def _widest_gap(sorted_azimuth: np.ndarray, min_gap: float) -> tuple[float, float] | None:
    """(start, width) of the widest empty azimuth range, if wider than ``min_gap``: a scan
    cropped to a camera's view sees nothing there, which is not free space."""
    if len(sorted_azimuth) < 2:
        return (-np.pi, 2 * np.pi)
    gaps = np.diff(np.concatenate([sorted_azimuth, sorted_azimuth[:1] + 2 * np.pi]))
    widest = int(np.argmax(gaps))
    if gaps[widest] <= min_gap:
        return None
    return float(sorted_azimuth[widest]), float(gaps[widest])


def _range_on_line(points_xy: np.ndarray, start: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Horizontal range at which each point's ray from the sensor meets the line
    ``start + t * direction`` (inf where the ray runs parallel to it)."""
    rays = points_xy / np.maximum(np.linalg.norm(points_xy, axis=1, keepdims=True), 1e-9)
    denominator = rays[:, 0] * direction[1] - rays[:, 1] * direction[0]
    numerator = start[0] * direction[1] - start[1] * direction[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        ranges = numerator / denominator
    return np.where(np.abs(denominator) > 1e-9, ranges, np.inf)
