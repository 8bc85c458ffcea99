"""Fit the tracker's P0 from labelled trajectories and check its process noise Q.

P0: at birth a track knows only its position, so the initial velocity and acceleration
estimates are 0 and their variances are E[v^2] and E[a^2] over real objects. Both come from
Savitzky-Golay derivatives of each trajectory (raw finite differences of labels are
dominated by label noise: the second difference of 5 cm noise at 10 Hz is ~12 m/s^2).
Q: the jerk that minimises the filter's own one-step prediction error, by grid search.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from latte_ros.labels import LabelRecord

NOISE_GROUPS = {"Car": "Car", "Van": "Car", "Truck": "Car", "Pedestrian": "Pedestrian",
                "Person_sitting": "Pedestrian", "Cyclist": "Cyclist"}


@dataclass
class Trajectory:
    track_id: int
    cls: str
    stamps_ns: np.ndarray   # (N,)
    xy: np.ndarray          # (N, 2) BEV centre, m


@dataclass
class FittedP0:
    group: str
    trajectories: int
    samples: int
    velocity_var: float      # (m/s)^2, per axis
    acceleration_var: float  # (m/s^2)^2, per axis


def trajectories(frames: list[tuple[int, list[LabelRecord]]], min_length: int = 2) -> list[Trajectory]:
    """Contiguous runs of each GT track id: (stamp_ns, records) per frame in time order. A run
    breaks where the object is missing for a frame (its gap would look like a jump)."""
    runs: dict[int, list[tuple[int, LabelRecord]]] = {}
    out: list[Trajectory] = []
    last_seen: dict[int, int] = {}
    for index, (stamp, records) in enumerate(frames):
        for record in records:
            if record.box is None or record.track_id < 0 or record.cls not in NOISE_GROUPS:
                continue
            if last_seen.get(record.track_id, index - 1) != index - 1:
                _close(runs.pop(record.track_id, []), out, min_length)
            runs.setdefault(record.track_id, []).append((stamp, record))
            last_seen[record.track_id] = index
    for run in runs.values():
        _close(run, out, min_length)
    return out


def _close(run: list[tuple[int, LabelRecord]], out: list[Trajectory], min_length: int) -> None:
    if len(run) >= min_length:
        out.append(Trajectory(run[0][1].track_id, run[0][1].cls, np.array([s for s, _ in run]),
                              np.array([r.box.center[:2] for _, r in run])))


def fit_p0(runs: list[Trajectory], window: int = 9, polyorder: int = 2) -> dict[str, FittedP0]:
    """E[v^2], E[a^2] per noise group over trajectories at least ``window`` frames long."""
    velocity: dict[str, list[np.ndarray]] = {}
    acceleration: dict[str, list[np.ndarray]] = {}
    counts: dict[str, int] = {}
    for run in runs:
        if len(run.xy) < window:
            continue
        dt = float(np.median(np.diff(run.stamps_ns))) / 1e9
        group = NOISE_GROUPS[run.cls]
        velocity.setdefault(group, []).append(savgol_filter(run.xy, window, polyorder, deriv=1, delta=dt, axis=0))
        acceleration.setdefault(group, []).append(savgol_filter(run.xy, window, polyorder, deriv=2, delta=dt,
                                                                axis=0))
        counts[group] = counts.get(group, 0) + 1
    fitted = {}
    for group in velocity:
        v, a = np.vstack(velocity[group]), np.vstack(acceleration[group])
        fitted[group] = FittedP0(group, counts[group], len(v), float(np.mean(v ** 2)), float(np.mean(a ** 2)))
    return fitted
