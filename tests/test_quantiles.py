"""The fast percentile and median give numpy's values, bit for bit, on real cluster samples."""

import numpy as np
import pytest

from conftest import shared_path
from latte_ros.datasets.kitti import KittiObject
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.quantiles import median, percentile

QUANTILES = (0.0, 2.0, 5.0, 25.0, 50.0, 75.0, 80.0, 95.0, 100.0, 33.3)


def _samples(rng: np.random.Generator) -> list[np.ndarray]:
    """Samples of the sizes the proposals take: 1-500 values, ties, negative, rounded."""
    samples = [rng.normal(size=n) * scale for n in (1, 2, 3, 4, 7, 64, 301, 500) for scale in (0.01, 30.0)]
    samples += [np.round(rng.uniform(-2, 2, size=50), 1), np.full(9, 1.5), np.arange(10.0)]
    return samples


@pytest.mark.parametrize("q", QUANTILES)
def test_percentile_is_numpys_on_synthetic_samples(q):
    for sample in _samples(np.random.default_rng(int(q * 10))):
        assert percentile(sample, q) == np.percentile(sample, q)


def test_median_is_numpys_on_synthetic_samples():
    for sample in _samples(np.random.default_rng(3)):
        assert median(sample) == np.median(sample)


def test_percentile_and_median_are_numpys_on_a_real_scan():
    root = shared_path("kitti_object")
    frame = next(iter(KittiObject(root)))
    points = xyz_array(frame.points, np.float64)
    heights = points[:, 2]
    ranges = np.hypot(points[:, 0], points[:, 1])
    rng = np.random.default_rng(0)
    for size in (10, 200, 5000, len(points)):
        pick = rng.choice(len(points), size=size, replace=False)
        for values in (heights[pick], ranges[pick]):
            assert median(values) == np.median(values)
            for q in QUANTILES:
                assert percentile(values, q) == np.percentile(values, q)


def test_empty_samples_and_quantiles_out_of_range_are_refused():
    with pytest.raises(ValueError, match="empty"):
        percentile(np.array([]), 50)
    with pytest.raises(ValueError, match="empty"):
        median(np.array([]))
    with pytest.raises(ValueError, match="0-100"):
        percentile(np.arange(3.0), 101)
