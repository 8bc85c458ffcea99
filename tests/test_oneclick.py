"""Ground removal, click clustering and box fitting on scenes with known answers and on KITTI."""

import json
from dataclasses import replace

import numpy as np
import pytest

from conftest import shared_path
from latte_ros.boxfit import BoxFitConfig, fit_box, guess_class, lshape_heading
from latte_ros.cluster import ClickError, ClusterConfig, cluster_from_click, euclidean_clusters
from latte_ros.datasets.kitti import KittiObject
from latte_ros.datasets.synthetic import CLASS_IDS, Synthetic, SyntheticConfig
from latte_ros.cli import main as cli_main
from latte_ros.evaluation import click_point_for, evaluate_oneclick, operations_to_fix
from latte_ros.geometry import Box3D, bev_iou, yaw_difference_mod_pi
from latte_ros.ground import GroundConfig, ground_under, segment_ground, segment_index
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.occlusion import ScanView
from latte_ros.oneclick import OneClickConfig, annotate_click, fit_cluster, prepare


def _l_shape(length, width, yaw, centre, n=200, noise=0.01, seed=0):
    """Points on the two sensor-facing sides of a rectangle."""
    rng = np.random.default_rng(seed)
    a = np.stack([rng.uniform(-length / 2, length / 2, n), np.full(n, -width / 2)], 1)
    b = np.stack([np.full(n, -length / 2), rng.uniform(-width / 2, width / 2, n)], 1)
    local = np.vstack([a, b]) + rng.normal(0, noise, (2 * n, 2))
    c, s = np.cos(yaw), np.sin(yaw)
    xy = local @ np.array([[c, s], [-s, c]]) + centre
    z = rng.uniform(-1.5, 0.0, len(xy))
    return np.column_stack([xy, z])


@pytest.mark.parametrize("criterion", ["closeness", "variance", "area"])
@pytest.mark.parametrize("yaw", [0.1, 0.5, 1.2])
def test_lshape_recovers_heading(criterion, yaw):
    points = _l_shape(4.0, 1.8, yaw, np.array([15.0, 4.0]))
    if criterion == "area":
        # an L's hull is a right triangle: the rectangle along its hypotenuse has the same area,
        # so the area criterion needs the full outline (Zhang et al. rank it last for this reason)
        points = np.vstack([points, 2 * np.array([15.0, 4.0, -0.75]) - points])
    heading = lshape_heading(points[:, :2], BoxFitConfig(criterion=criterion))
    assert yaw_difference_mod_pi(heading, yaw) % (np.pi / 2) < np.deg2rad(3) or \
        np.pi / 2 - yaw_difference_mod_pi(heading, yaw) % (np.pi / 2) < np.deg2rad(3)


def test_fit_box_full_3d_and_completion():
    yaw = 0.4
    points = _l_shape(4.0, 1.8, yaw, np.array([15.0, 4.0]))
    box, cls = fit_box(points, ground_z=-1.7, cls="Car", sensor_xy=(0.0, 0.0))
    truth = Box3D((15.0, 4.0, -0.85), (4.0, 1.8, 1.7), yaw)
    assert bev_iou(box, truth) > 0.9 and box.bottom_z == pytest.approx(-1.7)
    assert box.size[0] >= box.size[1]
    # one visible side only (2 m of a 4 m car): completion grows away from the sensor
    side = points[np.abs((points[:, :2] - [15, 4]) @ [np.cos(yaw), np.sin(yaw)]) < 1.0]
    completed, _ = fit_box(side, ground_z=-1.7, cls="Car")
    assert completed.size[0] == pytest.approx(3.9, abs=0.15)
    outline = np.vstack([points, 2 * np.array([15.0, 4.0, -0.75]) - points])  # PCA is biased on an L
    pca_box, _ = fit_box(outline, -1.7, BoxFitConfig(method="pca"), cls="Car")
    assert yaw_difference_mod_pi(pca_box.yaw, yaw) < np.deg2rad(15)


def test_a_glimpse_of_a_car_is_turned_as_wide_as_the_image_saw_it():
    """Two beams' worth of a car's rear window 19 m ahead, over the car in front (as on
    kitti_raw frame 7): 0.45 m across the ray, 0.65 m along it. The points cannot tell its
    rear from its side, and the size alone makes the box sideways. The image's box says how
    wide the car looks: 1.6 m is its rear, 3.9 m its side."""
    lower = np.column_stack([np.full(8, 18.85), np.linspace(-0.63, -0.18, 8), np.full(8, -0.29)])
    upper = np.column_stack([np.full(8, 19.5), np.linspace(-0.6, -0.2, 8), np.full(8, -0.2)])
    glimpse = np.vstack([lower, upper])
    blind, _ = fit_box(glimpse, -1.75, cls="Car")
    rear, _ = fit_box(glimpse, -1.75, cls="Car", across_view_m=1.6)
    side, _ = fit_box(glimpse, -1.75, cls="Car", across_view_m=3.9)
    assert abs(np.cos(blind.yaw)) < 0.1 and abs(np.cos(side.yaw)) < 0.1
    assert abs(np.sin(rear.yaw)) < 0.1 and rear.size[0] == pytest.approx(3.9)
    # grown away from the sensor, from the face it saw
    assert rear.center[0] - rear.size[0] / 2 == pytest.approx(18.85, abs=0.05)


def test_a_tracked_pedestrian_is_re_fitted_around_their_points_and_a_car_moves_only_as_it_must():
    """A re-fit keeps the track's size. A pedestrian's box holds the swing of arms and legs
    all round them, so it is centred on their points, and a bush beside them pulls it little.
    A car's partial view moves its box only
    as far as it must to hold the points, and a cyclist's box, grown mostly beyond its near
    side, also keeps its place."""
    rng = np.random.default_rng(0)
    person = np.column_stack([rng.uniform(9.83, 10.17, 60), rng.uniform(1.85, 2.15, 60), rng.uniform(-1.5, 0.0, 60)])
    prior = Box3D((10.25, 2.1, -0.85), (0.8, 0.6, 1.75), 0.0)
    walker, _ = fit_cluster(person, None, cls="Pedestrian", prior_box=prior)
    assert walker.center[:2] == pytest.approx((10.0, 2.0), abs=0.03) and walker.size == prior.size
    rider, _ = fit_cluster(person, None, cls="Cyclist", prior_box=replace(prior, size=(1.76, 0.6, 1.75)))
    assert rider.center[:2] == pytest.approx((10.25, 2.1), abs=0.03)
    # a bush beside them, across the line of sight, that the re-fit's region took in
    beside = np.column_stack([rng.uniform(9.9, 10.1, 30), rng.uniform(2.45, 2.75, 30), rng.uniform(-1.5, -1.0, 30)])
    brushing, _ = fit_cluster(np.vstack([person, beside]), None, cls="Pedestrian", prior_box=prior)
    assert np.hypot(*np.subtract(brushing.center[:2], (10.0, 2.0))) < 0.15
    car_prior = Box3D((12.0, 2.3, -0.9), (3.9, 1.6, 1.5), 0.0)
    rear = np.column_stack([np.full(40, 10.1), np.linspace(1.6, 3.0, 40), np.full(40, -1.0)])
    car, _ = fit_cluster(rear, None, cls="Car", prior_box=car_prior)
    assert car.center[:2] == pytest.approx((12.0, 2.3), abs=0.03)


def test_fit_box_degenerate_inputs():
    one, _ = fit_box(np.array([[5.0, 1.0, -1.0]]))
    assert np.allclose(one.center[:2], (5.0, 1.0), atol=0.5) and min(one.size) > 0
    line = np.column_stack([np.linspace(5, 7, 20), np.full(20, 1.0), np.full(20, -1.0)])
    box, _ = fit_box(line, ground_z=-1.7)
    assert np.all(np.isfinite(box.as_array())) and min(box.size) >= 0.2
    with pytest.raises(ValueError, match="empty"):
        fit_box(np.zeros((0, 3)))
    prior, _ = fit_box(_l_shape(4.0, 1.8, 0.3, np.array([10.0, 0.0])), prior_yaw=0.3 + np.pi)
    assert abs(np.cos(prior.yaw - (0.3 + np.pi))) > 0.99 and np.cos(prior.yaw - (0.3 + np.pi)) > 0
    assert guess_class((0.7, 0.6, 1.7)) == "Pedestrian" and guess_class((4.0, 1.7, 1.5)) == "Car"


def test_ground_on_synthetic_slopes_and_curbs():
    frame = Synthetic(SyntheticConfig(frames=1, seed=11))[0]
    xyz = xyz_array(frame.points).astype(float)
    result = segment_ground(xyz)
    truth = frame.extra["point_class"] == CLASS_IDS["ground"]
    tp = (result.ground & truth).sum()
    precision, recall = tp / result.ground.sum(), tp / truth.sum()
    assert precision > 0.92 and recall > 0.99
    assert result.sensor_height_m == pytest.approx(1.73, abs=0.05) and result.tilt_deg < 1.0
    # on the slope far ahead the ground is still found
    far = truth & (xyz[:, 0] > 35)
    assert result.ground[far].mean() > 0.9  # measured 0.935 (0.816 before bins took in the ring inside them)
    # actors above 0.2 m are kept
    actors = np.isin(frame.extra["point_class"], [CLASS_IDS[c] for c in ("Car", "Pedestrian", "Cyclist")])
    assert (~result.ground[actors & (result.height_above_ground(xyz) > 0.2)]).mean() > 0.99
    np.testing.assert_allclose(result.heights_m, result.height_above_ground(xyz), atol=1e-9)


def test_ground_keeps_points_of_real_kitti_objects():
    dataset = KittiObject(shared_path("kitti_object"))
    kept = total = 0
    for frame in dataset:
        xyz = xyz_array(frame.points).astype(float)
        ground = segment_ground(xyz).ground
        for record in frame.gt:
            if record.box is None:
                continue
            inside = record.box.contains(xyz) & (xyz[:, 2] > record.box.bottom_z + 0.2)
            kept += (~ground[inside]).sum()
            total += inside.sum()
    assert total > 400 and kept / total > 0.99  # measured 0.9982 (the target: 0.99)


def test_ground_handles_nan_and_empty():
    result = segment_ground(np.zeros((0, 3)))
    assert result.ground.shape == (0,)
    points = np.array([[1.0, 2.0, np.nan], [5.0, 0.0, -1.7], [6.0, 0.5, -1.7]])
    assert segment_ground(points).ground[0] == False  # noqa: E712


def test_ground_segments_are_range_bins_by_sector():
    # a point exactly on an edge is in the bin it begins; past the last edge, in the last bin
    config = GroundConfig(sectors=4, range_edges_m=(2.0, 5.0, 9.0, 20.0))
    ranges = np.array([0.0, 1.0, 2.0, 4.99, 5.0, 8.0, 9.0, 19.9, 20.0, 300.0])
    points = np.column_stack([ranges, np.zeros_like(ranges), np.zeros_like(ranges)])
    assert (segment_index(points, config) // 4).tolist() == [0, 0, 0, 0, 1, 1, 2, 2, 2, 2]
    # sectors by bearing from -180 deg
    bearings = np.deg2rad([-179.0, -91.0, -1.0, 1.0, 91.0, 179.0])
    around = np.column_stack([6 * np.cos(bearings), 6 * np.sin(bearings), np.zeros(6)])
    assert segment_index(around, config).tolist() == [4, 4, 5, 6, 7, 7]


def test_ground_with_nan_rows_is_the_ground_without_them():
    xyz = xyz_array(Synthetic(SyntheticConfig(frames=1, seed=11))[0].points).astype(float)
    holed = xyz.copy()
    holed[::7] = np.nan
    holed[3::7, 2] = np.inf
    clean = segment_ground(xyz[np.all(np.isfinite(holed), axis=1)])
    result = segment_ground(holed)
    finite = np.all(np.isfinite(holed), axis=1)
    assert not result.ground[~finite].any()
    np.testing.assert_array_equal(result.ground[finite], clean.ground)
    np.testing.assert_allclose(result.heights_m[finite], clean.heights_m, atol=1e-9)
    assert result.sensor_height_m == pytest.approx(clean.sensor_height_m, abs=1e-9)


def test_click_cluster_and_errors():
    rng = np.random.default_rng(0)
    car = _l_shape(4.0, 1.8, 0.0, np.array([10.0, 0.0]), seed=1)
    pole = np.column_stack([np.full(50, 14.0), np.full(50, 4.0), np.linspace(-1.5, 2.0, 50)])
    clutter = rng.uniform([-30, -30, -1.5], [-20, -20, 0.0], (100, 3))
    cloud = np.vstack([car, pole, clutter])
    members = cluster_from_click(cloud, car[5])
    assert set(members) == set(range(len(car)))
    # a click on the ground just beside the car snaps to it
    assert set(cluster_from_click(cloud, np.array([10.0, -1.4, -1.7]))) == set(range(len(car)))
    with pytest.raises(ClickError, match="empty space|no non-ground point within"):
        cluster_from_click(cloud, np.array([0.0, 10.0, -1.7]))
    with pytest.raises(ClickError, match="not a finite"):
        cluster_from_click(cloud, np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ClickError, match="no non-ground"):
        cluster_from_click(np.zeros((0, 3)), np.zeros(3))
    clusters = euclidean_clusters(cloud, min_points=20)
    assert sorted(len(c) for c in clusters)[-2:] == [50, len(car)]


def test_a_click_on_a_stray_point_goes_to_the_object_beside_it():
    # a car 10 m ahead shows its rear; one point of a far wheel, glimpsed under something,
    # lies 2.3 m beyond it, nearer the car's middle, where the simulated click lands
    rear = np.array([(8.0 + 0.02 * (y / 0.9) ** 2, y, z) for y in np.arange(-0.9, 0.91, 0.05)
                     for z in np.arange(-1.4, -0.2, 0.1)])
    wheel = np.array([[10.3, -0.6, -1.4]])
    far_speck = np.array([[30.0, 8.0, -1.0]])  # spray with no object within reach
    cloud = np.vstack([rear, wheel, far_speck])
    assert set(cluster_from_click(cloud, wheel[0])) == set(range(len(rear)))
    result = annotate_click(cloud, wheel[0], None)  # the car's box, not an error on one point
    assert result.cls == "Car" and len(result.cluster_xyz) == len(rear) and result.box.size[0] > 3.5
    assert list(cluster_from_click(cloud, wheel[0], ClusterConfig(stray_snap_m=0.0))) == [len(rear)]
    with pytest.raises(ClickError, match="only 1 point"):
        annotate_click(cloud, far_speck[0], None)
    beyond = np.vstack([rear, wheel + [1.0, 0.0, 0.0]])  # 3.3 m behind the rear: out of reach
    assert list(cluster_from_click(beyond, beyond[-1])) == [len(rear)]


def test_operations_rule():
    truth = Box3D((10, 0, -1), (4.0, 1.8, 1.5), 0.0)
    assert operations_to_fix(truth, truth) == 0
    assert operations_to_fix(Box3D((10.3, 0, -1), (4.0, 1.8, 1.5), np.pi), truth) == 1
    assert operations_to_fix(Box3D((10, 0, -1), (4.5, 1.5, 1.5), 0.3), truth) == 3


def test_oneclick_on_synthetic_scene():
    synthetic = evaluate_oneclick(Synthetic(SyntheticConfig(frames=2, seed=7)))
    assert synthetic["overall"]["instances"] > 20
    assert synthetic["classes"]["Car"]["mean_bev_iou"] > 0.75        # measured 0.796
    assert synthetic["overall"]["mean_bev_iou"] > 0.65               # measured 0.716
    assert synthetic["overall"]["ops_per_instance"] < 2.6            # measured 2.24; by hand: 4


def test_oneclick_with_the_class_the_annotator_chose(tmp_path):
    out = tmp_path / "oneclick.json"
    assert cli_main(["evaluate", "synthetic", "--mode", "oneclick", "--frames", "3", "--json", str(out)]) == 0
    guessed = json.loads(out.read_text())
    assert cli_main(["evaluate", "synthetic", "--mode", "oneclick", "--frames", "3", "--class-given",
                     "--json", str(out)]) == 0
    given = json.loads(out.read_text())
    assert (guessed["class_given"], given["class_given"]) == (False, True)
    assert given["overall"]["class_error_rate"] == 0.0 < guessed["overall"]["class_error_rate"]
    assert given["overall"]["instances"] == guessed["overall"]["instances"]


def test_evaluate_names_an_unreadable_frame_it_leaves_out(tmp_path, capsys):
    import shutil

    root = tmp_path / "kitti"
    shutil.copytree(shared_path("kitti_object", "training"), root / "training")
    (root / "training" / "calib" / "000001.txt").write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    out = tmp_path / "oneclick.json"
    assert cli_main(["evaluate", str(root), "--mode", "oneclick", "--json", str(out)]) == 0
    assert "frame 1 is unreadable and left out" in capsys.readouterr().err
    assert json.loads(out.read_text())["overall"]["instances"] == 5  # 000001's truck and cyclist are out


def test_oneclick_on_real_kitti():
    kitti = evaluate_oneclick(KittiObject(shared_path("kitti_object")))
    assert kitti["classes"]["Car"]["instances"] >= 2 and kitti["classes"]["Car"]["mean_bev_iou"] > 0.6
    assert set(kitti["overall"]) >= {"instances", "mean_bev_iou", "mean_iou_3d", "iou_ge_0_7", "iou_ge_0_5",
                                     "precision", "recall", "ops_per_instance", "seconds_per_instance"}


def _grazing_side_and_rear(columns_apart_m: float = 1.8):
    """A car 24 m behind the sensor beside its lane: the side facing the sensor is hit at a
    grazing angle (vertical columns ``columns_apart_m`` apart along the ray), the rear densely."""
    z = np.arange(-1.5, -0.2, 0.14)
    side = np.array([(x, 1.0, zz) for x in np.arange(-25.9, -22.2, columns_apart_m) for zz in z])
    rear = np.array([(-22.1, y, zz) for y in np.arange(1.0, 2.6, 0.08) for zz in z])
    return side, rear


def test_click_on_a_grazing_face_column_regrows_along_the_ray():
    side, rear = _grazing_side_and_rear()
    bystander = np.array([(-24.0, -1.5, zz) for zz in np.arange(-1.5, 0.2, 0.1)])  # a pole 2.5 m across
    cloud = np.vstack([side, rear, bystander])
    members = cluster_from_click(cloud, side[0])
    assert set(range(len(side) + len(rear))) <= set(members.tolist())
    assert not set(range(len(side) + len(rear), len(cloud))) & set(members.tolist())
    isotropic = cluster_from_click(cloud, side[0], ClusterConfig(grazing_radial_scale=1.0))
    assert len(isotropic) < 20  # without the regrowth the click gets one column


def test_a_person_seen_head_on_is_not_regrown_into_what_stands_behind():
    """A pedestrian 40 m away (three columns, eight rings: fewer points than a fragment)
    1.1 m in front of a hedge: the gap along the ray is an occlusion, not a grazing face."""
    person = np.array([(40.0 + 0.05 * abs(k), 0.07 * k, z) for k in (-1, 0, 1)
                       for z in np.arange(-1.6, 0.1, 0.22)])
    hedge = np.array([(41.1 + 0.02 * k, 0.07 * k, z) for k in range(-40, 40) if abs(k) > 1
                      for z in np.arange(-1.6, -0.4, 0.22)])
    cloud = np.vstack([person, hedge])
    members = cluster_from_click(cloud, person[4])
    assert sorted(members.tolist()) == list(range(len(person)))
    # a roof's single ring still regrows into the rest of the car
    side, rear = _grazing_side_and_rear()
    roof_ring = np.array([(-23.4, y, -0.05) for y in np.arange(1.0, 2.6, 0.08)])
    car = np.vstack([roof_ring, side, rear])
    assert len(cluster_from_click(car, roof_ring[10])) == len(car)


def test_far_persons_on_real_kitti_are_not_merged_with_their_neighbours():
    frame = KittiObject(shared_path("kitti_object"))[2]  # 007347: a cyclist with a walker 1 m behind
    prepared = prepare(xyz_array(frame.points).astype(float))
    for record in frame.gt:
        if record.cls not in ("Cyclist", "Pedestrian") or record.box.contains(prepared.nonground_xyz).sum() < 10:
            continue
        result = annotate_click(prepared.nonground_xyz, click_point_for(record.box, prepared.nonground_xyz),
                                prepared.ground)
        assert record.box.contains(result.cluster_xyz).mean() > 0.85, record  # 16/18 and 11/11; 16/21, 11/16 merged
        assert bev_iou(result.box, record.box) > 0.3, record  # measured 0.52 and 0.44 (0.10, 0.05 merged)


def _side_under_beams(length_m: float, height_m: float, distance_m: float = 4.0) -> np.ndarray:
    """A vehicle's side ``distance_m`` beside a sensor 1.73 m up, as beams from -24.8 to +2
    deg elevation (every 0.4 deg) hit it: its points up to ``height_m`` above the ground."""
    elevations = np.deg2rad(np.arange(-24.8, 2.01, 0.4))
    along = np.arange(-0.5 * length_m, 0.5 * length_m, 0.05)
    z = distance_m * np.tan(elevations)
    z = z[(z >= -1.73 + 0.3) & (z <= -1.73 + height_m)]
    return np.array([(x, distance_m, zz) for x in along for zz in z])


def test_a_vehicle_whose_roof_is_above_the_highest_beam_is_taller_than_it_looks():
    # the highest beam crosses 4 m away at 1.87 m above the ground: a van's roof (2.2 m) is
    # above it, a car's (1.5 m) below
    far_wall = np.array([(x, 30.0, z) for x in np.arange(-10.0, 10.0, 0.5) for z in (-1.0, 30.0 * np.tan(0.0349))])
    van, car = _side_under_beams(4.9, 2.2), _side_under_beams(4.0, 1.5)
    for points, expected in ((van, "Van"), (car, "Car")):
        view = ScanView(np.vstack([points, far_wall]))
        box, cls = fit_box(points, ground_z=-1.73, view=view)
        assert cls == expected
        assert view.top_cut(points) == (expected == "Van")
    assert np.ptp(van[:, 2]) + 0.3 < 1.95  # what the van shows would be a car's height
    # the rule reaches no further than a car could: a top cut at 1.6 m is still a car
    assert guess_class((4.0, 1.6, 1.6), top_cut=True) == "Car"
    assert guess_class((4.0, 1.6, 1.75), top_cut=True) == "Van" and guess_class((4.0, 1.6, 1.75)) == "Car"
    assert guess_class((0.6, 0.5, 1.75), top_cut=True) == "Pedestrian"


def test_class_guess_uses_shape_not_only_footprint():
    # a car's rear seen end-on has a cyclist's footprint but is as wide at the roof
    assert guess_class((1.8, 0.6, 1.35), upper_share=0.9) == "Car"
    assert guess_class((1.8, 0.6, 1.7), upper_share=0.3) == "Cyclist"
    assert guess_class((5.4, 2.6, 2.6)) == "Truck"  # a truck's front: too wide for a van
    rear = np.array([(20.0, y, z) for y in np.arange(-0.8, 0.8, 0.05) for z in np.arange(-1.4, -0.8, 0.1)])
    box, cls = fit_box(rear, ground_z=-1.7)
    assert cls == "Car" and box.size[2] >= 0.9 * 1.53  # roof unseen: the height is completed
    assert box.size[0] == pytest.approx(3.9, abs=0.05) and yaw_difference_mod_pi(box.yaw, 0.0) < 0.05


def test_annotate_click_on_real_scan_with_ground_points():
    frame = KittiObject(shared_path("kitti_object"))[0]
    xyz = xyz_array(frame.points).astype(float)
    prepared = prepare(xyz)
    pedestrian = next(r for r in frame.gt if r.cls == "Pedestrian")
    click = np.array(pedestrian.box.center)
    result = annotate_click(prepared.nonground_xyz, click, prepared.points_xyz[prepared.ground.ground])
    assert result.cls == "Pedestrian" and bev_iou(result.box, pedestrian.box) > 0.4
    assert result.box.bottom_z == pytest.approx(pedestrian.box.bottom_z, abs=0.15)


def test_ground_known_as_heights_stands_the_box_on_it():
    """A car's points 0.3-1.5 m above a ground 1.7 m below the sensor, with kerb clutter 5 cm
    up 1 m beside it; the ground known only through each point's height above it (what the
    non-ground cloud carries): the box stands on the ground and the clutter does not widen it."""
    rng = np.random.default_rng(3)
    car = np.column_stack([rng.uniform(10, 14, 400), rng.uniform(-0.8, 0.8, 400), rng.uniform(-1.4, -0.2, 400)])
    clutter = np.column_stack([rng.uniform(10, 14, 30), np.full(30, 1.8), np.full(30, -1.65)])
    cluster = np.vstack([car, clutter])
    heights = cluster[:, 2] + 1.7
    box, _ = fit_cluster(cluster, ground_under(cluster, heights), cls="Car")
    assert box.bottom_z == pytest.approx(-1.7, abs=0.01) and box.size[1] < 1.7
    without, _ = fit_cluster(cluster, None, cls="Car")
    assert without.bottom_z > -1.66 and without.size[1] > 2.5  # from its lowest point; the clutter in


def test_ground_the_segmentation_missed_beside_a_car_does_not_widen_it_but_its_wheels_count():
    """A car 3.9 x 1.6 m: body 0.3-1.5 m up, wheels 0-0.3 m under its corners, reaching 5 cm
    past its side as wheels do. The plane is fitted 8 cm low, so the ring of ground beside it
    (0.4-1.3 m out, at the car's own ground) stands 0.17 m above the plane, like a wheel. It
    lies beside the body, and the wheels under it: the box is the car's, 1.6 m wide; taken
    by height alone the ring widens it past 2 m."""
    rng = np.random.default_rng(5)
    ground_z, plane_z = -1.62, -1.7

    def uniform(low, high, n):
        return np.column_stack([rng.uniform(low[k], high[k], n) for k in range(3)])

    body = uniform((10.05, -0.8, ground_z + 0.3), (13.95, 0.8, ground_z + 1.5), 400)
    wheels = np.vstack([uniform((x - 0.3, y - 0.1, ground_z), (x + 0.3, y + 0.1, ground_z + 0.3), 15)
                        for x in (10.7, 13.3) for y in (-0.75, 0.75)])
    ring = np.column_stack([np.linspace(10.5, 12.0, 12), np.linspace(1.2, 2.1, 12), np.full(12, ground_z + 0.09)])
    cluster = np.vstack([body, wheels, ring])
    under = ground_under(cluster, cluster[:, 2] - plane_z)
    box, _ = fit_cluster(cluster, under, cls="Car")
    assert box.size[1] == pytest.approx(1.7, abs=0.03)  # the body and its wheels' 5 cm either side
    assert box.center[1] == pytest.approx(0.0, abs=0.03)
    by_height, _ = fit_cluster(cluster, under, replace(OneClickConfig(), low_reach_m=np.inf), cls="Car")
    assert by_height.size[1] > 2.0


def test_both_growths_give_the_same_region():
    """grow_region (frontier) and grow_region_graph (all pairs) are one algorithm: the same
    members on a synthetic scan's click neighbourhoods and on random clouds of any density."""
    from latte_ros.cluster import grow_region, grow_region_graph

    rng = np.random.default_rng(5)
    for count, spread in ((300, 2.0), (2000, 4.0), (50, 10.0)):
        points = rng.uniform(-spread, spread, (count, 3))
        for seed in (0, count // 2):
            for min_neighbors in (0, 3, 8):
                assert np.array_equal(grow_region(points, seed, 0.6, min_neighbors),
                                      grow_region_graph(points, seed, 0.6, min_neighbors))
    frame = Synthetic(SyntheticConfig(frames=1, azimuth_steps=900, seed=3))[0]
    prepared = prepare(xyz_array(frame.points, np.float64))
    for record in frame.gt[:6]:
        click = click_point_for(record.box, prepared.nonground_xyz)
        if click is None:
            continue
        regions = [cluster_from_click(prepared.nonground_xyz, click, ClusterConfig(growth=growth))
                   for growth in ("frontier", "graph")]
        assert np.array_equal(*regions) and len(regions[0]) > 0
    with pytest.raises(ValueError, match="growth"):
        cluster_from_click(prepared.nonground_xyz, click, ClusterConfig(growth="flood"))
