"""Ground on sparse scans: where a range bin holds one ring, the ring inside it shows the slope."""

import numpy as np
import pytest

from latte_ros.datasets.synthetic import CLASS_IDS, Synthetic, SyntheticConfig
from latte_ros.datasets.synthetic_world import GroundModel
from latte_ros.ground import segment_ground
from latte_ros.msgs_util.pointcloud2 import xyz_array

SENSOR_HEIGHT_M = 1.73


def _ramp_z(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Level ground under the sensor rising at 6 % ahead of x = 10 m."""
    return -SENSOR_HEIGHT_M + 0.06 * np.maximum(0.0, x - 10.0) + 0.0 * y


# where the beams of a 16-beam LiDAR (2 deg apart, -15 deg lowest) 1.73 m up meet level ground,
# the last one nearer, as on the ramp: 3, 1, 2, 0, 1, 0 and 1 rings in the range bins past 5 m
RING_RANGES_M = (6.5, 7.5, 8.9, 10.9, 14.1, 19.8, 33.0, 60.0)


def _rings(ranges_m=RING_RANGES_M, noise_m: float = 0.01, step_deg: float = 0.2, seed: int = 0) -> np.ndarray:
    """One ring of returns per range on the ramp."""
    bearings = np.deg2rad(np.arange(-180.0, 180.0, step_deg))
    noise = np.random.default_rng(seed)
    rings = []
    for reach in ranges_m:
        x, y = reach * np.cos(bearings), reach * np.sin(bearings)
        rings.append(np.column_stack([x, y, _ramp_z(x, y) + noise.normal(0.0, noise_m, len(x))]))
    return np.vstack(rings)


def _car_side(center_x: float, center_y: float, seed: int = 1) -> np.ndarray:
    """A car's near side standing on the ramp, 0.3-1.5 m above it."""
    grid = np.random.default_rng(seed).uniform((-2.0, 0.3), (2.0, 1.5), size=(400, 2))
    x = center_x + grid[:, 0]
    return np.column_stack([x, np.full(len(x), center_y), _ramp_z(x, x) + grid[:, 1]])


def test_rings_of_a_sparse_lidar_on_a_slope_are_ground():
    # a bin holding one ring (or none) cannot show how the ground rises away from the sensor:
    # a plane through one arc may turn about it, and the rings 1-3 m up the ramp were lost
    points = _rings()
    result = segment_ground(points)
    ahead = points[:, 0] > 20.0
    assert result.ground[ahead].mean() > 0.99  # measured 1.000; with each bin's own rings alone 0.21
    assert result.ground.mean() > 0.97  # measured 0.995
    # its plane is the ramp's: a box bottom there stands on the ground, not under it
    for x in (33.0, 60.0):
        assert result.ground_z(x, 0.0) == pytest.approx(float(_ramp_z(np.array(x), 0.0)), abs=0.05)
    assert result.sensor_height_m == pytest.approx(SENSOR_HEIGHT_M, abs=0.03)


def test_a_car_on_the_sparse_slope_stays_off_the_ground():
    ground = _rings()
    car = _car_side(33.0, 3.0)
    result = segment_ground(np.vstack([ground, car]))
    assert not result.ground[len(ground):].any()
    assert result.ground[:len(ground)][ground[:, 0] > 20.0].mean() > 0.99
    assert result.ground_z(33.0, 3.9) == pytest.approx(float(_ramp_z(np.array(33.0), 0.0)), abs=0.05)


@pytest.mark.parametrize("beams", [16, 32])
def test_synthetic_street_from_a_sparse_lidar(beams):
    # the synthetic road rises 6 % past 22 m; a 16- or 32-beam scan has a ring or two per bin there
    frame = Synthetic(SyntheticConfig(frames=1, seed=11, beams=beams))[0]
    xyz = xyz_array(frame.points).astype(float)
    result = segment_ground(xyz)
    truth = frame.extra["point_class"] == CLASS_IDS["ground"]
    reach = np.hypot(xyz[:, 0], xyz[:, 1])
    far = truth & (reach > 28.0) & (reach < 52.0)
    assert result.ground[far].mean() > 0.9  # measured 0.932 (32), 0.969 (16); a plane per bin alone: 0.73, 0.69
    assert (result.ground & truth).sum() / truth.sum() > 0.99
    assert (result.ground & truth).sum() / result.ground.sum() > 0.95
    # what stands on it more than 0.3 m up is kept
    actors = np.isin(frame.extra["point_class"], [CLASS_IDS[c] for c in ("Car", "Pedestrian", "Cyclist")])
    above = actors & (xyz[:, 2] - GroundModel().height(xyz[:, 0], xyz[:, 1]) > 0.3)
    assert (~result.ground[above]).mean() > 0.99
