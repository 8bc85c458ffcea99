"""The azimuth step a LiDAR sampled an object at, and the silhouette edges it implies."""

import numpy as np
import pytest

from conftest import shared_path
from latte_ros.boxfit import fit_box
from latte_ros.datasets.kitti import KittiObject
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.sampling import azimuth_step_rad, silhouette_edges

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
