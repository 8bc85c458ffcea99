"""A vehicle seen face-on gets the heading that makes its curved rear symmetric
(``boxfit.vehicle_heading``); seen obliquely, or side-on, it keeps the L-shape search's."""

from dataclasses import replace

import numpy as np
import pytest

from conftest import shared_path
from latte_ros.boxfit import (FACE_WIDTH_MARGIN_M, BoxFitConfig, Headings, fit_box, fit_box_to_prior,
                              lshape_heading, vehicle_heading, visible_box)
from latte_ros.datasets.kitti import KittiRaw
from latte_ros.geometry import Box3D, yaw_difference_mod_pi
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.oneclick import OneClickConfig, annotate_click, prepare

CAR_WIDTH_M = 2.0


def _axis_error_deg(heading: float, yaw: float) -> float:
    """How far (deg) a rectangle heading (defined modulo pi/2) is from the car's axis."""
    error = np.rad2deg(yaw_difference_mod_pi(heading, yaw)) % 90.0
    return float(min(error, 90.0 - error))


def _rounded_rear(yaw: float, centre=(11.0, -0.4), bulge_m: float = 0.3, seed: int = 0) -> np.ndarray:
    """A car 4 m long and 1.75 m wide seen from behind: six beams across its rear, each a
    parabola bulging ``bulge_m`` (a bumper, then a boot lid set back and narrower), and two
    rows on its roof and rear window; 2.7 cm apart, 2 cm range noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for beam in range(6):
        half = 0.875 - 0.03 * beam
        y = np.arange(-half, half, 0.027)
        rows.append(np.column_stack([-2.0 + 0.04 * beam + bulge_m * (y / half) ** 2, y]))
    for depth, half in ((0.9, 0.7), (1.6, 0.6)):
        y = np.arange(-half, half, 0.05)
        rows.append(np.column_stack([-2.0 + depth + 0.1 * (y / half) ** 2, y]))
    local = np.vstack(rows)
    local = local + rng.normal(0.0, 0.02, local.shape)
    c, s = np.cos(yaw), np.sin(yaw)
    xy = local @ np.array([[c, s], [-s, c]]) + np.asarray(centre)
    return np.column_stack([xy, rng.uniform(-1.4, -0.2, len(xy))])


def test_a_curved_rear_seen_face_on_gets_the_car_axis():
    yaws = (0.0, 0.05, -0.08, 0.15)
    symmetric, searched = [], []
    for yaw in yaws:
        points = _rounded_rear(yaw)
        symmetric.append(_axis_error_deg(vehicle_heading(points[:, :2], CAR_WIDTH_M), yaw))
        searched.append(_axis_error_deg(lshape_heading(points[:, :2]), yaw))
        box, _ = fit_box(points, -1.7, cls="Car")
        assert _axis_error_deg(box.yaw, yaw) == pytest.approx(symmetric[-1], abs=1e-6)
        assert box.size[1] == pytest.approx(1.75, abs=0.1)
    assert np.mean(symmetric) < 1.2 and max(symmetric) < 2.0
    assert np.mean(symmetric) < 0.5 * np.mean(searched)  # the search lays an edge along the arc
    off = replace(BoxFitConfig(), face_on_symmetry=False)
    assert vehicle_heading(_rounded_rear(0.05)[:, :2], CAR_WIDTH_M, config=off) == \
        lshape_heading(_rounded_rear(0.05)[:, :2])


def test_fits_of_one_cluster_share_its_heading_searches():
    """A proposal fits its points three ways (the visible box as a car's, then its box with
    the class guessed, then as a van's): with one ``Headings`` the searches run once per
    class, and every box is the one fitted without it."""
    points = _rounded_rear(0.05)
    headings = Headings()
    seen = visible_box(points, -1.7, headings=headings)
    assert headings.found == {("lshape",): lshape_heading(points[:, :2]),
                              ("Car", 0.0, 0.0): vehicle_heading(points[:, :2], 1.6 + FACE_WIDTH_MARGIN_M)}
    assert seen == visible_box(points, -1.7)
    assert fit_box(points, -1.7, headings=headings) == fit_box(points, -1.7)
    assert fit_box(points, -1.7, cls="Van", headings=headings) == fit_box(points, -1.7, cls="Van")
    assert sorted(headings.found) == [("Car", 0.0, 0.0), ("Van", 0.0, 0.0), ("lshape",)]
    # the class's heading hangs on where the sensor is: one seen from elsewhere is searched again
    moved = fit_box(points, -1.7, cls="Van", sensor_xy=(0.0, 8.0), headings=headings)
    assert moved == fit_box(points, -1.7, cls="Van", sensor_xy=(0.0, 8.0)) and len(headings.found) == 4


def _sharp_l(yaw: float, centre, sensor=(0.0, 0.0), seed: int = 1) -> np.ndarray:
    """The two sensor-facing sides of a 4.2 x 1.8 m box, points 5 cm apart, 1 cm noise."""
    rng = np.random.default_rng(seed)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s], [s, c]])
    corners = np.array([[-2.1, -0.9], [2.1, -0.9], [2.1, 0.9], [-2.1, 0.9]]) @ R.T + centre
    near = int(np.argmin(np.linalg.norm(corners - sensor, axis=1)))
    sides = []
    for other in ((near + 1) % 4, (near - 1) % 4):
        steps = np.linspace(0.0, 1.0, int(np.linalg.norm(corners[other] - corners[near]) / 0.05))
        sides.append(corners[near] + steps[:, None] * (corners[other] - corners[near]))
    xy = np.vstack(sides) + rng.normal(0.0, 0.01, (sum(map(len, sides)), 2))
    return xy


@pytest.mark.parametrize("yaw", [-0.3, 1.0, 1.4])
def test_a_car_seen_obliquely_keeps_the_l_shape_heading(yaw):
    """Seen from 22.6 degrees to the left of the x axis, the car is 35-60 degrees off face-on."""
    xy = _sharp_l(yaw, np.array([12.0, 5.0]))
    assert vehicle_heading(xy, CAR_WIDTH_M) == lshape_heading(xy)
    assert _axis_error_deg(vehicle_heading(xy, CAR_WIDTH_M), yaw) < 2.0


def test_a_side_seen_face_on_is_not_made_symmetric():
    """A truck beside the sensor: 8 m of straight side 4 m away, face-on, its cab 0.25 m
    nearer over the last 2 m. The face is far wider than a truck, so no parabola is fitted:
    the cab at one end would tilt it."""
    x = np.arange(-4.0, 4.0, 0.03)
    noise = np.random.default_rng(2).normal(0.0, 0.01, (len(x), 2))
    side = np.column_stack([x, np.where(x > 2.0, -3.75, -4.0)]) + noise
    assert vehicle_heading(side, 3.0) == lshape_heading(side)
    assert _axis_error_deg(vehicle_heading(side, 3.0), 0.0) < 0.5
    assert _axis_error_deg(vehicle_heading(side, np.inf), 0.0) > 1.0  # what the width keeps out


def test_a_tracked_car_re_fitted_face_on_turns_to_its_axis():
    points = _rounded_rear(0.1)
    prior = Box3D((11.0, -0.4, -0.95), (3.9, 1.75, 1.5), 0.0)
    box = fit_box_to_prior(points, prior, -1.7, cls="Car")
    assert _axis_error_deg(box.yaw, 0.1) < 2.0
    assert abs(np.rad2deg(box.yaw) - 5.7) < 2.0  # turned from the prior's 0, along it not across


def test_the_car_ahead_on_real_kitti_raw_is_boxed_along_the_lane():
    """kitti_raw: a car 9 m ahead in the ego's lane, seen from behind on a straight road.
    Its curved rear made the L-shape search's box 8-14 degrees off the lane (mean 11.6 over
    five frames); the symmetric rear is 0-3 degrees off."""
    raw = KittiRaw(shared_path("kitti_raw_2011_09_26"))
    errors = []
    for index in (0, 5, 10, 15, 19):
        prepared = prepare(xyz_array(raw[index].points).astype(float))
        nonground = prepared.nonground_xyz
        ahead = (np.abs(nonground[:, 1] + 0.4) < 1.0) & (nonground[:, 0] > 7.5) & (nonground[:, 0] < 10.0)
        click = nonground[ahead][np.argmin(nonground[ahead, 0])]
        result = annotate_click(nonground, click, prepared.points_xyz[prepared.ground.ground], OneClickConfig())
        assert result.cls == "Car" and result.box.size[1] == pytest.approx(1.75, abs=0.12)
        errors.append(_axis_error_deg(result.box.yaw, 0.0))
    assert np.mean(errors) < 3.0 and max(errors) < 4.0, errors


def test_a_tanker_beside_the_sensor_on_real_kitti_raw_is_boxed_along_its_side(yolox):
    """Its belly, pipes and frame fill the footprint with points, where the L-shape search on
    all of them looked for a contour and turned the box 41 degrees; on the outline, it lies
    along the tanker's side (it drives beside the ego, parallel to it)."""
    from latte_ros.fusion import FusionConfig, label_points, project, proposals

    frame = KittiRaw(shared_path("kitti_raw_2011_09_26"))[0]
    prepared = prepare(xyz_array(frame.points, np.float64))
    nonground = prepared.nonground_xyz
    height, width = frame.image.shape[:2]
    labels = label_points(nonground, yolox(frame.image), project(nonground, frame.calib, width, height))

    def tanker_yaw_error_deg(boxfit: BoxFitConfig) -> float:
        config = FusionConfig(oneclick=replace(OneClickConfig(), boxfit=boxfit))
        [tanker] = [r for r in proposals(nonground, labels, prepared.ground, config=config,
                                         ground_xyz=prepared.ground_xyz)
                    if r.cls == "Truck" and 2 < r.box.center[0] < 14 and -7 < r.box.center[1] < -2]
        return _axis_error_deg(tanker.box.yaw, 0.0)
    assert tanker_yaw_error_deg(BoxFitConfig()) < 5.0
    assert tanker_yaw_error_deg(replace(BoxFitConfig(), outline_heading_classes=())) > 20.0  # on all its points
