"""Clustering of non-ground points: click-seeded region growing (the paper's Algorithm 1)
and whole-scan Euclidean clustering for proposals.

Region growing is breadth-first over a KD-tree of the click's neighbourhood only (points
within ``search_radius_m`` in bird's-eye view, optionally voxel-downsampled), so it is fast
on 100k-point scans: a point joins if it lies within ``eps_m`` of a member, and it grows the
region further only if it has at least ``min_neighbors`` neighbours (DBSCAN's core points).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import chain

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components
from scipy.spatial import cKDTree

from latte_ros.geometry import sight_axes


@dataclass(frozen=True)
class ClusterConfig:
    eps_m: float = 0.6
    min_neighbors: int = 3
    z_scale: float = 0.5              # vertical gaps count this much: beams sample objects in
                                      # sparse horizontal lines, roofs at grazing angles
    search_radius_m: float = 8.0      # prune to this BEV radius around the click
    snap_tolerance_m: float = 1.0     # a click this close (3D) to a non-ground point snaps to it
    voxel_m: float = 0.1              # downsample the neighbourhood (0: off); members map back
    fragment_points: int = 30         # a region this small is a fragment of a grazing face...
    grazing_radial_scale: float = 0.3  # ...so it is regrown with gaps along the ray shrunk by this
    # a click on a stray point (a wheel glimpsed under another car, a speck of spray) grows no
    # object; it goes to the nearest core point this close (BEV) instead, whose region is one
    stray_points: int = 2
    stray_snap_m: float = 2.5
    # "frontier": breadth-first from the seed, fast when the object is a small part of the
    # neighbourhood (a click in a scan: 0.7 ms against 6.2 ms on kitti_raw); "graph": every
    # neighbour pair at once, then scipy's breadth-first order, fast when it is most of it (a
    # tracker's re-fit in its box's crop: 3.6 ms against 7.2 ms). The same region either way.
    growth: str = "frontier"


FLAT_RING_SLOPE = 0.25  # height over width below which a fragment is one ring of a roof


class ClickError(ValueError):
    """A click that does not land on an object (empty space, ground, NaN)."""


def voxel_representatives(points_xyz: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(indices of one point per voxel, voxel id of every point)."""
    keys = np.floor(points_xyz[:, :3] / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    # one int64 per voxel: a 1-D unique is an order of magnitude faster than unique(axis=0)
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, first, inverse = np.unique(flat, return_index=True, return_inverse=True)
    return first, inverse.reshape(-1)


def grow_region(points_xyz: np.ndarray, seed_index: int, eps_m: float, min_neighbors: int) -> np.ndarray:
    """Indices of the region grown from ``seed_index`` (breadth-first, DBSCAN-like)."""
    tree = cKDTree(points_xyz)
    member = np.zeros(len(points_xyz), dtype=bool)
    member[seed_index] = True
    frontier = np.array([seed_index])
    while len(frontier):
        neighbours = tree.query_ball_point(points_xyz[frontier], eps_m)
        counts = np.fromiter((len(found) for found in neighbours), dtype=np.int64, count=len(frontier))
        # the seed always expands (a click on a sparse object must still give a cluster); it is
        # in the first frontier only, since members never re-enter
        grows = (counts - 1 >= min_neighbors) | (frontier == seed_index)
        if not grows.any():
            break
        reached = np.fromiter(chain.from_iterable(neighbours[grows]), dtype=np.int64)
        frontier = np.unique(reached[~member[reached]])
        member[frontier] = True
    return np.flatnonzero(member)


def grow_region_graph(points_xyz: np.ndarray, seed_index: int, eps_m: float, min_neighbors: int) -> np.ndarray:
    """``grow_region``'s region from all neighbour pairs at once: an edge leads out of every
    point that expands (a core point, or the seed) to each of its neighbours."""
    pairs = cKDTree(points_xyz).query_pairs(eps_m, output_type="ndarray")
    count = len(points_xyz)
    expands = np.bincount(pairs.ravel(), minlength=count) >= min_neighbors
    expands[seed_index] = True
    first, second = pairs[:, 0], pairs[:, 1]
    sources = np.concatenate([first[expands[first]], second[expands[second]]])
    targets = np.concatenate([second[expands[first]], first[expands[second]]])
    graph = csr_matrix((np.ones(len(sources), dtype=np.int8), (sources, targets)), shape=(count, count))
    return np.sort(breadth_first_order(graph, seed_index, directed=True, return_predecessors=False))


def _core(local: np.ndarray, candidates: np.ndarray, config: ClusterConfig) -> np.ndarray:
    """Which of the ``candidates`` are core points (at least ``min_neighbors`` within eps)."""
    # neighbours of the candidates can only lie within eps of them: count over that patch only
    low, high = local[candidates].min(axis=0) - config.eps_m, local[candidates].max(axis=0) + config.eps_m
    patch = local[np.all((local >= low) & (local <= high), axis=1)]
    counts = cKDTree(patch).query_ball_point(local[candidates], config.eps_m, return_length=True) - 1
    return counts >= config.min_neighbors


def _core_seed(local: np.ndarray, cost: np.ndarray, nearest: int, config: ClusterConfig) -> int:
    """The nearest point to the click that is a core point (a stray point on a wheel or a
    roof edge would grow a tiny region); the nearest point if none is within tolerance."""
    candidates = np.flatnonzero(cost <= cost[nearest] + config.snap_tolerance_m)
    candidates = candidates[np.argsort(cost[candidates])][:64]
    core = candidates[_core(local, candidates, config)]
    return int(core[0]) if len(core) else nearest


def _nearest_object_seed(local: np.ndarray, bev: np.ndarray, stray: np.ndarray, config: ClusterConfig) -> int | None:
    """The core point nearest the click (BEV, within ``stray_snap_m``) outside the stray
    region it landed on; None if there is none."""
    candidates = np.setdiff1d(np.flatnonzero(bev <= config.stray_snap_m), stray)
    if not len(candidates):
        return None
    core = candidates[_core(local, candidates, config)]
    return int(core[np.argmin(bev[core])]) if len(core) else None


def cluster_from_click(nonground_xyz: np.ndarray, click_xyz: np.ndarray,
                       config: ClusterConfig = ClusterConfig()) -> np.ndarray:
    """Indices into ``nonground_xyz`` of the object under the click. Raises ClickError."""
    click = np.asarray(click_xyz, dtype=float).reshape(3)
    if not np.all(np.isfinite(click)):
        raise ClickError(f"click {click.tolist()} is not a finite point")
    points = np.asarray(nonground_xyz, dtype=float)[:, :3]
    if len(points) == 0:
        raise ClickError("the cloud has no non-ground points")
    near = np.flatnonzero(np.hypot(points[:, 0] - click[0], points[:, 1] - click[1]) <= config.search_radius_m)
    if len(near) == 0:
        raise ClickError(f"no non-ground point within {config.search_radius_m} m of the click")
    local = points[near] * np.array([1.0, 1.0, config.z_scale])
    click = click * np.array([1.0, 1.0, config.z_scale])
    # snapping: the nearest point in BEV, but only if it is close in 3D too (a click on the
    # ground at the object's foot snaps up; a click in empty space does not)
    bev = np.hypot(local[:, 0] - click[0], local[:, 1] - click[1])
    cost = bev + 0.5 * np.abs(local[:, 2] - click[2])
    nearest = int(np.argmin(cost))
    if bev[nearest] > config.snap_tolerance_m:
        raise ClickError(f"nearest non-ground point is {bev[nearest]:.2f} m from the click "
                         f"(tolerance {config.snap_tolerance_m} m): empty space or ground")
    seed = _core_seed(local, cost, nearest, config)
    region = _grow(local, seed, config)
    if len(region) <= config.stray_points and config.stray_snap_m > 0:
        snapped = _nearest_object_seed(local, bev, region, config)
        if snapped is not None:
            seed, region = snapped, _grow(local, snapped, config)
    if (len(region) < config.fragment_points and 0 < config.grazing_radial_scale < 1
            and _grazing(points[near[region]], click)):
        # A face seen at a grazing angle is sampled in columns far apart along the ray (one
        # azimuth step spans r*dphi/sin(angle)), while side-by-side objects are apart across it.
        regrown = _grow(shrink_along_ray(local, click, config.grazing_radial_scale), seed, config)
        region = regrown if len(regrown) > len(region) else region
    return near[region]


def _grazing(fragment_xyz: np.ndarray, toward: np.ndarray) -> bool:
    """Whether a fragment may be a piece of a surface seen at a grazing angle, whose next
    beam column or ring lies a gap further along the ray: a side face (no wider across the
    ray than deep along it; one column is a point in BEV) or a roof or bonnet (one flat
    ring). A face seen head-on over several rings, a person or a car's rear, is whole:
    what lies a gap behind it is another object."""
    ray, across_axis = sight_axes(toward)
    across = float(np.ptp(fragment_xyz[:, :2] @ across_axis))
    along = float(np.ptp(fragment_xyz[:, :2] @ ray))
    return across <= along or float(np.ptp(fragment_xyz[:, 2])) <= FLAT_RING_SLOPE * across


def _grow(local: np.ndarray, seed: int, config: ClusterConfig) -> np.ndarray:
    if config.growth not in GROWTH:
        raise ValueError(f"growth must be one of {', '.join(GROWTH)}, got {config.growth!r}")
    grow = GROWTH[config.growth]
    if config.voxel_m <= 0:
        return grow(local, seed, config.eps_m, config.min_neighbors)
    # row v of the downsampled cloud is voxel v, so region indices are voxel ids
    representatives, voxel_of = voxel_representatives(local, config.voxel_m)
    region = grow(local[representatives], int(voxel_of[seed]), config.eps_m, config.min_neighbors)
    in_region = np.zeros(len(representatives), dtype=bool)
    in_region[region] = True
    return np.flatnonzero(in_region[voxel_of])


GROWTH = {"frontier": grow_region, "graph": grow_region_graph}


def shrink_along_ray(local: np.ndarray, toward: np.ndarray, scale: float) -> np.ndarray:
    """``local`` with its component along the sensor-to-``toward`` ray (BEV) scaled by ``scale``."""
    ray = toward[:2] / max(float(np.hypot(toward[0], toward[1])), 1e-6)
    along = local[:, :2] @ ray
    shrunk = local.copy()
    shrunk[:, :2] -= (1.0 - scale) * along[:, None] * ray[None, :]
    return shrunk


def euclidean_labels(points_xyz: np.ndarray, eps_m: float = 0.6, voxel_m: float = 0.15,
                     z_scale: float = 0.5) -> np.ndarray:
    """Component id per point of the eps-neighbourhood graph (vertical gaps count ``z_scale``)."""
    points = np.asarray(points_xyz, dtype=float)[:, :3] * np.array([1.0, 1.0, z_scale])
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    representatives, voxel_of = voxel_representatives(points, voxel_m) if voxel_m > 0 else (
        np.arange(len(points)), np.arange(len(points)))
    reps = points[representatives]
    pairs = cKDTree(reps).query_pairs(eps_m, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(reps), len(reps)))
    _, label_of_rep = connected_components(graph, directed=False)
    return label_of_rep[voxel_of].astype(np.int64)  # voxel v's representative is row v of reps


def euclidean_clusters(points_xyz: np.ndarray, eps_m: float = 0.6, min_points: int = 10,
                       voxel_m: float = 0.15, z_scale: float = 0.5) -> list[np.ndarray]:
    """Connected components of the eps-neighbourhood graph; clusters of >= min_points points."""
    labels = euclidean_labels(points_xyz, eps_m, voxel_m, z_scale)
    if len(labels) == 0:
        return []
    order = np.argsort(labels, kind="stable")
    bounds = np.flatnonzero(np.diff(labels[order])) + 1
    return [group for group in np.split(order, bounds) if len(group) >= min_points]
