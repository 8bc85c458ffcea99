"""Scan odometry: the LiDAR's poses from its own scans, against the synthetic ego's exact
poses, on a real KITTI raw drive (no OXTS in ../shared), and through bad input."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.odometry import ScanOdometry, ScanOdometryConfig
from latte_ros.oneclick import prepare


def _nonground(frame) -> np.ndarray:
    return prepare(xyz_array(frame.points, np.float64)).nonground_xyz


def _yaw_deg(T: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(T[1, 0], T[0, 0])))


def test_poses_of_a_turning_drive_follow_the_exact_ones():
    """8 m/s turning at 6 deg/s for 2 s: measured at most 0.13 m and 0.09 deg off."""
    scene = Synthetic(SyntheticConfig(frames=20, seed=7, ego_speed_mps=8.0, ego_yaw_rate_dps=6.0))
    odometry = ScanOdometry()
    T_first = np.linalg.inv(scene.sampler.ego_poses[0])
    for frame in scene:
        T_estimated = odometry.register(_nonground(frame), frame.stamp_ns)
        error = np.linalg.inv(T_first @ scene.sampler.ego_poses[frame.index]) @ T_estimated
        assert np.linalg.norm(error[:3, 3]) < 0.3 and abs(_yaw_deg(error)) < 0.3, frame.index
    assert odometry.failures == 0
    assert np.linalg.norm(T_estimated[:2, 3]) > 14.0 and _yaw_deg(T_estimated) > 10.0  # it did move and turn


def test_a_real_kitti_raw_drive_is_put_together_by_its_poses():
    """No poses for this drive: its last scan, put in the first one's frame by its pose,
    lies on the first one's points closer than without the pose (the ego drives about 4 m)
    and closer than with the pose moved 0.3 m or turned 1 degree (measured: median gap
    0.18 m; 0.57 m without the pose, 0.21-0.32 m moved or turned)."""
    from conftest import shared_path

    from latte_ros.datasets import open_dataset

    drive = open_dataset(shared_path("kitti_raw_2011_09_26"))
    assert not drive.has_poses
    odometry = ScanOdometry()
    frames = list(drive)
    scans = [_nonground(frame) for frame in frames]
    poses = [odometry.register(xyz, frame.stamp_ns) for xyz, frame in zip(scans, frames)]
    first = cKDTree(scans[0])
    last_near = scans[-1][np.linalg.norm(scans[-1][:, :2], axis=1) < 30.0]

    def median_gap_m(T: np.ndarray) -> float:
        return float(np.median(first.query(last_near @ T[:3, :3].T + T[:3, 3])[0]))

    def moved(dx_m: float, dy_m: float, yaw_deg: float) -> np.ndarray:
        c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
        T = np.eye(4)
        T[:2, :2], T[:2, 3] = [[c, -s], [s, c]], (dx_m, dy_m)
        return T @ poses[-1]

    assert odometry.failures == 0
    assert 2.0 < poses[-1][0, 3] < 8.0  # forward, at a few m/s
    aligned = median_gap_m(poses[-1])
    assert aligned < 0.6 * median_gap_m(np.eye(4))
    for change in ((0.3, 0, 0), (-0.3, 0, 0), (0, 0.3, 0), (0, -0.3, 0), (0, 0, 1), (0, 0, -1)):
        assert aligned < median_gap_m(moved(*change)), change


def test_scans_it_cannot_register_carry_the_last_motion_on():
    scene = Synthetic(SyntheticConfig(frames=4, seed=7, ego_speed_mps=8.0))
    frames = list(scene)
    odometry = ScanOdometry()
    for frame in frames[:3]:
        T_last = odometry.register(_nonground(frame), frame.stamp_ns)
    step = 0.8  # m a frame
    assert T_last[0, 3] == pytest.approx(2 * step, abs=0.2)
    # empty, all-NaN and nearly empty scans: the pose the motion predicts, the map untouched
    period = frames[1].stamp_ns - frames[0].stamp_ns
    stamp = frames[2].stamp_ns
    for k, bad in enumerate((np.zeros((0, 3)), np.full((500, 3), np.nan), _nonground(frames[3])[:50]), start=1):
        T = odometry.register(bad, stamp + k * period)
        assert T[0, 3] == pytest.approx(T_last[0, 3] + k * step, abs=0.2 * k)
    assert odometry.failures == 3 and "min_points" in odometry.last_failure
    # a scan not after the last one gets the last pose
    assert np.allclose(odometry.register(_nonground(frames[3]), stamp), T)
    assert odometry.failures == 4 and "not after" in odometry.last_failure


def test_a_registration_faster_than_any_vehicle_is_refused():
    """The same 0.8 m step, stamped 1 ms apart: 800 m/s is not a motion, so the scan gets the
    prediction (standing still) and the map does not take it."""
    frames = list(Synthetic(SyntheticConfig(frames=2, seed=7, ego_speed_mps=8.0)))
    odometry = ScanOdometry()
    odometry.register(_nonground(frames[0]), 0)
    T = odometry.register(_nonground(frames[1]), 1_000_000)
    assert odometry.failures == 1 and "m/s" in odometry.last_failure
    assert np.allclose(T, np.eye(4))
    relaxed = ScanOdometry(replace(ScanOdometryConfig(), max_speed_mps=1e4))
    relaxed.register(_nonground(frames[0]), 0)
    assert relaxed.register(_nonground(frames[1]), 1_000_000)[0, 3] == pytest.approx(0.8, abs=0.2)


def test_a_driving_ego_without_poses_tracks_as_with_them():
    """The synthetic drive's frames stripped of their poses: with scan odometry the pipeline
    boxes the walking people its LiDAR finds (they are reported only once they move in a
    world frame) about as with the exact poses; without any pose, none."""
    from latte_ros.pipeline import PipelineConfig, PrelabelPipeline

    scene = Synthetic(SyntheticConfig(frames=20, seed=7, ego_speed_mps=8.0))
    frames = list(scene)

    def people_boxed(config: PipelineConfig, strip: bool) -> int:
        pipeline = PrelabelPipeline(None, config)
        boxed = 0
        for frame in frames:
            records = pipeline.run_frame(replace(frame, extra={}) if strip else frame)
            boxed += sum(r.cls in ("Pedestrian", "Cyclist") for r in records)
        return boxed

    exact = people_boxed(PipelineConfig(), strip=False)
    scanned = people_boxed(PipelineConfig(scan_odometry=True), strip=True)
    blind = people_boxed(PipelineConfig(), strip=True)
    assert blind == 0 and exact >= 10
    assert abs(scanned - exact) <= 0.2 * exact, (scanned, exact)


def test_prelabel_turns_scan_odometry_on_for_sequences_without_poses():
    """auto: the real kitti_raw drive (no OXTS here) gets it, the synthetic ego (exact poses)
    and a KITTI object split (unrelated snapshots) do not; on and off say so."""
    from conftest import shared_path

    from latte_ros.source_info import describe_source, use_scan_odometry

    drive = describe_source(str(shared_path("kitti_raw_2011_09_26")), 0)
    split = describe_source(str(shared_path("kitti_object")), 0)
    synthetic = describe_source("synthetic", 30)
    assert (drive.sequential, drive.has_poses, synthetic.has_poses, split.sequential) == (True, False, True, False)
    assert [use_scan_odometry("auto", info) for info in (drive, synthetic, split)] == [True, False, False]
    assert [use_scan_odometry("on", info) for info in (drive, synthetic, split)] == [True, True, False]
    assert not use_scan_odometry("off", drive)
    with pytest.raises(ValueError, match="auto, on or off"):
        use_scan_odometry("yes", drive)
