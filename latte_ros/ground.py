"""Ground removal: the paper's iterative plane fit, per polar segment, fully vectorized.

Each segment (azimuth sector x range bin) is seeded with its lowest points, a plane is fit
(normal = smallest singular vector of the seeds' covariance), points within
``distance_threshold_m`` are re-selected, and the fit repeats ``iterations`` times. A
segment whose plane is too steep, too sparse or too high above the ground seen nearer the
sensor (a car side, a wall) inherits the plane of the segment inside it, so slopes and curbs
survive while objects are not swallowed. The sensor height and tilt come from the data.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class GroundConfig:
    sectors: int = 48
    range_edges_m: tuple[float, ...] = (0.0, 5.0, 9.0, 14.0, 20.0, 28.0, 38.0, 52.0, 80.0, 200.0)
    seed_count: int = 20               # lowest points averaged for the seed height
    seed_height_m: float = 0.2         # seeds: points within this of that average
    distance_threshold_m: float = 0.1  # a point this close above its plane is ground
    iterations: int = 3
    min_points: int = 8
    max_slope_deg: float = 20.0
    max_step_m: float = 0.35           # a plane may rise this much above its inner neighbour
    max_step_per_m: float = 0.05       # ... plus this per metre of distance between them
    max_normal_change_deg: float = 8.0 # and may tilt this much against it


@dataclass
class GroundResult:
    """``ground``: mask over the input points. ``normals``/``offsets``: per segment planes
    n . p = d (index = range_bin * sectors + sector). ``heights_m``: each input point's
    signed distance above its segment's plane. ``sensor_height_m`` and ``tilt_deg`` are
    estimated from the inner ground planes."""

    ground: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    valid: np.ndarray
    segment: np.ndarray
    heights_m: np.ndarray
    sensor_height_m: float
    tilt_deg: float
    config: GroundConfig = field(repr=False, default_factory=GroundConfig)

    def height_above_ground(self, points_xyz: np.ndarray) -> np.ndarray:
        """Signed distance of points above the plane of the segment they fall in (m)."""
        segment = segment_index(points_xyz, self.config)
        return np.einsum("ij,ij->i", points_xyz[:, :3], self.normals[segment]) - self.offsets[segment]

    def ground_z(self, x: float, y: float) -> float:
        """z of the local ground plane under (x, y)."""
        segment = int(segment_index(np.array([[x, y, 0.0]]), self.config)[0])
        n, d = self.normals[segment], self.offsets[segment]
        return float((d - n[0] * x - n[1] * y) / n[2])


HEIGHT_FIELD = "height_above_ground"  # the non-ground cloud's field of GroundResult.heights_m (m)


def ground_under(points_xyz: np.ndarray, heights_m: np.ndarray) -> np.ndarray:
    """The ground below each point, from its height above the local plane: ground points for
    a stage that receives only the non-ground cloud (planes are near level, so the distance
    along the normal is the drop in z)."""
    under = np.array(points_xyz[:, :3], dtype=np.float64)
    under[:, 2] -= np.asarray(heights_m, dtype=np.float64)
    return under


def segment_index(points_xyz: np.ndarray, config: GroundConfig) -> np.ndarray:
    x, y = points_xyz[:, 0], points_xyz[:, 1]
    sector = ((np.arctan2(y, x) + np.pi) / (2 * np.pi) * config.sectors).astype(np.int64) % config.sectors
    # the edges a point's range reaches, past the first: a few vectorized comparisons beat a
    # binary search per point
    inner_edges = np.asarray(config.range_edges_m)[1:-1, None]
    ring = (np.hypot(x, y)[None, :] >= inner_edges).sum(axis=0)
    return ring * config.sectors + sector


def _fit_planes(coords: np.ndarray, segment: np.ndarray, selected: np.ndarray, count: int):
    """Least-squares planes of the selected points of every segment at once; ``coords``:
    the points as (3, N) rows x, y, z (contiguous rows make the masks and products fast)."""
    s = segment[selected]
    p = coords[:, selected]
    n = np.bincount(s, minlength=count).astype(float)
    safe = np.maximum(n, 1.0)
    mean = np.stack([np.bincount(s, p[k], minlength=count) for k in range(3)], axis=1) / safe[:, None]
    centred = p - np.take(mean.T, s, axis=1)
    cov = np.empty((count, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            cov[:, i, j] = cov[:, j, i] = np.bincount(s, centred[i] * centred[j], minlength=count) / safe
    _, vectors = np.linalg.eigh(cov + np.eye(3) * 1e-9)
    normals = vectors[:, :, 0]  # eigenvector of the smallest eigenvalue = smallest singular vector
    normals *= np.where(normals[:, 2] < 0, -1.0, 1.0)[:, None]
    offsets = np.einsum("ij,ij->i", normals, mean)
    return normals, offsets, n, mean


def segment_ground(points_xyz: np.ndarray, config: GroundConfig = GroundConfig()) -> GroundResult:
    """Ground mask and per-segment planes of an (N, 3) cloud in the sensor frame (z up)."""
    # (3, N) rows x, y, z: contiguous rows make the masks, products and tests below fast
    coords = np.ascontiguousarray(np.asarray(points_xyz, dtype=np.float64)[:, :3].T)
    finite = np.isfinite(coords).all(axis=0)
    if not finite.all():
        coords = np.where(finite, coords, 0.0)
    points = coords.T
    bins = len(config.range_edges_m) - 1
    count = bins * config.sectors
    segment = segment_index(points, config)
    segment[~finite] = 0

    # Seeds: per segment, points within seed_height of the mean of its lowest seed_count points.
    # By segment, then height: one sort on a combined key gives lexsort's order at a fraction
    # of its cost (heights span far less than the 1000 m a segment step adds; points tied on
    # both have the same height, so their order does not change the seeds' mean)
    order = np.argsort(segment * 1000.0 + np.clip(coords[2], -400.0, 400.0))
    sorted_segment = segment[order]
    starts = np.searchsorted(sorted_segment, np.arange(count))
    rank = np.arange(len(order)) - starts[sorted_segment]
    lowest = order[(rank < config.seed_count) & finite[order]]
    lpr = np.bincount(segment[lowest], coords[2, lowest], minlength=count) / np.maximum(
        np.bincount(segment[lowest], minlength=count), 1)
    selected = finite & (coords[2] < np.take(lpr, segment) + config.seed_height_m)

    for _ in range(config.iterations):
        normals, offsets, support, centroid = _fit_planes(coords, segment, selected, count)
        distance = _plane_distance(points, segment, normals, offsets)
        selected = finite & (np.abs(distance) < config.distance_threshold_m)

    normals, offsets, valid = _validate(normals, offsets, support, centroid, config)
    distance = _plane_distance(points, segment, normals, offsets)
    ground = finite & (distance < config.distance_threshold_m)
    height, tilt = _sensor_pose(normals, offsets, valid, config)
    return GroundResult(ground, normals, offsets, valid, segment, distance, height, tilt, config)


def _plane_distance(points: np.ndarray, segment: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Signed distance of each point above its segment's plane (``np.take`` gathers the
    planes several times faster than fancy indexing)."""
    return np.einsum("ij,ij->i", points, np.take(normals, segment, axis=0)) - np.take(offsets, segment)


def _validate(normals, offsets, support, centroid, config: GroundConfig):
    """Replace implausible segment planes by the plane of the segment inside them."""
    sectors, bins = config.sectors, len(config.range_edges_m) - 1
    normals, offsets = normals.copy(), offsets.copy()
    cos_max = np.cos(np.deg2rad(config.max_slope_deg))
    valid = (support >= config.min_points) & (normals[:, 2] >= cos_max)
    centres = 0.5 * (np.asarray(config.range_edges_m[:-1]) + np.asarray(config.range_edges_m[1:]))
    # the innermost ring sets the reference; a sector without a plane there borrows the median
    for b in range(bins):
        index = slice(b * sectors, (b + 1) * sectors)
        if b == 0:
            fallback_n, fallback_d = _median_plane(normals, offsets, valid)
            bad = ~valid[index]
            normals[index][bad], offsets[index][bad] = fallback_n, fallback_d
            continue
        inner = slice((b - 1) * sectors, b * sectors)
        # height of this plane vs. the inner plane, both evaluated at this segment's centroid
        c = centroid[index]
        with np.errstate(divide="ignore", invalid="ignore"):
            z_here = (offsets[index] - np.einsum("ij,ij->i", normals[index][:, :2], c[:, :2])) / normals[index][:, 2]
            z_inner = (offsets[inner] - np.einsum("ij,ij->i", normals[inner][:, :2], c[:, :2])) / normals[inner][:, 2]
        allowed = config.max_step_m + config.max_step_per_m * (centres[b] - centres[b - 1])
        turn = np.einsum("ij,ij->i", normals[index], normals[inner])
        ok = valid[index] & (np.abs(z_here - z_inner) <= allowed) & (
            turn >= np.cos(np.deg2rad(config.max_normal_change_deg)))
        normals[index] = np.where(ok[:, None], normals[index], normals[inner])
        offsets[index] = np.where(ok, offsets[index], offsets[inner])
        valid[index] = ok
    return normals, offsets, valid


def _median_plane(normals, offsets, valid):
    if not valid.any():
        return np.array([0.0, 0.0, 1.0]), -1.73
    n = np.median(normals[valid], axis=0)
    return n / np.linalg.norm(n), float(np.median(offsets[valid]))


def _sensor_pose(normals, offsets, valid, config: GroundConfig) -> tuple[float, float]:
    """Sensor height above the near ground and that ground's tilt, from the inner planes."""
    sectors = config.sectors
    inner = np.arange(min(2 * sectors, len(valid)))
    inner = inner[valid[inner]]
    if len(inner) == 0:
        return float("nan"), float("nan")
    n = np.median(normals[inner], axis=0)
    n /= np.linalg.norm(n)
    height = -float(np.median(offsets[inner]))  # plane n.p = d passes below the origin: d < 0
    return height, float(np.rad2deg(np.arccos(np.clip(n[2], -1, 1))))
