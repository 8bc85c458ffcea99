"""The azimuth step a LiDAR sampled an object at, and the silhouette edges it implies."""

import numpy as np
import pytest

from conftest import box_surface, shared_path
from latte_ros.boxfit import fit_box
from latte_ros.datasets.kitti import KittiObject
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.oneclick import prepare
from latte_ros.sampling import azimuth_step_rad, range_roughness_m, rough_points, silhouette_edges, top_edge_z

STEP = np.deg2rad(0.2)


def _rear_face(range_m: float, width_m: float, phase: float, beams: int = 4) -> np.ndarray:
    """A flat rear face ``width_m`` wide straight ahead at ``range_m``, hit by rays every
    0.2 deg (offset by ``phase`` of a step) on ``beams`` beams, as a spinning LiDAR sees it."""
    half = np.arctan2(width_m / 2, range_m)
    azimuth = np.arange(-half - STEP, half + STEP, STEP) + phase * STEP
    azimuth = azimuth[np.abs(range_m * np.tan(azimuth)) <= width_m / 2]
    points = []
    for beam in range(beams):
        elevation = np.deg2rad(-1.0 - 0.4 * beam)
        y = range_m * np.tan(azimuth)
        z = np.hypot(range_m, y) * np.tan(elevation)
        points.append(np.column_stack([np.full_like(y, range_m), y, z]))
    return np.vstack(points)


def test_step_of_a_synthetic_scan_is_its_ray_spacing():
    frame = Synthetic(SyntheticConfig(frames=1, seed=7))[0]
    points = xyz_array(frame.points, np.float64)
    ahead = points[(points[:, 0] > 10) & (points[:, 0] < 20) & (np.abs(points[:, 1]) < 5)]
    assert azimuth_step_rad(ahead) == pytest.approx(STEP, rel=0.01)


def test_step_of_a_real_kitti_car_is_the_hdl64s():
    frame = KittiObject(shared_path("kitti_object"))[1]
    points = xyz_array(frame.points, np.float64)
    car = next(r for r in frame.gt if r.cls == "Car")
    step = azimuth_step_rad(points[car.box.contains(points)])
    assert np.rad2deg(step) == pytest.approx(0.18, abs=0.01)


def test_no_step_where_no_beam_has_two_points():
    column = np.column_stack([np.full(5, 20.0), np.zeros(5), np.linspace(-1.5, 0.0, 5)])
    assert azimuth_step_rad(column) is None
    assert azimuth_step_rad(column[:1]) is None


def test_silhouette_edges_lie_half_a_step_past_the_extreme_points():
    face = _rear_face(50.0, 1.78, 0.5)
    edges = silhouette_edges(face[:, :2], (0.0, 0.0), STEP)
    y = face[:, 1]
    assert edges[0, 1] == pytest.approx(y.min() - 25.0 * STEP, abs=1e-3)
    assert edges[1, 1] == pytest.approx(y.max() + 25.0 * STEP, abs=1e-3)
    assert np.hypot(*edges.T) == pytest.approx(np.hypot(face[[y.argmin(), y.argmax()], 0], y[[y.argmin(), y.argmax()]]))


def test_a_far_rear_is_boxed_as_wide_as_it_is_on_average_not_as_its_points_span():
    """A car 1.78 m wide 50 m ahead: 0.17 m between rays, so its points span up to a ray
    spacing less than the car, 0.09 m on average over where the rays fall; half a step past
    each side is on average where its edges are."""
    errors, spans = [], []
    for phase in np.linspace(0.05, 0.95, 10):
        face = _rear_face(50.0, 1.78, phase)
        box, _ = fit_box(face, -1.7, cls="Car")
        span = np.ptp(face[:, 1])
        assert box.size[1] == pytest.approx(span + 50.0 * STEP, abs=1e-3)
        errors.append(box.size[1] - 1.78)
        spans.append(span - 1.78)
    assert np.mean(spans) < -0.07  # what the points miss
    assert abs(np.mean(errors)) < 0.02 and np.mean(np.abs(errors)) < 0.6 * np.mean(np.abs(spans))


def test_no_step_in_points_scattered_through_a_volume():
    rng = np.random.default_rng(5)
    volume = np.column_stack([rng.uniform(10, 14, 400), rng.uniform(-0.8, 0.8, 400), rng.uniform(-1.3, -0.1, 400)])
    assert azimuth_step_rad(volume) is None
    box, _ = fit_box(volume, -1.7, cls="Car")
    assert box.size[1] == pytest.approx(np.ptp(volume[:, 1]), abs=0.02)


GROUND = -1.73  # z of the road under a LiDAR 1.73 m up


def _face_under_beams(range_m: float, top_m: float, step_deg: float, phase: float, width_m: float = 1.9) -> np.ndarray:
    """A vertical face straight ahead at ``range_m``, from the road to ``top_m`` above it, hit
    by beams every ``step_deg`` (offset by ``phase`` of a step) and rays every 0.2 deg."""
    half = np.arctan2(width_m / 2, range_m)
    azimuth = np.arange(-half, half, STEP)
    points = []
    for elevation in np.deg2rad(np.arange(-15.0, 15.0, step_deg) + phase * step_deg):
        z = range_m * np.tan(elevation)
        if GROUND <= z <= GROUND + top_m:
            points.append(np.column_stack([np.full_like(azimuth, range_m), range_m * np.tan(azimuth),
                                           np.full_like(azimuth, z)]))
    return np.vstack(points)


@pytest.mark.parametrize("step_deg", [2.0, 0.4])
def test_the_top_lies_half_a_beam_step_above_the_highest_points(step_deg):
    """A van's rear 2.2 m tall, 30 m ahead: between the highest beam that hit it and the next,
    which passed over, the top is on average half the beams' spacing up (16 beams 2 deg apart:
    0.52 m; 64: 0.1 m)."""
    seen, sampled = [], []
    for phase in np.linspace(0.05, 0.95, 10):
        face = _face_under_beams(30.0, 2.2, step_deg, phase)
        top = GROUND + 2.2
        estimate = top_edge_z(face)
        assert estimate is not None
        seen.append(face[:, 2].max() - top)
        sampled.append(estimate - top)
    rise = 30.0 * np.tan(np.deg2rad(step_deg))
    assert np.mean(seen) == pytest.approx(-0.5 * rise, abs=0.1 * rise)  # what the points miss
    assert abs(np.mean(sampled)) < 0.1 * rise and np.mean(np.abs(sampled)) < 0.6 * np.mean(np.abs(seen))


def test_no_top_step_on_a_roof_or_a_single_beam():
    # a car's roof 1.43 m up seen from above: its two highest beams cross the roof, at its
    # height, and the beams below them its rear
    y = np.linspace(-0.8, 0.8, 20)
    beams = []
    for elevation_deg in (-1.6, -2.0, -4.0, -6.0):
        elevation = np.deg2rad(elevation_deg)
        reach = max(-0.3 / np.tan(elevation), 8.5)  # the rear at 8.5 m, the roof at z -0.3 beyond it
        beams.append(np.column_stack([np.full_like(y, reach), y, np.full_like(y, reach * np.tan(elevation))]))
    roof = np.vstack(beams)
    assert np.ptp(roof[:40, 2]) < 1e-9  # the two highest beams are on the roof
    assert top_edge_z(roof) is None
    one_beam = _face_under_beams(30.0, 2.2, 2.0, 0.5)
    one_beam = one_beam[one_beam[:, 2] == one_beam[:, 2].max()]
    assert top_edge_z(one_beam) is None


def test_a_van_under_sparse_beams_is_guessed_a_van():
    """Under beams 2 deg apart, a 2.2 m van's rear 30 m away shows 1.15-2.1 m of height: most
    often a car's (under 1.95 m). Its likely top, half a step above its points, is a van's."""
    guesses, seen = [], []
    for phase in np.linspace(0.05, 0.95, 10):
        face = _face_under_beams(30.0, 2.2, 2.0, phase)
        guesses.append(fit_box(face, GROUND)[1])
        seen.append(face[:, 2].max() - GROUND)
    assert sum(height > 1.95 for height in seen) <= 2  # by its points alone, a van 2 times in 10
    assert guesses.count("Van") >= 7  # measured 7
    assert set(guesses) <= {"Van", "Car"}


def _scanned_face(range_m: float, noise_m: float, seed: int = 0) -> np.ndarray:
    """A flat face 4 m wide across the line of sight, 15 deg off square, ``range_m`` out,
    scanned by 8 beams 0.4 deg apart with rays every 0.2 deg; range noise ``noise_m`` (sigma)."""
    rng = np.random.default_rng(seed)
    normal = np.array([np.cos(np.deg2rad(15.0)), np.sin(np.deg2rad(15.0))])
    points = []
    for elevation in np.deg2rad(-1.0 - 0.4 * np.arange(8)):
        for azimuth in np.arange(-np.arctan2(2.0, range_m), np.arctan2(2.0, range_m), STEP):
            ray = np.array([np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation), np.sin(elevation)])
            distance = range_m / (ray[:2] @ normal) + rng.normal(0.0, noise_m)
            points.append(distance * ray)
    return np.array(points)


@pytest.mark.parametrize("noise_m", [0.015, 0.095])
def test_roughness_is_the_range_noise_along_each_beam(noise_m):
    """Along a flat face the second difference of range between neighbouring rays is the
    noise alone: sqrt(6) sigma wide, 1.65 sigma its median absolute value."""
    for range_m in (8.0, 30.0):
        assert range_roughness_m(_scanned_face(range_m, noise_m)) == pytest.approx(1.65 * noise_m, rel=0.15)
    assert range_roughness_m(_scanned_face(10.0, 0.0)) < 1e-3  # the face's own curve in range: nothing
    assert range_roughness_m(_scanned_face(10.0, 0.1)[:2]) is None
    column = np.column_stack([np.full(5, 20.0), np.zeros(5), np.linspace(-1.5, 0.0, 5)])
    assert range_roughness_m(column) is None  # no beam has three points
    # a box's faces sampled on an even grid, as off a mesh: no spinning LiDAR's beams to follow
    assert range_roughness_m(box_surface((12.0, 4.0), (4.2, 1.8, 1.5), -1.7)) is None


def test_cars_are_smooth_and_bushes_rough_in_the_synthetic_scene_and_real_cars_are_smooth():
    frame = Synthetic(SyntheticConfig(frames=1, seed=7))[0]
    points, instance = xyz_array(frame.points, np.float64), frame.extra["point_instance"]
    vegetation = [t.instance for t in Synthetic(SyntheticConfig(frames=1, seed=7)).static if t.cls == "vegetation"]
    rough = {kind: [range_roughness_m(points[instance == i]) for i in ids if (instance == i).sum() >= 30]
             for kind, ids in (("vegetation", vegetation), ("vehicle", [g.track_id for g in frame.gt
                                                                        if g.cls in ("Car", "Van", "Truck")]))}
    rough = {kind: [r for r in values if r is not None] for kind, values in rough.items()}
    assert len(rough["vegetation"]) >= 5 and len(rough["vehicle"]) >= 5
    assert min(rough["vegetation"]) > 0.1 > 0.05 > max(rough["vehicle"]), rough
    kitti = KittiObject(shared_path("kitti_object"))
    cars = [(f, g) for f in kitti for g in f.gt if g.cls == "Car"]
    # their non-ground points, as the proposals see them (0.032 and 0.020, kitti_object 000002)
    measured = [range_roughness_m(p[g.box.contains(p)]) for f, g in cars
                for p in [prepare(xyz_array(f.points, np.float64)).nonground_xyz]]
    measured = [r for r in measured if r is not None]
    assert len(measured) >= 2 and max(measured) < 0.05, measured


def test_rough_points_are_the_bushs_half_of_a_face_and_none_of_the_smooth_half():
    smooth, rough = _scanned_face(12.0, 0.015, seed=1), _scanned_face(12.0, 0.1, seed=2)
    face = np.vstack([smooth[smooth[:, 1] < 0.0], rough[rough[:, 1] >= 0.0]])
    marked = rough_points(face, 0.1)
    left = face[:, 1] < 0.0
    # the voxels along the seam hold both
    assert marked[left & (face[:, 1] < -0.3)].mean() == 0.0
    assert marked[~left & (face[:, 1] > 0.3)].mean() > 0.8
    assert not rough_points(box_surface((12.0, 4.0), (4.2, 1.8, 1.5), -1.7), 0.1).any()  # no beams
