"""How a spinning LiDAR sampled an object: the azimuth step between its points, the
silhouette edges it implies, the outline facing the sensor, its likely top, and how rough
its surface looks along the beams (a car's body smooth, a bush's leaves not).

A face's points stop short of its ends: the true edge lies somewhere between the last ray
that hit and the next, which missed, so on average half a step beyond each end point.
Measured point to point, a face seen across the line of sight is short by about one step
at its range (KITTI's HDL-64E: 0.18 deg, 0.16 m at 50 m; the 49.6 m car of kitti_object
000001 shows 1.53 m of its 1.78 m)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from latte_ros.cluster import voxel_representatives
from latte_ros.geometry import wrap_angle
from latte_ros.quantiles import median, percentile

RING_BAND_DEG = 0.1     # points this close in elevation are one beam's
MAX_STEP_DEG = 1.0      # larger gaps between a beam's points are gaps in the object, not steps
REGULAR_QUARTILE_RATIO = 1.25
NEIGHBOUR_STEPS = 1.5   # rays farther apart than this many azimuth steps are not neighbours


def bearings(points_xy: np.ndarray, sensor_xy=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(horizontal range (m), bearing (rad) about the sensor, from the points' median bearing
    so that an object behind the sensor does not straddle +-pi)."""
    rel = np.asarray(points_xy, dtype=float)[:, :2] - np.asarray(sensor_xy, dtype=float)[:2]
    bearing = np.arctan2(rel[:, 1], rel[:, 0])
    return np.hypot(rel[:, 0], rel[:, 1]), wrap_angle(bearing - median(bearing))


def beam_bands(offset_xyz: np.ndarray, horizontal_m: np.ndarray | None = None) -> np.ndarray:
    """Which beam each point is on: its elevation seen from the sensor in RING_BAND_DEG steps.
    ``offset_xyz``: the points less the sensor's position; ``horizontal_m``: their horizontal
    ranges, when already made."""
    if horizontal_m is None:
        horizontal_m = np.hypot(offset_xyz[:, 0], offset_xyz[:, 1])
    elevation_deg = np.degrees(np.arctan2(offset_xyz[:, 2], horizontal_m))
    return np.rint(elevation_deg / RING_BAND_DEG).astype(np.int64)


def azimuth_step_rad(points_xyz: np.ndarray, sensor_xyz=(0.0, 0.0, 0.0)) -> float | None:
    """The median azimuth gap (rad) between neighbouring points of one beam, seen from
    ``sensor_xyz``; None where no beam has two points, or the gaps are not even."""
    points = np.asarray(points_xyz, dtype=float)[:, :3]
    if len(points) < 2:
        return None
    sensor = np.asarray(sensor_xyz, dtype=float)
    horizontal, azimuth = bearings(points, sensor)
    band = beam_bands(points - sensor, horizontal)
    order = np.lexsort((azimuth, band))
    same_beam = np.diff(band[order]) == 0
    gaps = np.diff(azimuth[order])[same_beam]
    gaps = gaps[(gaps > 1e-6) & (gaps < np.deg2rad(MAX_STEP_DEG))]
    if len(gaps) == 0:
        return None
    low, middle, high = (percentile(gaps, q) for q in (25, 50, 75))
    # a spinning LiDAR's rays are evenly spaced (KITTI: quartiles 0.179-0.181 deg); points
    # scattered through a volume, or clouds merged from several sensors, have no one step
    return middle if high <= REGULAR_QUARTILE_RATIO * low else None


def silhouette_edges(points_xy: np.ndarray, sensor_xy, step_rad: float) -> np.ndarray:
    """(2, 2) where the object's sides most probably are as the sensor sees them: the points
    at its extreme bearings turned half a step further out about the sensor."""
    sensor = np.asarray(sensor_xy, dtype=float)[:2]
    rel = np.asarray(points_xy, dtype=float)[:, :2] - sensor
    _, azimuth = bearings(points_xy, sensor)
    edges = []
    for index, turn in ((int(np.argmin(azimuth)), -0.5 * step_rad), (int(np.argmax(azimuth)), 0.5 * step_rad)):
        c, s = np.cos(turn), np.sin(turn)
        edges.append(np.array([[c, -s], [s, c]]) @ rel[index])
    return np.asarray(edges) + sensor


def outline(points_xy: np.ndarray, sensor_xy=(0.0, 0.0), bin_m: float = 0.1) -> np.ndarray:
    """The points facing the sensor: the nearest in each ``bin_m`` wide slice of bearing
    (at the object's median range)."""
    ranges, bearing = bearings(points_xy, sensor_xy)
    slices = np.floor(bearing * median(ranges) / bin_m).astype(np.int64)
    order = np.lexsort((ranges, slices))
    _, first = np.unique(slices[order], return_index=True)
    return np.asarray(points_xy)[order[first]]


def top_edge_z(points_xyz: np.ndarray, sensor_xyz=(0.0, 0.0, 0.0)) -> float | None:
    """Where an object's top most probably is (m, z of the cloud's frame): half an elevation
    step above its highest points, at their range, where its highest beam hit a face and the
    beam above it passed over (the top lies between the two); None where that cannot be told:
    fewer than two beams on it, uneven beams, or a top beam on a roof (the beam below it hit
    the object about as high, so the points show the top's height)."""
    points = np.asarray(points_xyz, dtype=float)[:, :3]
    if len(points) < 2:
        return None
    sensor = np.asarray(sensor_xyz, dtype=float)
    horizontal = np.hypot(points[:, 0] - sensor[0], points[:, 1] - sensor[1])
    elevation = np.arctan2(points[:, 2] - sensor[2], horizontal)
    order = np.argsort(elevation)
    # a beam's points lie within RING_BAND_DEG of each other; a larger gap starts the next beam
    ring = np.concatenate([[0], np.cumsum(np.diff(elevation[order]) > np.deg2rad(RING_BAND_DEG))])
    if ring[-1] < 1:
        return None
    beam_elevation = np.bincount(ring, elevation[order]) / np.bincount(ring)
    steps = np.diff(beam_elevation)
    step = median(steps)
    if len(steps) >= 3 and percentile(steps, 75) > 2.0 * percentile(steps, 25):
        return None  # beams missing from the object, or no one step: nothing to halve
    top, below = order[ring == ring[-1]], order[ring == ring[-1] - 1]
    reach = median(horizontal[top])
    rise = reach * np.tan(step)  # how far apart two beams are at the top's range
    z_top = float(points[top, 2].max())
    if z_top - float(points[below, 2].max()) < 0.5 * rise:
        return None  # the beam below hit as high: a roof, seen from above
    return z_top + 0.5 * rise


@dataclass(frozen=True)
class BeamRuns:
    """Runs of three neighbouring rays of one beam over an object's points."""

    order: np.ndarray   # the points in order along the beams
    run: np.ndarray     # which runs of three in that order are neighbouring rays of one beam
    second: np.ndarray  # the absolute second differences of range over those runs (m)


def beam_runs(points_xyz: np.ndarray, sensor_xyz=(0.0, 0.0, 0.0), min_triples: int = 3) -> BeamRuns | None:
    """The runs of three rays ``range_roughness_m`` judges, or None (fewer than
    ``min_triples``, or rays not evenly spaced)."""
    points = np.asarray(points_xyz, dtype=float)[:, :3]
    if len(points) < 3:
        return None
    offset = points - np.asarray(sensor_xyz, dtype=float)
    horizontal = np.hypot(offset[:, 0], offset[:, 1])
    azimuth = np.arctan2(offset[:, 1], offset[:, 0])
    azimuth = (azimuth - azimuth[0] + np.pi) % (2.0 * np.pi)  # one object spans under half a turn: no wrap inside
    band = beam_bands(offset, horizontal)
    order = np.lexsort((azimuth, band))
    band, azimuth = band[order], azimuth[order]
    distance = np.sqrt(horizontal[order] ** 2 + offset[order, 2] ** 2)
    gap = np.diff(azimuth)
    same = np.diff(band) == 0
    steps = gap[same & (gap > 1e-6) & (gap < np.deg2rad(MAX_STEP_DEG))]
    if len(steps) < min_triples:
        return None
    low, step, high = (percentile(steps, q) for q in (25, 50, 75))
    if high > REGULAR_QUARTILE_RATIO * low:
        return None  # no even ray spacing (points sampled off a mesh, merged clouds): no beams to follow
    near = same & (gap <= NEIGHBOUR_STEPS * step)
    run = near[:-1] & near[1:]
    if run.sum() < min_triples:
        return None
    second = np.abs(distance[:-2] - 2.0 * distance[1:-1] + distance[2:])
    return BeamRuns(order, run, second[run])


def range_roughness_m(points_xyz: np.ndarray, sensor_xyz=(0.0, 0.0, 0.0), min_triples: int = 10,
                      runs: BeamRuns | None = None) -> float | None:
    """How rough a surface looks to the beams (m): the median absolute second difference of
    range over three neighbouring rays of one beam. Along a smooth face it is the range noise
    alone (1.65 sigma: a car's body 0.02-0.03 m on KITTI's HDL-64E and in the synthetic
    scene); leaves and branches return from depths apart. Rays are neighbours when no more
    than NEIGHBOUR_STEPS of the object's own azimuth step apart (a ray that passed through a
    window, or missed, parts them). None with fewer than ``min_triples`` such runs of three,
    or where the rays are not evenly spaced, as a spinning LiDAR's are. ``runs``: the
    points' ``beam_runs``, when already made."""
    runs = runs if runs is not None else beam_runs(points_xyz, sensor_xyz)
    return None if runs is None or len(runs.second) < min_triples else median(runs.second)


def rough_points(points_xyz: np.ndarray, threshold_m: float, sensor_xyz=(0.0, 0.0, 0.0),
                 voxel_m: float = 0.3, min_triples: int = 3, runs: BeamRuns | None = None) -> np.ndarray:
    """Which points lie where the surface is rough (``range_roughness_m`` over
    ``threshold_m`` among the runs of three centred in their ``voxel_m`` voxel), or among
    such points (most of those within ``voxel_m`` of them): a bush's part of a cluster that
    also holds a person or a car. All False where the rays show no beams to follow; a voxel
    with fewer than ``min_triples`` runs is taken as smooth.

    A bush's beams cross some of its voxels smoothly by chance; those points joined a walker
    beside it (a synthetic low bush: 77 of its 294 points, 268 once its neighbours vote)."""
    points = np.asarray(points_xyz, dtype=float)[:, :3]
    runs = runs if runs is not None else beam_runs(points, sensor_xyz, min_triples)
    if runs is None:
        return np.zeros(len(points), dtype=bool)
    centre = runs.order[1:-1][runs.run]  # each run's middle point
    _, voxel = voxel_representatives(points, voxel_m)
    by_voxel = np.lexsort((runs.second, voxel[centre]))
    keys = voxel[centre][by_voxel]
    first = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    counts = np.diff(np.r_[first, len(keys)])
    middle = runs.second[by_voxel][first + counts // 2]
    flagged = np.zeros(int(voxel.max()) + 1, dtype=bool)
    flagged[keys[first][(counts >= min_triples) & (middle > threshold_m)]] = True
    rough = flagged[voxel]
    if not rough.any():
        return rough
    near = cKDTree(points).query_ball_point(points, voxel_m, return_length=True)
    near_rough = cKDTree(points[rough]).query_ball_point(points, voxel_m, return_length=True)
    return rough | (2 * near_rough > near)
