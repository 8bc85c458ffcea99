"""Ground removal: the paper's iterative plane fit, per polar segment, vectorized over sectors.

Each segment (azimuth sector x range bin) is seeded with its lowest points, a plane is fit
(normal = smallest singular vector of the seeds' covariance), points within
``distance_threshold_m`` are re-selected, and the fit repeats ``iterations`` times. A
segment whose plane is too steep, too sparse or too high above the ground seen nearer the
sensor (a car side, a wall) inherits the plane of the segment inside it, so slopes and curbs
survive while objects are not swallowed. The sensor height and tilt come from the data.

The range bins are fitted from the sensor outwards, and each segment's fit takes in, at a
small weight, the outermost ground ring of the segment inside it. Where a segment holds one
ring of returns (a 16- or 32-beam LiDAR, or far out), its own points lie on an arc, which
cannot show how the ground rises away from the sensor; the ring inside it does.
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
    # each segment's fit takes in the ground of the segment inside it within anchor_band_m of its
    # farthest, at anchor_weight per point: enough to set the tilt an arc of one ring leaves
    # open, too little to move a plane that the segment's own rings set
    anchor_band_m: float = 1.0
    anchor_weight: float = 0.01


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


def segment_index(points_xyz: np.ndarray, config: GroundConfig, reach: np.ndarray | None = None) -> np.ndarray:
    """Each point's segment (range bin x sectors + sector); ``reach``: their BEV ranges, where
    the caller has them."""
    x, y = points_xyz[:, 0], points_xyz[:, 1]
    sector = ((np.arctan2(y, x) + np.pi) / (2 * np.pi) * config.sectors).astype(np.int64) % config.sectors
    # the edges a point's range reaches, past the first: a few vectorized comparisons beat a
    # binary search per point
    inner_edges = np.asarray(config.range_edges_m)[1:-1, None]
    ring = ((np.hypot(x, y) if reach is None else reach)[None, :] >= inner_edges).sum(axis=0)
    return ring * config.sectors + sector


_MOMENT_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))  # the covariance's upper triangle


def _fit_planes(about: np.ndarray, reference: np.ndarray, segment: np.ndarray, selected: np.ndarray, count: int,
                weights: np.ndarray | None = None):
    """Least-squares planes of the selected points of every segment at once, from their
    moments; ``about``: the points as (3, N) rows x, y, z less their segment's ``reference``
    point (there the second moments have no large terms to cancel)."""
    index = np.flatnonzero(selected)
    s = np.take(segment, index)
    p = np.take(about, index, axis=1)
    w = None if weights is None else np.take(weights, index)
    n = np.bincount(s, w, minlength=count).astype(float)
    safe = np.where(n > 0, n, 1.0)
    mean = np.stack([np.bincount(s, p[k] if w is None else w * p[k], minlength=count) for k in range(3)],
                    axis=1) / safe[:, None]
    weighted = p if w is None else p * w
    cov = np.empty((count, 3, 3))
    for i, j in _MOMENT_PAIRS:
        cov[:, i, j] = cov[:, j, i] = np.bincount(s, weighted[i] * p[j], minlength=count) / safe - mean[:, i] * mean[:, j]
    _, vectors = np.linalg.eigh(cov + np.eye(3) * 1e-9)
    normals = vectors[:, :, 0]  # eigenvector of the smallest eigenvalue = smallest singular vector
    normals *= np.where(normals[:, 2] < 0, -1.0, 1.0)[:, None]
    centroid = mean + reference
    return normals, np.einsum("ij,ij->i", normals, centroid), n, centroid


def segment_ground(points_xyz: np.ndarray, config: GroundConfig = GroundConfig()) -> GroundResult:
    """Ground mask and per-segment planes of an (N, 3) cloud in the sensor frame (z up)."""
    # (3, N) rows x, y, z: contiguous rows make the masks, products and tests below fast
    coords = np.ascontiguousarray(np.asarray(points_xyz, dtype=np.float64)[:, :3].T)
    finite = np.isfinite(coords).all(axis=0)
    if not finite.all():
        coords = np.where(finite, coords, 0.0)
    points = coords.T
    sectors, bins = config.sectors, len(config.range_edges_m) - 1
    reach = np.hypot(coords[0], coords[1])
    segment = segment_index(points, config, reach)
    segment[~finite] = 0
    planes = _Planes.empty(bins * sectors)
    # non-finite rows sort first and belong to no bin; a stable sort of 16-bit keys is a radix
    # sort, 7x faster than of 64-bit ones
    keyed = np.where(finite, segment, -1).astype(np.int16 if bins * sectors < 2 ** 15 else np.int64)
    by_bin = np.argsort(keyed, kind="stable")
    bin_starts = np.searchsorted(keyed[by_bin], np.arange(bins + 1) * sectors)
    distance = np.empty(len(segment))
    anchors, anchor_sector = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    for b in range(bins):
        members = by_bin[bin_starts[b]:bin_starts[b + 1]]
        sector = segment[members] - b * sectors
        local, by_sector, fitted = _fit_bin(coords, members, sector, anchors, anchor_sector, config)
        _validate_bin(planes, fitted, b, config)
        here = planes.bin(b, sectors)
        distance[members] = _plane_distance(local, sector, here.normals, here.offsets)
        outer = _outer_ring(distance[members], reach[members], sector, by_sector, here, config)
        # a sector with no ground in this bin hands on the ring inside it
        handed_on = np.isin(anchor_sector, sector[outer], invert=True)
        anchors = np.concatenate([anchors[handed_on], members[outer]])
        anchor_sector = np.concatenate([anchor_sector[handed_on], sector[outer]])
    unset = ~planes.known
    planes.fill_unset()
    # the rows whose plane came only now: segments with none inside them, and non-finite rows
    # (zeroed, in segment 0)
    redo = np.flatnonzero(~finite | np.take(unset, segment))
    distance[redo] = _plane_distance(coords[:, redo], segment[redo], planes.normals, planes.offsets)
    ground = finite & (distance < config.distance_threshold_m)
    height, tilt = _sensor_pose(planes.normals, planes.offsets, planes.valid, config)
    return GroundResult(ground, planes.normals, planes.offsets, planes.valid, segment, distance, height, tilt, config)


def _plane_distance(rows: np.ndarray, segment: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Signed distance of each point (``rows``: (3, N) x, y, z) above its segment's plane
    (``np.take`` of each normal component gathers several times faster than fancy indexing)."""
    components = normals.T
    return (np.take(components[0], segment) * rows[0] + np.take(components[1], segment) * rows[1]
            + np.take(components[2], segment) * rows[2] - np.take(offsets, segment))


@dataclass
class _Planes:
    """Every segment's plane n . p = d as the bins are fitted outwards; ``known``: a plane is
    set (its own, or one inherited from the segment inside it)."""

    normals: np.ndarray
    offsets: np.ndarray
    valid: np.ndarray
    known: np.ndarray

    @classmethod
    def empty(cls, count: int) -> "_Planes":
        normals = np.zeros((count, 3))
        normals[:, 2] = 1.0
        return cls(normals, np.zeros(count), np.zeros(count, dtype=bool), np.zeros(count, dtype=bool))

    def bin(self, b: int, sectors: int) -> "_Planes":
        index = slice(b * sectors, (b + 1) * sectors)
        return _Planes(self.normals[index], self.offsets[index], self.valid[index], self.known[index])

    def fill_unset(self) -> None:
        """Segments with no plane inside them either take the median of the valid planes."""
        normal, offset = _median_plane(self.normals, self.offsets, self.valid)
        self.normals[~self.known], self.offsets[~self.known] = normal, offset


def _fit_bin(coords: np.ndarray, members: np.ndarray, sector: np.ndarray, anchors: np.ndarray,
             anchor_sector: np.ndarray, config: GroundConfig):
    """One range bin's sectors: (its points as (3, n) rows, their order by sector then
    height, and the planes as (normals, offsets, support, centroid)).

    Each sector is seeded with its lowest points. The outermost ground of the sector inside
    it (``anchors``) is fitted with them at ``anchor_weight``: where the bin's own ground
    spans an area it sets the plane, but a sector holding a single ring (a sparse LiDAR, or
    far out) cannot show how the ground rises away from the sensor, and the ring inside it
    then does."""
    sectors = config.sectors
    both = np.ascontiguousarray(coords[:, np.concatenate([members, anchors])])
    local = both[:, :len(members)]
    by_sector, own = _seeds(local[2], sector, config)
    both_sector = np.concatenate([sector, anchor_sector])
    reference = np.stack([np.bincount(sector, local[k], minlength=sectors) for k in range(3)], axis=1) / np.maximum(
        np.bincount(sector, minlength=sectors), 1)[:, None]
    about = both - np.take(reference.T, both_sector, axis=1)
    weights = np.concatenate([np.ones(len(members)), np.full(len(anchors), config.anchor_weight)]) \
        if len(anchors) else None
    fixed = np.ones(len(anchors), dtype=bool)
    for iteration in range(config.iterations):
        normals, offsets, _, centroid = _fit_planes(about, reference, both_sector, np.concatenate([own, fixed]), sectors,
                                                    weights)
        support = np.bincount(sector[own], minlength=sectors)  # the bin's own points: anchors make no plane
        if iteration + 1 < config.iterations:
            own = np.abs(_plane_distance(local, sector, normals, offsets)) < config.distance_threshold_m
    return local, by_sector, (normals, offsets, support, centroid)


def _seeds(z: np.ndarray, sector: np.ndarray, config: GroundConfig) -> tuple[np.ndarray, np.ndarray]:
    """(an order of the points by sector, then height; the seeds: in each sector, the points
    within ``seed_height_m`` of the mean of its ``seed_count`` lowest). One sort on a combined
    key gives lexsort's order at a fraction of its cost: heights span far less than the
    1000 m a sector adds."""
    sectors = config.sectors
    by_sector = np.argsort(sector * 1000.0 + np.clip(z, -400.0, 400.0))
    sorted_sector = sector[by_sector]
    starts = np.searchsorted(sorted_sector, np.arange(sectors))
    lowest = by_sector[np.arange(len(by_sector)) - starts[sorted_sector] < config.seed_count]
    lowest_mean = np.bincount(sector[lowest], z[lowest], minlength=sectors) / np.maximum(
        np.bincount(sector[lowest], minlength=sectors), 1)
    return by_sector, z < np.take(lowest_mean, sector) + config.seed_height_m


def _validate_bin(planes: _Planes, fitted, b: int, config: GroundConfig) -> None:
    """Keep bin ``b``'s planes that are plausible against the ones inside them; the others
    inherit the inner plane. The first bin with valid planes sets the reference: its
    sectors without one borrow the median of its planes."""
    normals, offsets, support, centroid = fitted
    sectors = config.sectors
    here = planes.bin(b, sectors)
    ok = (support >= config.min_points) & (normals[:, 2] >= np.cos(np.deg2rad(config.max_slope_deg)))
    if b > 0:
        inner = planes.bin(b - 1, sectors)
        edges = config.range_edges_m
        # height of this plane vs. the inner plane, both evaluated at this segment's centroid
        with np.errstate(divide="ignore", invalid="ignore"):
            z_here = (offsets - np.einsum("ij,ij->i", normals[:, :2], centroid[:, :2])) / normals[:, 2]
            z_inner = (inner.offsets - np.einsum("ij,ij->i", inner.normals[:, :2], centroid[:, :2])) / inner.normals[:, 2]
        allowed = config.max_step_m + config.max_step_per_m * 0.5 * (edges[b + 1] - edges[b - 1])
        turn = np.einsum("ij,ij->i", normals, inner.normals)
        plausible = (np.abs(z_here - z_inner) <= allowed) & (turn >= np.cos(np.deg2rad(config.max_normal_change_deg)))
        ok &= ~inner.known | plausible
        here.normals[:] = np.where(ok[:, None], normals, inner.normals)
        here.offsets[:] = np.where(ok, offsets, inner.offsets)
        here.known[:] = ok | inner.known
    else:
        here.normals[:], here.offsets[:], here.known[:] = normals, offsets, ok
    here.valid[:] = ok
    if ok.any() and not planes.known[:b * sectors].any() and not here.known.all():
        unset = ~here.known
        here.normals[unset], here.offsets[unset] = _median_plane(normals, offsets, ok)
        here.known[:] = True


def _outer_ring(distance: np.ndarray, reach: np.ndarray, sector: np.ndarray, by_sector: np.ndarray,
                planes: _Planes, config: GroundConfig) -> np.ndarray:
    """Mask of a bin's ground points within ``anchor_band_m`` of the farthest in their sector
    (``distance``: their height above their plane; ``reach``: their BEV range; ``by_sector``:
    an order sorting them by sector): what the next bin out fits with its own."""
    if len(reach) == 0:
        return np.zeros(0, dtype=bool)
    ground = (np.abs(distance) < config.distance_threshold_m) & np.take(planes.known, sector)
    ground_reach = np.where(ground, reach, -np.inf)[by_sector]
    starts = np.searchsorted(sector[by_sector], np.arange(config.sectors))
    farthest = np.maximum.reduceat(ground_reach, np.minimum(starts, len(reach) - 1))
    farthest[np.diff(np.append(starts, len(reach))) == 0] = -np.inf  # a sector with no points
    return ground & (reach >= np.take(farthest, sector) - config.anchor_band_m)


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
