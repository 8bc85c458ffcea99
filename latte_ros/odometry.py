"""The LiDAR's motion from its own scans, for sources without poses (KISS-ICP, scan to map).

A tracker in the sensor frame of a moving LiDAR sees every parked car move; person
candidates (``lidar_proposals``) are only reported once they move in a world frame. A bag
without odometry in /tf, or a KITTI raw drive without OXTS, gets that world frame here:
``ScanOdometry.register`` aligns each scan's non-ground points to a local voxel map of the
scans before it (KISS-ICP: point-to-point ICP with an adaptive threshold and a robust
kernel) and returns ``T_world_from_lidar``, the world being the first scan's LiDAR frame.

Non-ground points because a ground plane sampled in rings that travel with the sensor pulls
ICP towards standing still: on the synthetic street driving at 8 m/s, all points drift
0.5-0.6 m in 15 frames, non-ground points 0.05-0.08 m (``benchmarks/bench_scan_odometry.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from kiss_icp.config import load_config
from kiss_icp.kiss_icp import KissICP


@dataclass(frozen=True)
class ScanOdometryConfig:
    voxel_size_m: float = 1.0  # of the local map (KISS-ICP's max_range / 100 for a 100 m scan)
    max_range_m: float = 100.0
    min_range_m: float = 1.0  # the ego vehicle's own returns stay out
    max_points_per_voxel: int = 20
    initial_threshold_m: float = 2.0  # correspondence distance before the adaptive threshold has a motion
    min_motion_m: float = 0.1  # motions the adaptive threshold learns from
    max_iterations: int = 500
    convergence: float = 1e-4
    threads: int = 1  # 1: the same poses on every run (a parallel reduction sums in any order)
    min_points: int = 200  # fewer non-ground points: not registered, the last motion carried on
    max_speed_mps: float = 70.0  # a registration implying more is taken for a failure ...
    max_turn_dps: float = 180.0  # ... as is one turning faster


def _kiss_config(config: ScanOdometryConfig):
    kiss = load_config(None)
    kiss.data.max_range, kiss.data.min_range, kiss.data.deskew = config.max_range_m, config.min_range_m, False
    kiss.mapping.voxel_size, kiss.mapping.max_points_per_voxel = config.voxel_size_m, config.max_points_per_voxel
    kiss.registration.max_num_iterations = config.max_iterations
    kiss.registration.convergence_criterion = config.convergence
    kiss.registration.max_num_threads = config.threads
    kiss.adaptive_threshold.initial_threshold = config.initial_threshold_m
    kiss.adaptive_threshold.min_motion_th = config.min_motion_m
    return kiss


def _turn_deg(T: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(T[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))))


class ScanOdometry:
    """Feed it every scan of a sequence in stamp order; ``register`` gives each one's pose.

    A scan it cannot register (too few points, an implausible jump, an older stamp) is given
    the pose the last motion predicts and leaves the map as it was; ``failures`` counts them.
    """

    def __init__(self, config: ScanOdometryConfig = ScanOdometryConfig()) -> None:
        self.config = config
        self._icp = KissICP(_kiss_config(config))
        self.last_stamp_ns: int | None = None
        self.failures = 0
        self.last_failure = ""

    @property
    def T_world_from_lidar(self) -> np.ndarray:
        return self._icp.last_pose.copy()

    def register(self, nonground_xyz: np.ndarray, stamp_ns: int) -> np.ndarray:
        """``T_world_from_lidar`` (4x4) of the scan whose non-ground points (LiDAR frame, m)
        are ``nonground_xyz``, taken at ``stamp_ns``."""
        xyz = np.asarray(nonground_xyz, dtype=np.float64).reshape(-1, 3)
        xyz = xyz[np.all(np.isfinite(xyz), axis=1)]
        previous = self.last_stamp_ns
        if previous is not None and stamp_ns <= previous:
            return self._fail(f"stamp {stamp_ns} is not after the last scan's {previous}")
        self.last_stamp_ns = stamp_ns
        icp = self._icp
        guess = icp.last_pose @ icp.last_delta  # constant motion
        if len(xyz) < self.config.min_points:
            return self._fail(f"{len(xyz)} non-ground points, under min_points {self.config.min_points}", guess)
        source, map_points = icp.voxelize(icp.preprocessor.preprocess(xyz, np.zeros(0), icp.last_delta))
        sigma = icp.adaptive_threshold.get_threshold()
        new_pose = icp.registration.align_points_to_map(points=source, voxel_map=icp.local_map, initial_guess=guess,
                                                        max_correspondance_distance=3 * sigma, kernel=sigma)
        step = np.linalg.inv(icp.last_pose) @ new_pose
        if previous is not None:  # (the first scan starts the map where it is)
            dt_s = (stamp_ns - previous) / 1e9
            speed_mps, turn_dps = np.linalg.norm(step[:3, 3]) / dt_s, _turn_deg(step) / dt_s
            if speed_mps > self.config.max_speed_mps or turn_dps > self.config.max_turn_dps:
                return self._fail(f"its registration implies {speed_mps:.0f} m/s, {turn_dps:.0f} deg/s", guess)
        icp.adaptive_threshold.update_model_deviation(np.linalg.inv(guess) @ new_pose)
        icp.local_map.update(map_points, new_pose)
        icp.last_delta, icp.last_pose = step, new_pose
        return self.T_world_from_lidar

    def _fail(self, reason: str, predicted: np.ndarray | None = None) -> np.ndarray:
        """The pose the last motion predicts (``predicted``; None: the scan is not after the
        last one, whose pose it gets)."""
        self.failures += 1
        self.last_failure = reason
        if predicted is not None:
            self._icp.last_pose = predicted
        return self.T_world_from_lidar
