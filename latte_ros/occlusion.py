"""What the sensor saw along a line of the scene: free space, something in front, or no telling.

A box fitted to a partial view is completed to its class's size on the side the sensor
cannot see (``boxfit``). Where the sensor could have seen that side, the scan tells whether
it is there: a van's side face that ends in free space ends there, and completing it to a
truck's 10 m makes a box twice too long. Free space is seen, not assumed: rays that hit
something beyond the face's continuation crossed it at the object's height. It is hidden
when something stands in front of it (or on it: the same object split into two clusters);
with no rays through it (nothing behind, too grazing, outside a cropped scan's view) there
is no telling. The rays nearest the face's end decide: something in front of the
continuation farther along does not hide an end seen free. The ground's returns count as
rays too (``ground_xyz``): one that hit the road behind an object passed it, while the road
in front of an object hides nothing.

Points and questions are in the cloud's frame; the sensor is at ``SightConfig.sensor_xyz``
there (the origin for a cloud in the LiDAR's own frame; e.g. (1.2, 0, 1.9) for one published
in ``base_link``). Angles are azimuths about the sensor (rad), ranges horizontal from it (m).
A cloud merged from several LiDARs has no one sensor: ``enabled=False`` answers "no telling"
to every question, so boxes are completed as if nothing were seen.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from functools import cached_property

import numpy as np

from latte_ros.geometry import wrap_angle


HIDDEN_SHARE = 0.8  # of the rays that tell: what hides the band below an object (``hidden_below``)


class Sight(Enum):
    FREE = "free"          # seen through: the object ends before it
    BLOCKED = "blocked"    # something nearer, or on it: it may go on
    UNKNOWN = "unknown"    # no ray through it: nothing behind, too grazing, out of view


@dataclass(frozen=True)
class SightConfig:
    min_angle_deg: float = 0.2        # a continuation subtending less cannot be told from beam spacing
    min_incidence_deg: float = 10.0   # rays meeting it flatter than this tell nothing
    skip_m: float = 0.15              # of the continuation next to the object: its own points' noise
    on_line_m: float = 0.5            # a point this near the continuation's range is on it
    min_points: int = 2               # points in front of or on it that hide it
    min_height_m: float = 0.3         # above the object's bottom: lower points are ground clutter
    top_beam_tolerance_deg: float = 0.25  # a point this near the highest beam's elevation is on it
    sensor_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the LiDAR in the cloud's frame, m
    enabled: bool = True


class ScanView:
    """The scan's points ordered by azimuth, for questions about lines of sight (ordered at
    the first question: most frames ask none)."""

    def __init__(self, points_xyz: np.ndarray, config: SightConfig = SightConfig(),
                 ground_xyz: np.ndarray | None = None) -> None:
        self.points_xyz = points_xyz
        self.ground_xyz = np.zeros((0, 3)) if ground_xyz is None else ground_xyz
        self.config = config
        self.sensor = np.asarray(config.sensor_xyz, dtype=float)

    @property
    def sensor_xy(self) -> tuple[float, float]:
        return float(self.sensor[0]), float(self.sensor[1])

    def prepare(self) -> "ScanView":
        """Sort the scan's rays now (the queries would at their first call)."""
        _ = self._ordered, self.top_elevation
        return self

    @cached_property
    def _ordered(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(sorted azimuths, the points in that order about the sensor, which are ground)."""
        objects, ground = (np.asarray(p, dtype=float)[:, :3] for p in (self.points_xyz, self.ground_xyz))
        points = np.vstack([objects, ground]) - self.sensor
        is_ground = np.arange(len(points)) >= len(objects)
        finite = np.all(np.isfinite(points), axis=1)
        points, is_ground = points[finite], is_ground[finite]
        azimuth = np.arctan2(points[:, 1], points[:, 0])
        order = np.argsort(azimuth)
        return azimuth[order], points[order], is_ground[order]

    @cached_property
    def top_elevation(self) -> float:
        """The highest beam's elevation (rad): the highest any point of the scan lies as seen
        from the sensor; +inf for an empty scan, under which nothing is cut."""
        highest = _highest_elevation(np.asarray(self.points_xyz)[:, :3] - self.sensor)
        return highest if np.isfinite(highest) else np.inf

    def top_cut(self, points_xyz: np.ndarray) -> bool:
        """Whether the object's top lies beyond the highest beam: its highest points are where
        that beam hit it, so how tall it is was not seen (a truck's roof from 20 m)."""
        if not self.config.enabled:
            return False
        highest = _highest_elevation(np.asarray(points_xyz)[:, :3] - self.sensor)
        return bool(np.isfinite(highest)) and highest >= self.top_elevation - np.deg2rad(self.config.top_beam_tolerance_deg)

    def sight(self, start_xy, end_xy, z_low: float, z_high: float) -> Sight:
        """What lies along the segment ``start_xy`` -> ``end_xy`` (a face's continuation from
        the object's last point) between heights ``z_low`` and ``z_high`` (cloud frame), as
        the 2 x ``min_points`` telling rays nearest ``start_xy`` show it."""
        rays = self._rays_across(start_xy, end_xy, z_low, z_high)
        if rays is None:
            return Sight.UNKNOWN
        ranges, seg_range, crossing_z, low, high, along, is_ground = rays
        in_band = (crossing_z >= low) & (crossing_z <= high)
        hiding = in_band & (ranges < seg_range + self.config.on_line_m) & ~is_ground
        # a ray that hit something beyond crossed the line at this height: there it saw through
        seen_through = (ranges > seg_range + self.config.on_line_m) & in_band
        # the rays nearest the segment's start tell: free space right past a face's end ends
        # it, whatever stands in front farther along
        evidence = np.flatnonzero(hiding | seen_through)
        nearest = evidence[np.argsort(along[evidence], kind="stable")[:2 * self.config.min_points]]
        if int(hiding[nearest].sum()) >= self.config.min_points:
            return Sight.BLOCKED
        return Sight.FREE if int(seen_through[nearest].sum()) >= self.config.min_points else Sight.UNKNOWN

    def hidden_in_front(self, start_xy, end_xy, z_low: float, z_high: float) -> bool:
        """Whether something clearly nearer than the segment (by more than ``on_line_m``, so
        not the object's own points beside it) stands between it and the sensor."""
        in_front, _ = self._in_front_and_through(start_xy, end_xy, z_low, z_high)
        return in_front >= self.config.min_points

    def hidden_below(self, start_xy, end_xy, z_low: float, z_high: float) -> bool:
        """Whether the band between heights ``z_low`` and ``z_high`` along the segment (an
        object's near face, across the line of sight) is hidden by something nearer: at least
        ``min_points`` rays in the band hit something clearly in front of it, and at least
        ``HIDDEN_SHARE`` of the rays that tell did (under a tree crown or an awning the rays
        pass and hit what lies beyond)."""
        in_front, through = self._in_front_and_through(start_xy, end_xy, z_low, z_high)
        return in_front >= self.config.min_points and in_front >= HIDDEN_SHARE * (in_front + through)

    def _in_front_and_through(self, start_xy, end_xy, z_low: float, z_high: float) -> tuple[int, int]:
        """How many rays crossing the segment in the height band hit something clearly nearer
        than it (by more than ``on_line_m``, so not the object's own points beside it; ground
        returns hide nothing), and how many went on clearly beyond it; (0, 0) where no ray can
        tell."""
        rays = self._rays_across(start_xy, end_xy, z_low, z_high)
        if rays is None:
            return 0, 0
        ranges, seg_range, crossing_z, low, high, _, is_ground = rays
        in_band = (crossing_z >= low) & (crossing_z <= high)
        in_front = in_band & (ranges < seg_range - self.config.on_line_m) & ~is_ground
        through = in_band & (ranges > seg_range + self.config.on_line_m)
        return int(in_front.sum()), int(through.sum())

    def _rays_across(self, start_xy, end_xy, z_low: float, z_high: float):
        """The scan's points whose rays cross the segment: (their ranges, the segment's range
        along each ray, the height each ray crosses it at (a point in front: its own), the
        height band, where along the segment each ray crosses it (m past the skipped
        ``skip_m``)) in
        sensor-centred coordinates; None when no ray can tell (off, too short, too narrow,
        too grazing)."""
        if not self.config.enabled:
            return None
        start, end = np.asarray(start_xy, dtype=float) - self.sensor[:2], np.asarray(end_xy, dtype=float) - self.sensor[:2]
        z_low, z_high = z_low - self.sensor[2], z_high - self.sensor[2]
        direction = end - start
        length = float(np.linalg.norm(direction))
        if length <= self.config.skip_m:
            return None
        start = start + direction * (self.config.skip_m / length)
        a0, a1 = float(np.arctan2(start[1], start[0])), float(np.arctan2(end[1], end[0]))
        span = float(wrap_angle(a1 - a0))
        middle = 0.5 * (start + end)
        # |sin| of the angle between the line and the ray to its middle
        incidence = abs(direction[0] * middle[1] - direction[1] * middle[0]) / max(
            length * float(np.linalg.norm(middle)), 1e-9)
        if abs(span) < np.deg2rad(self.config.min_angle_deg) or incidence < np.sin(np.deg2rad(self.config.min_incidence_deg)):
            return None  # a ray grazing the line meets it anywhere along a small heading error
        candidates, is_ground = self._between(a0, span)
        seg_range = _range_on_line(candidates[:, :2], start, direction)
        ranges = np.hypot(candidates[:, 0], candidates[:, 1])
        # a point in front of the line or on it is judged by its own height; a ray that went
        # beyond by the height it crossed the line at
        with np.errstate(divide="ignore", invalid="ignore"):
            crossing_z = np.where(ranges > seg_range + self.config.on_line_m,
                                  candidates[:, 2] * seg_range / ranges, candidates[:, 2])
        unit = direction / length
        with np.errstate(invalid="ignore"):
            crossing_xy = candidates[:, :2] / np.maximum(ranges, 1e-9)[:, None] * seg_range[:, None]
        along = (crossing_xy - start) @ unit
        return ranges, seg_range, crossing_z, z_low + self.config.min_height_m, z_high, along, is_ground

    def _between(self, a0: float, span: float) -> tuple[np.ndarray, np.ndarray]:
        """(the points with azimuths from ``a0`` over ``span``, which of them are ground)."""
        low, high = (a0, a0 + span) if span >= 0 else (a0 + span, a0)
        pieces = [(low, high)]
        if low < -np.pi:
            pieces = [(low + 2 * np.pi, np.pi), (-np.pi, high)]
        elif high > np.pi:
            pieces = [(low, np.pi), (-np.pi, high - 2 * np.pi)]
        azimuth, xyz, is_ground = self._ordered
        spans = [slice(np.searchsorted(azimuth, lo), np.searchsorted(azimuth, hi, side="right")) for lo, hi in pieces]
        if len(spans) == 1:
            return xyz[spans[0]], is_ground[spans[0]]
        return np.concatenate([xyz[span] for span in spans]), np.concatenate([is_ground[span] for span in spans])


def _highest_elevation(points_xyz: np.ndarray) -> float:
    """The largest elevation (rad) of the finite points as seen from the sensor (-inf: none)."""
    points = np.asarray(points_xyz)[:, :3]
    elevation = np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1]))
    elevation = elevation[np.isfinite(elevation)]
    return float(elevation.max()) if len(elevation) else -np.inf


def _range_on_line(points_xy: np.ndarray, start: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Horizontal range at which each point's ray from the sensor meets the line
    ``start + t * direction`` (inf where the ray runs parallel to it)."""
    rays = points_xy / np.maximum(np.linalg.norm(points_xy, axis=1, keepdims=True), 1e-9)
    denominator = rays[:, 0] * direction[1] - rays[:, 1] * direction[0]
    numerator = start[0] * direction[1] - start[1] * direction[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        ranges = numerator / denominator
    return np.where(np.abs(denominator) > 1e-9, ranges, np.inf)
