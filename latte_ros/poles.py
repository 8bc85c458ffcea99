"""Poles, posts and trunks a vehicle's cluster took in.

A car passing a lamp post touches it in the scan, and an image model paints the post with
the car in front of it, so the post's points join the car's. Left in, the box takes the post's
height and the footprint widens by it (on a synthetic scene a 1.28 m car became a 2.2 m van
for five frames). A vehicle's top is a roof, broad and level, and a post rises well above it
on a narrow base. So the points of a narrow tower over the roof line are dropped before the
fit, from the ground to its top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from latte_ros.quantiles import percentile


@dataclass(frozen=True)
class PoleConfig:
    cell_m: float = 0.2          # BEV grid for the cluster's height profile
    roof_percentile: float = 80.0  # of the cells' tops: the roof line (a car's hood and trunk lie lower)
    rise_m: float = 0.4          # a tower's top rises this far over the roof line
    max_width_m: float = 0.4     # and its part over the roof line is no wider than this (a post)
    margin_m: float = 0.1        # points this far (BEV) around the tower's axis go with it
    max_share: float = 0.2       # the towers are at most this share of the cluster's points


def without_poles(points_xyz: np.ndarray, config: PoleConfig = PoleConfig()) -> np.ndarray:
    """Mask of the points that are not a narrow tower rising over the cluster's roof line."""
    points = np.asarray(points_xyz, dtype=float)
    keep = np.ones(len(points), dtype=bool)
    if len(points) < 10:
        return keep
    cells = np.floor((points[:, :2] - points[:, :2].min(axis=0)) / config.cell_m).astype(int)
    shape = tuple(cells.max(axis=0) + 1)
    tops = np.full(shape, -np.inf)
    np.maximum.at(tops, (cells[:, 0], cells[:, 1]), points[:, 2])
    occupied = np.isfinite(tops)
    roof = percentile(tops[occupied], config.roof_percentile)
    towers, count = ndimage.label(tops > roof + config.rise_m, structure=np.ones((3, 3)))
    high = points[:, 2] > roof + config.rise_m
    for tower in range(1, count + 1):
        above = high & (towers[cells[:, 0], cells[:, 1]] == tower)
        if not above.any() or float(np.ptp(points[above, :2], axis=0).max()) > config.max_width_m:
            continue  # a broad rise: a cab, a roof box, or the cluster's own shape
        axis = np.median(points[above, :2], axis=0)
        radius = float(np.hypot(*(points[above, :2] - axis).T).max()) + config.margin_m
        keep &= np.hypot(*(points[:, :2] - axis).T) > radius
    if (~keep).sum() > config.max_share * len(points):
        return np.ones(len(points), dtype=bool)
    return keep
