"""A cyclist's box lies along its bicycle, the principal axis of its points
(``boxfit.class_heading``); a pedestrian's keeps the L-shape search's heading."""

import numpy as np
import pytest

from latte_ros.boxfit import class_heading, fit_box, fit_box_to_prior, lshape_heading, pca_heading
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.evaluation import click_point_for
from latte_ros.geometry import Box3D, yaw_difference_mod_pi
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.occlusion import SightConfig
from latte_ros.oneclick import OneClickConfig, annotate_click, fit_cluster, prepare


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


def _person_front(centre, sensor, seed: int = 0) -> np.ndarray:
    """The half of a person (a 0.25 m radius column) that faces the sensor, 2 cm noise."""
    rng = np.random.default_rng(seed)
    toward = np.arctan2(sensor[1] - centre[1], sensor[0] - centre[0])
    angle = toward + rng.uniform(-np.pi / 2, np.pi / 2, 200)
    xy = np.asarray(centre) + 0.25 * np.column_stack([np.cos(angle), np.sin(angle)])
    return np.column_stack([xy + rng.normal(0.0, 0.02, xy.shape), rng.uniform(-1.6, 0.0, 200)])


def _car_corner(centre, yaw: float, seed: int = 0) -> np.ndarray:
    """The rear and left side of a 3.9 x 1.6 m car facing ``yaw``, seen from the origin side."""
    rng = np.random.default_rng(seed)
    rear = np.column_stack([np.full(60, -1.95), rng.uniform(-0.8, 0.8, 60)])
    side = np.column_stack([rng.uniform(-1.95, 1.95, 120), np.full(120, -0.8)])
    local = np.vstack([rear, side]) + rng.normal(0.0, 0.02, (180, 2))
    c, s = np.cos(yaw), np.sin(yaw)
    xy = local @ np.array([[c, s], [-s, c]]) + np.asarray(centre)
    return np.column_stack([xy, rng.uniform(-1.6, -0.3, 180)])


@pytest.mark.parametrize("cls", ["Pedestrian", "Car"])
def test_a_refit_is_the_same_wherever_the_clouds_origin_is(cls):
    # the same scene in the LiDAR's frame and in a frame whose origin lies 3 m behind and 4 m
    # beside it (a cloud published in base_link, the LiDAR's position given)
    sensor, shift = np.array([0.0, 0.0]), np.array([3.0, -4.0])
    points = _person_front((8.0, 6.0), sensor) if cls == "Pedestrian" else _car_corner((8.0, 6.0), 0.5)
    size = (0.8, 0.6, 1.75) if cls == "Pedestrian" else (3.9, 1.6, 1.53)
    prior = Box3D((8.1, 6.1, -0.8), size, 0.5)
    here = fit_box_to_prior(points, prior, -1.7, cls=cls, sensor_xy=sensor)
    moved = Box3D((8.1 + shift[0], 6.1 + shift[1], -0.8), size, 0.5)
    there = fit_box_to_prior(points + [*shift, 0.0], moved, -1.7, cls=cls, sensor_xy=sensor + shift)
    np.testing.assert_allclose(np.subtract(there.center[:2], shift), here.center[:2], atol=1e-9)
    assert there.yaw == pytest.approx(here.yaw, abs=1e-9) and there.size == pytest.approx(here.size, abs=1e-9)
    # a tracker's re-fit has no scan view: the sight config says where the LiDAR is
    config = OneClickConfig(sight=SightConfig(sensor_xyz=(*shift, 0.0)))
    refit, _ = fit_cluster(points + [*shift, 0.0], None, config, cls=cls, prior_box=moved)
    lifted, _ = fit_cluster(points, None, cls=cls, prior_box=prior)
    np.testing.assert_allclose(np.subtract(refit.center[:2], shift), lifted.center[:2], atol=1e-9)
    assert refit.yaw == pytest.approx(lifted.yaw, abs=1e-9)
    if cls == "Pedestrian":
        # the box is centred behind the near surface, along the line of sight (measured 0.13 m)
        depth = np.hypot(*(np.array(here.center[:2]) - sensor)) - np.hypot(*(points[:, :2] - sensor).T).min()
        assert 0.08 < depth < 0.25
