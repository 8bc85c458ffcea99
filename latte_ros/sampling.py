"""How finely a spinning LiDAR sampled an object: the azimuth step between its points.

A face's points stop short of its ends: the true edge lies somewhere between the last ray
that hit and the next, which missed, so on average half a step beyond each end point.
Measured point to point, a face seen across the line of sight is short by about one step
at its range (KITTI's HDL-64E: 0.18 deg, 0.16 m at 50 m; the 49.6 m car of kitti_object
000001 shows 1.53 m of its 1.78 m)."""

from __future__ import annotations

import numpy as np

from latte_ros.geometry import wrap_angle

RING_BAND_DEG = 0.1     # points this close in elevation are one beam's
MAX_STEP_DEG = 1.0      # larger gaps between a beam's points are gaps in the object, not steps
REGULAR_QUARTILE_RATIO = 1.25


def azimuth_step_rad(points_xyz: np.ndarray, sensor_xyz=(0.0, 0.0, 0.0)) -> float | None:
    """The median azimuth gap (rad) between neighbouring points of one beam, seen from
    ``sensor_xyz``; None where no beam has two points, or the gaps are not even."""
    rel = np.asarray(points_xyz, dtype=float)[:, :3] - np.asarray(sensor_xyz, dtype=float)
    if len(rel) < 2:
        return None
    horizontal = np.hypot(rel[:, 0], rel[:, 1])
    band = np.round(np.degrees(np.arctan2(rel[:, 2], horizontal)) / RING_BAND_DEG).astype(np.int64)
    azimuth = np.arctan2(rel[:, 1], rel[:, 0])
    azimuth = wrap_angle(azimuth - np.median(azimuth))  # no wrap inside the object
    order = np.lexsort((azimuth, band))
    same_beam = np.diff(band[order]) == 0
    gaps = np.diff(azimuth[order])[same_beam]
    gaps = gaps[(gaps > 1e-6) & (gaps < np.deg2rad(MAX_STEP_DEG))]
    if len(gaps) == 0:
        return None
    low, median, high = np.percentile(gaps, [25, 50, 75])
    # a spinning LiDAR's rays are evenly spaced (KITTI: quartiles 0.179-0.181 deg); points
    # scattered through a volume, or clouds merged from several sensors, have no one step
    return float(median) if high <= REGULAR_QUARTILE_RATIO * low else None


def silhouette_edges(points_xy: np.ndarray, sensor_xy, step_rad: float) -> np.ndarray:
    """(2, 2) where the object's sides most probably are as the sensor sees them: the points
    at its extreme bearings turned half a step further out about the sensor."""
    rel = np.asarray(points_xy, dtype=float) - np.asarray(sensor_xy, dtype=float)
    azimuth = np.arctan2(rel[:, 1], rel[:, 0])
    azimuth = wrap_angle(azimuth - np.median(azimuth))
    edges = []
    for index, turn in ((int(np.argmin(azimuth)), -0.5 * step_rad), (int(np.argmax(azimuth)), 0.5 * step_rad)):
        c, s = np.cos(turn), np.sin(turn)
        edges.append(np.array([[c, -s], [s, c]]) @ rel[index])
    return np.asarray(edges) + np.asarray(sensor_xy, dtype=float)
