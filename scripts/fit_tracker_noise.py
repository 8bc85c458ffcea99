"""Fit the tracker's P0 from KITTI tracking labels and check its process noise Q.

Prints, per noise group (Car = Car/Van/Truck, Pedestrian, Cyclist), E[v^2] and E[a^2] of real
trajectories (the P0 velocity and acceleration variances: a new track knows neither), then
the mean one-step prediction error of the tracker over a grid of jerk values (Q), marking
the best and the shipped default, once with the labels as they are and once with 0.2 m of
noise added (what a fitted proposal measures). The best jerk moves from 64 (clean) to 8
(noisy); the default, 16, is within 8 % of the best in both. latte_ros.tracking.DEFAULT_NOISE
holds these numbers.
Run: .venv/bin/python scripts/fit_tracker_noise.py [../shared/data/kitti_tracking]
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from latte_ros.datasets.kitti import KittiTracking
from latte_ros.evaluation_tracking import evaluate_tracking
from latte_ros.tracking import DEFAULT_NOISE, TrackerConfig
from latte_ros.tracking_noise import fit_p0, trajectories

JERK_GRID = (4.0, 8.0, 16.0, 32.0, 64.0, 128.0)
REPORT_CLASS = {"Car": "Car", "Pedestrian": "Pedestrian", "Cyclist": "Cyclist"}


def main(root: Path) -> int:
    sequences = {s: KittiTracking(root, s) for s in KittiTracking.sequences(root)}
    runs = []
    for dataset in sequences.values():
        frames = [dataset.frame_labels(k) for k in range(len(dataset))]
        runs += trajectories([(f.stamp_ns, f.gt) for f in frames])
    fitted = fit_p0(runs)
    noise = dict(DEFAULT_NOISE)
    for group, fit in sorted(fitted.items()):
        print(f"P0 {group:<11} {fit.trajectories:4d} trajectories, {fit.samples:6d} samples: "
              f"velocity var {fit.velocity_var:7.2f} (m/s)^2, acceleration var {fit.acceleration_var:6.2f} (m/s^2)^2"
              f"  [default {DEFAULT_NOISE[group].p0_velocity_var}, {DEFAULT_NOISE[group].p0_acceleration_var}]")
        noise[group] = replace(noise[group], p0_velocity_var=round(fit.velocity_var, 1),
                               p0_acceleration_var=round(fit.acceleration_var, 1))
    for noise_std in (0.0, 0.2):  # accepted labels; proposals as noisy as a fit
        print(f"Q check, measurements with {noise_std} m noise: mean one-step centre error (m) per jerk std "
              f"(m/s^3), P0 as fitted")
        for group in sorted(fitted):
            errors = {}
            for jerk in JERK_GRID:
                trial = dict(noise, **{group: replace(noise[group], jerk_std=jerk)})
                config = TrackerConfig(noise=trial, measurement_std_m={"gt": max(noise_std, 0.05)})
                result = evaluate_tracking(sequences, config, noise_std_m=noise_std)
                errors[jerk] = result["classes"].get(REPORT_CLASS[group], {}).get("pred_center_error_m")
            best = min(errors, key=lambda j: errors[j])
            row = "  ".join(f"{j:g}:{e:.4f}" for j, e in errors.items())
            print(f"Q {group:<11} {row}  best {best:g} [default {DEFAULT_NOISE[group].jerk_std:g}]")
    return 0


if __name__ == "__main__":
    default = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_tracking"
    sys.exit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else default))
