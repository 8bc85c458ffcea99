"""A post a vehicle's cluster took in is dropped before the box fit; a vehicle's own shape,
cab and roof included, is not. Scans ray-cast from an HDL-64E-like sensor (test_occlusion)."""

from __future__ import annotations

import numpy as np
import pytest

from latte_ros.boxfit import fit_box
from latte_ros.datasets.raycast import CylinderPrimitive
from latte_ros.fusion import FusionConfig, Instance, PointLabels, proposals
from latte_ros.geometry import bev_iou
from latte_ros.oneclick import annotate_click
from latte_ros.poles import without_poles
from test_occlusion import GROUND_Z, _box_on_ground, _scan


def _cluster(points, *boxes, margin_m=0.05, post=None):
    """The non-ground points inside any of the boxes (grown by ``margin_m``) or on the post."""
    nonground = points[points[:, 2] > GROUND_Z + 0.15]
    inside = np.zeros(len(nonground), dtype=bool)
    for box in boxes:
        inside |= box.contains(nonground, margin_m=margin_m)
    if post is not None:
        inside |= np.hypot(nonground[:, 0] - post.x, nonground[:, 1] - post.y) < post.radius + 0.02
    return nonground[inside]


def _car_and_post():
    car_primitive, truth = _box_on_ground((8.0, -6.5), (3.16, 1.58, 1.28), yaw=-0.25)
    post = CylinderPrimitive(7.0, -7.45, 0.1, GROUND_Z, GROUND_Z + 3.0)
    return _cluster(_scan([car_primitive, post]), truth, post=post), truth, post


def test_a_post_beside_a_passing_car_is_not_part_of_its_box():
    """A 1.28 m car passing a 3 m lamp post that touches its side (s13 of the synthetic
    scenes): with the post, its box would be 0.8 m too tall and wider."""
    cluster, truth, post = _car_and_post()
    keep = without_poles(cluster)
    on_post = np.hypot(cluster[:, 0] - post.x, cluster[:, 1] - post.y) < post.radius + 0.02
    assert on_post.sum() > 20 and not keep[on_post].any()
    assert keep[truth.contains(cluster, margin_m=0.02)].mean() > 0.95   # the car stays
    with_post, _ = fit_box(cluster, GROUND_Z, cls="Car")
    without, _ = fit_box(cluster[keep], GROUND_Z, cls="Car")
    assert with_post.size[2] > truth.size[2] + 0.5
    assert without.size[2] == pytest.approx(truth.size[2], abs=0.1) and bev_iou(without, truth) > 0.8


@pytest.mark.parametrize("shape", ["car", "truck with a high box", "van"])
def test_a_vehicles_own_shape_is_kept(shape):
    """A car's roof over its hood, a truck's cargo box over its cab: broad rises, not posts."""
    if shape == "car":
        parts = [_box_on_ground((10.0, 3.0), (3.9, 1.6, 0.9)), _box_on_ground((9.9, 3.0), (1.9, 1.5, 1.45))]
    elif shape == "truck with a high box":
        parts = [_box_on_ground((14.0, -4.0), (2.0, 2.4, 2.6)), _box_on_ground((18.5, -4.0), (7.0, 2.5, 3.4))]
    else:
        parts = [_box_on_ground((12.0, 4.0), (5.1, 1.9, 2.2))]
    cluster = _cluster(_scan([p for p, _ in parts]), *[t for _, t in parts])
    assert len(cluster) > 100 and without_poles(cluster).all()


def test_fusion_boxes_a_car_painted_with_the_post_beside_it_as_the_car():
    """The image model paints the post with the car in front of it: one instance, all Car.
    Its proposal is the car's box, not a 2.2 m van's."""
    cluster, truth, _ = _car_and_post()
    members = np.arange(len(cluster))
    labels = PointLabels(np.ones(len(cluster), np.uint8), np.zeros(len(cluster), np.int32),
                         np.ones(len(cluster), np.float32),
                         [Instance(members, "Car", 0.99, {"Car": 1.0, "Van": 0.0, "Truck": 0.0})])
    ground_under = np.column_stack([cluster[:, :2], np.full(len(cluster), GROUND_Z)])
    (box,) = proposals(cluster, labels, None, 0, FusionConfig(), ground_under)
    assert box.cls == "Car" and box.box.size[2] == pytest.approx(truth.size[2], abs=0.1)
    assert bev_iou(box.box, truth) > 0.8


def test_a_click_on_a_car_beside_a_post_boxes_the_car():
    car_primitive, truth = _box_on_ground((8.0, -6.5), (3.16, 1.58, 1.28), yaw=-0.25)
    post = CylinderPrimitive(7.0, -7.45, 0.1, GROUND_Z, GROUND_Z + 3.0)
    points = _scan([car_primitive, post])
    nonground = points[points[:, 2] > GROUND_Z + 0.15]
    on_car = nonground[truth.contains(nonground)]
    click = on_car[np.argmin(np.hypot(on_car[:, 0] - 8.0, on_car[:, 1] + 6.5))]
    result = annotate_click(nonground, click, points[points[:, 2] <= GROUND_Z + 0.15])
    assert np.hypot(result.cluster_xyz[:, 0] - post.x, result.cluster_xyz[:, 1] - post.y).min() < 0.15  # it took the post in
    assert result.cls == "Car" and result.box.size[2] == pytest.approx(truth.size[2], abs=0.1)
    assert bev_iou(result.box, truth) > 0.8
