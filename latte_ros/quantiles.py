"""Percentiles and medians of small 1-D samples, as numpy gives them, without its overhead.

``np.percentile`` spends about 110 us on its general machinery (axes, methods, NaN checks)
for a few hundred values, which a partition does in 5; the LiDAR proposals take several per
cluster, for 60 clusters a frame (on kitti_raw, 34 ms of a frame's 290). These give the same
values, bit for bit, as numpy's default ("linear") method on finite samples.
"""

from __future__ import annotations

import math

import numpy as np


def percentile(values: np.ndarray, q: float) -> float:
    """The ``q``-th percentile (0-100) of finite ``values``, as ``np.percentile`` computes it."""
    sample = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(sample) == 0:
        raise ValueError("percentile of an empty sample")
    if not 0.0 <= q <= 100.0:
        raise ValueError(f"percentile must be within 0-100, got {q}")
    position = (len(sample) - 1) * (q / 100.0)
    below = int(math.floor(position))  # at most len - 1: q is at most 100
    above = min(below + 1, len(sample) - 1)
    ordered = np.partition(sample, (below, above))
    low, high = float(ordered[below]), float(ordered[above])
    weight = position - below
    # numpy's interpolation, from the nearer end so that it is exact at either one
    return high - (high - low) * (1.0 - weight) if weight >= 0.5 else low + (high - low) * weight


def median(values: np.ndarray) -> float:
    """The median of finite ``values``, as ``np.median`` computes it."""
    sample = np.asarray(values, dtype=np.float64).reshape(-1)
    count = len(sample)
    if count == 0:
        raise ValueError("median of an empty sample")
    half = count // 2
    if count % 2:
        return float(np.partition(sample, half)[half])
    ordered = np.partition(sample, (half - 1, half))
    return float(np.mean(ordered[half - 1:half + 1]))
