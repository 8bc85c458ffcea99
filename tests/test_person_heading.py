"""A cyclist's box lies along its bicycle, the principal axis of its points
(``boxfit.class_heading``); a pedestrian's keeps the L-shape search's heading."""

import numpy as np
import pytest

from latte_ros.boxfit import class_heading, fit_box, fit_box_to_prior, lshape_heading, pca_heading
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.evaluation import click_point_for
from latte_ros.geometry import Box3D, yaw_difference_mod_pi
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.oneclick import annotate_click, prepare


def _axis_error_deg(heading: float, yaw: float) -> float:
    """How far (deg) a rectangle heading (defined modulo pi/2) is from the object's axis."""
    error = np.rad2deg(yaw_difference_mod_pi(heading, yaw)) % 90.0
    return float(min(error, 90.0 - error))


def _yaw_error_deg(box_yaw: float, yaw: float) -> float:
    return float(abs(np.rad2deg(yaw_difference_mod_pi(box_yaw, yaw))))


def _synthetic_cyclists(seed: int, frames: int = 8):
    """(GT box, one-click result) for every cyclist with at least 10 points, class given."""
    for frame in Synthetic(SyntheticConfig(frames=frames, seed=seed)):
        prepared = prepare(xyz_array(frame.points, np.float64))
        for record in frame.gt:
            if record.cls != "Cyclist" or record.box.contains(prepared.points_xyz).sum() < 10:
                continue
            click = click_point_for(record.box, prepared.nonground_xyz)
            yield record.box, annotate_click(prepared.nonground_xyz, click, prepared.ground, cls="Cyclist",
                                             view=prepared.view)


@pytest.mark.parametrize("seed", [7, 13])
def test_one_click_cyclists_lie_along_their_bicycles(seed):
    errors, lshape_errors = [], []
    for truth, result in _synthetic_cyclists(seed):
        errors.append(_yaw_error_deg(result.box.yaw, truth.yaw))
        lshape_errors.append(_axis_error_deg(lshape_heading(result.cluster_xyz[:, :2]), truth.yaw))
    assert len(errors) >= 10
    # measured: 3.3 / 4.9 deg mean; the L-shape search's axes 8.6 / 13.3 even taking the better of its two
    assert np.mean(errors) < 6.0
    assert np.mean(errors) < 0.5 * np.mean(lshape_errors)


def _cyclist_points(yaw: float, centre=(9.0, 3.0), seed: int = 0) -> np.ndarray:
    """A bicycle 1.8 m long (a frame and wheels 0.1 m wide) under a rider whose shoulders
    are 0.6 m across and 0.3 m deep, as points on its outer surface, 2 cm noise."""
    rng = np.random.default_rng(seed)
    bike = np.column_stack([rng.uniform(-0.9, 0.9, 150), rng.uniform(-0.05, 0.05, 150), rng.uniform(0.0, 1.0, 150)])
    shoulders = np.column_stack([rng.uniform(-0.15, 0.15, 120), rng.uniform(-0.3, 0.3, 120),
                                 rng.uniform(1.0, 1.6, 120)])
    local = np.vstack([bike, shoulders]) + rng.normal(0.0, 0.02, (270, 3))
    c, s = np.cos(yaw), np.sin(yaw)
    xy = local[:, :2] @ np.array([[c, s], [-s, c]]) + np.asarray(centre)
    return np.column_stack([xy, local[:, 2] - 1.7])


@pytest.mark.parametrize("yaw_deg", [0.0, 25.0, 60.0, 110.0])
def test_a_cyclists_heading_is_its_principal_axis_and_its_box_follows(yaw_deg):
    yaw = np.deg2rad(yaw_deg)
    points = _cyclist_points(yaw)
    assert _axis_error_deg(class_heading(points[:, :2], "Cyclist"), yaw) < 3.0
    box, label = fit_box(points, ground_z=-1.7, cls="Cyclist")
    assert label == "Cyclist" and _yaw_error_deg(box.yaw, yaw) < 3.0
    # the tracker's re-fit from a prediction turned 12 deg off comes back to the bicycle
    prior = Box3D((9.0, 3.0, -0.83), (1.76, 0.6, 1.74), yaw + np.deg2rad(12.0))
    refit = fit_box_to_prior(points, prior, -1.7, cls="Cyclist")
    assert _yaw_error_deg(refit.yaw, yaw) < 3.0


def test_a_pedestrian_keeps_the_lshape_heading():
    points = _cyclist_points(0.4)[:, :2]
    assert class_heading(points, "Pedestrian") == lshape_heading(points)
    assert class_heading(points, "Pedestrian", closest=0.3) == 0.3
    assert class_heading(points, "Cyclist") == pca_heading(points)
