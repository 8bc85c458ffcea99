"""Vehicles the LiDAR alone proposes where no image model looks: on synthetic streets with
known answers (outside the camera's view), on a hand-made scene of the clutter that looks
nothing like a vehicle, and on the real kitti_raw drive against YOLOX's fusion proposals."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_path
from latte_ros.datasets.kitti import KittiRaw
from latte_ros.datasets.synthetic import CLASS_IDS, Synthetic, SyntheticConfig
from latte_ros.fusion import FusionConfig, frame_proposals, label_points, project
from latte_ros.geometry import bev_iou
from latte_ros.ground import ground_under, segment_ground
from latte_ros.lidar_proposals import LidarProposalConfig, lidar_proposals
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.occlusion import ScanView
from latte_ros.oneclick import prepare
from latte_ros.segmentation import Detection, ImageLabels, open_model

VEHICLES = ("Car", "Van", "Truck")


def _prepared(points_xyz: np.ndarray):
    """(non-ground points, the ground under each, the scan's lines of sight), as image_fusion has them."""
    prepared = prepare(points_xyz)
    nonground = prepared.nonground_xyz
    under = ground_under(nonground, prepared.ground.height_above_ground(nonground))
    return nonground, under, ScanView(nonground, ground_xyz=prepared.ground_xyz)


def _seen(frame, nonground: np.ndarray) -> np.ndarray:
    height, width = frame.image.shape[:2]
    return project(nonground, frame.calib, width, height).visible


@pytest.mark.parametrize("seed", [7, 13])
def test_vehicles_outside_the_cameras_view_are_proposed_and_clutter_mostly_is_not(seed):
    dataset = Synthetic(SyntheticConfig(frames=21, seed=seed))
    true = false = beside_the_camera = 0
    for k in (0, 10, 20):
        frame = dataset[k]
        nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
        seen = _seen(frame, nonground)
        for record in lidar_proposals(nonground, under, view, LidarProposalConfig(people=False), seen=seen):
            assert record.cls in ("Car", "Van") and record.extra["lidar_only"] and record.source == "proposal"
            beside_the_camera += seen[record.box.contains(nonground)].mean() > 0.5
            best = max((bev_iou(record.box, g.box) for g in frame.gt if g.cls in VEHICLES), default=0.0)
            true += best >= 0.5
            false += best < 0.1
    assert beside_the_camera == 0  # what the camera sees is the image model's
    # measured 13 and 2 (seed 7), 13 and 5 (seed 13: bushes as tall as a car, which the tracker
    # confirms less often than the cars: see benchmarks/bench_lidar_proposals.py)
    assert true >= 10 and false <= 0.5 * true, (true, false)


def _box_surface(centre_xy, size_lwh, bottom_z: float, step_m: float = 0.08) -> np.ndarray:
    """Points on the two faces and the top of an upright box that face a sensor at the origin."""
    (cx, cy), (length, width, height) = centre_xy, size_lwh
    near_x, near_y = cx - np.sign(cx) * length / 2, cy - np.sign(cy) * width / 2
    xs, ys, zs = (np.arange(-s / 2, s / 2 + 1e-9, step_m) for s in (length, width, height))
    face_x = np.array([(near_x, cy + y, bottom_z + height / 2 + z) for y in ys for z in zs])
    face_y = np.array([(cx + x, near_y, bottom_z + height / 2 + z) for x in xs for z in zs])
    top = np.array([(cx + x, cy + y, bottom_z + height) for x in xs for y in ys])
    return np.vstack([face_x, face_y, top])


def test_a_car_and_a_person_are_proposed_and_a_wall_a_pole_a_hedge_and_a_tree_crown_are_not():
    gx, gy = np.meshgrid(np.arange(-30, 30, 0.25), np.arange(-30, 30, 0.25))
    ground = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, -1.7)])
    car = _box_surface((12.0, 4.0), (4.2, 1.8, 1.5), -1.7)
    clutter = [_box_surface((-15.0, 8.0), (12.0, 0.3, 3.5), -1.7),   # a wall
               _box_surface((8.0, -6.0), (0.2, 0.2, 4.5), -1.7),     # a pole
               _box_surface((-8.0, -9.0), (4.0, 1.0, 0.9), -1.7),    # a hedge
               _box_surface((5.0, 10.0), (0.5, 0.4, 1.75), -1.7),    # a person
               _box_surface((-12.0, -3.0), (3.0, 2.0, 1.8), 0.5)]    # a tree crown, 2.2 m up
    points = np.vstack([ground, car, *clutter])
    result = segment_ground(points)
    nonground = points[~result.ground]
    under = ground_under(nonground, result.heights_m[~result.ground])
    everything = lidar_proposals(nonground, under, ScanView(nonground, ground_xyz=points[result.ground]))
    proposed = [r for r in everything if not r.extra.get("moving_only")]
    assert [r.cls for r in proposed] == ["Car"]
    # the person is proposed for the tracker to confirm once it moves; the wall, the pole (4.5 m
    # tall), the hedge and the tree crown are not
    candidates = [r for r in everything if r.extra.get("moving_only")]
    assert [r.cls for r in candidates] == ["Pedestrian"]
    assert np.hypot(candidates[0].box.center[0] - 5.0, candidates[0].box.center[1] - 10.0) < 0.3
    assert np.hypot(proposed[0].box.center[0] - 12.0, proposed[0].box.center[1] - 4.0) < 0.3
    assert proposed[0].box.size[:2] == pytest.approx((4.2, 1.8), abs=0.3)
    assert lidar_proposals(nonground, under, ScanView(nonground), LidarProposalConfig(where="off")) == []
    assert lidar_proposals(nonground, None, ScanView(nonground)) == []  # no ground: nothing stands on it
    assert lidar_proposals(np.zeros((0, 3)), np.zeros((0, 3)), ScanView(np.zeros((0, 3)))) == []
    with pytest.raises(ValueError, match="one of outside_view"):
        LidarProposalConfig(where="nowhere")


def test_beside_an_image_models_proposals_the_lidars_take_only_what_the_camera_does_not_see():
    frame = Synthetic(SyntheticConfig(frames=1, seed=7))[0]
    nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
    seen = _seen(frame, nonground)
    height, width = frame.image.shape[:2]
    labels = label_points(nonground, open_model("synthetic")(frame.image), project(nonground, frame.calib, width, height))
    boxes = frame_proposals(nonground, labels, ground_under_points=under, ground_xyz=view.ground_xyz)
    image_boxes = [r for r in boxes if not r.extra.get("lidar_only")]
    lidar_boxes = [r for r in boxes if r.extra.get("lidar_only")]
    assert image_boxes and lidar_boxes
    assert all(seen[r.box.contains(nonground)].mean() <= 0.5 for r in lidar_boxes)
    assert len({r.track_id for r in boxes}) == len(boxes)  # one marker id each
    everywhere = FusionConfig(lidar=LidarProposalConfig(where="everywhere"))
    both = frame_proposals(nonground, labels, everywhere, ground_under_points=under, ground_xyz=view.ground_xyz)
    assert all(bev_iou(a.box, b.box) <= everywhere.proposal_overlap_iou for a in both if a.extra.get("lidar_only")
               for b in both if not b.extra.get("lidar_only"))
    # no model looked at the frame: the LiDAR's proposals cover all of it
    alone = frame_proposals(nonground, None, ground_under_points=under, ground_xyz=view.ground_xyz)
    assert len(alone) > len(lidar_boxes) and all(r.extra["lidar_only"] for r in alone)


def _detector(frame, weak: set[int], unseen: set[int]) -> ImageLabels:
    """A detector's output for a synthetic frame: a box round each actor's pixels (ids below
    1000 are the actors, as in the ground truth), scored below the threshold for the ``weak``
    ones, and none at all for the ``unseen`` ones."""
    names = {index: name for name, index in CLASS_IDS.items()}
    instance, pixel_class = frame.extra["image_instance"], frame.extra["image_class"]
    labels = ImageLabels()
    for actor in np.unique(instance[(instance > 0) & (instance < 1000)]):
        rows, cols = np.nonzero(instance == actor)
        if actor in unseen or len(rows) < 50:
            continue
        detection = Detection(np.array([cols.min(), rows.min(), cols.max(), rows.max()], np.float32),
                              names[int(pixel_class[rows[0], cols[0]])], 0.2 if actor in weak else 0.9)
        (labels.weak_detections if actor in weak else labels.detections).append(detection)
    return labels


def test_in_the_cameras_view_the_lidar_boxes_a_car_a_detector_scored_too_low_and_nothing_it_did_not_see():
    frame = Synthetic(SyntheticConfig(frames=1, seed=7))[0]
    nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
    height, width = frame.image.shape[:2]
    projection = project(nonground, frame.calib, width, height)
    in_view = [g for g in frame.gt if g.cls == "Car" and projection.visible[g.box.contains(nonground)].sum() >= 100]
    weak, unseen = {in_view[0].track_id}, {in_view[2].track_id}
    labels = label_points(nonground, _detector(frame, weak, unseen), projection)
    assert not labels.judged[~projection.visible].any()  # outside the view the detector judged nothing
    assert (labels.instance >= 0).sum() < labels.judged.sum() < projection.visible.sum()
    boxes = frame_proposals(nonground, labels, ground_under_points=under, ground_xyz=view.ground_xyz)

    def lidar_box_on(gt) -> bool:
        return any(r.extra.get("lidar_only") and bev_iou(r.box, gt.box) >= 0.5 for r in boxes)
    assert all(lidar_box_on(g) == (g.track_id in weak) for g in in_view)
    # with no weak box over it either, the missed car counts as judged: a hedge or a facade
    # the detector saw no vehicle in is no LiDAR vehicle (the 2 on kitti_object)
    assert not any(r.extra.get("lidar_only") and bev_iou(r.box, g.box) > 0 for r in boxes for g in in_view
                   if g.track_id in unseen)
    # a per-pixel model judged every point it saw: what it did not name is no vehicle
    semantic = label_points(nonground, open_model("synthetic")(frame.image), projection)
    assert np.array_equal(semantic.judged, projection.visible)


def test_on_real_kitti_raw_the_lidar_alone_boxes_the_vehicles_the_image_model_finds(yolox):
    """In the camera's view, against YOLOX's fusion proposals: measured 34 of 41 boxes on
    vehicles YOLOX boxes too (every second frame; the others are vehicles YOLOX missed, or
    not vehicles: there is no ground truth here to tell)."""
    agree = total = 0
    everywhere = LidarProposalConfig(where="everywhere", people=False)
    for frame in list(KittiRaw(shared_path("kitti_raw_2011_09_26")))[::2]:
        nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
        seen = _seen(frame, nonground)
        height, width = frame.image.shape[:2]
        labels = label_points(nonground, yolox(frame.image), project(nonground, frame.calib, width, height))
        image_boxes = frame_proposals(nonground, labels, FusionConfig(lidar=LidarProposalConfig(where="off")),
                                      ground_under_points=under, ground_xyz=view.ground_xyz)
        for record in lidar_proposals(nonground, under, view, everywhere):
            if seen[record.box.contains(nonground)].mean() > 0.5:
                total += 1
                agree += max((bev_iou(record.box, b.box) for b in image_boxes), default=0.0) > 0.3
    assert total >= 30 and agree >= 0.75 * total, (agree, total)


def _people_boxed(people: bool) -> tuple[int, int, int]:
    """(pedestrians and cyclists with 10 or more points, how many of them the pre-labelling
    pipeline boxed without an image model, its person boxes on no person), over 20 frames."""
    from dataclasses import replace

    from latte_ros.pipeline import PipelineConfig, PrelabelPipeline

    config = PipelineConfig()
    config = replace(config, fusion=replace(config.fusion, lidar=LidarProposalConfig(people=people)))
    pipeline = PrelabelPipeline(None, config)
    total = boxed = false = 0
    for frame in Synthetic(SyntheticConfig(frames=20, seed=7)):
        boxes = [r for r in pipeline.run_frame(frame) if r.cls in ("Pedestrian", "Cyclist")]
        points = xyz_array(frame.points, np.float64)
        people_gt = [g for g in frame.gt if g.cls in ("Pedestrian", "Cyclist")]
        for g in people_gt:
            if g.box.contains(points).sum() >= 10:
                total += 1
                boxed += any(bev_iou(r.box, g.box) >= 0.3 for r in boxes)
        false += sum(all(bev_iou(r.box, g.box) < 0.1 for g in people_gt) for r in boxes)
    return total, boxed, false


def test_people_are_boxed_once_they_move_and_poles_are_not():
    """The synthetic street's people all walk or ride (its poles and bushes stand), seen with
    the sensor's poses and no image model: measured 0 of 126 boxed without the LiDAR's person
    candidates, 57 with them (from the 9th frame on: their path must span 0.8 s), no false
    person box either way."""
    total, without, false_without = _people_boxed(people=False)
    total_again, with_people, false_with = _people_boxed(people=True)
    assert total == total_again and total >= 100
    assert without == 0 and false_without == 0  # nothing else proposes a person without an image
    assert with_people >= 0.4 * total and false_with <= 0.05 * with_people, (with_people, false_with, total)


def test_a_van_as_wide_as_a_truck_but_no_taller_than_a_van_is_proposed_as_a_van():
    """2.3-2.6 m wide: the box fit's class guess says Truck by width alone; within a van's
    height and length the LiDAR proposes it as a Van (on seed 11 a 2.4 m wide van drove
    behind the sensor unboxed for all 30 frames: whole-scan operations 0.981 -> 0.749)."""
    gx, gy = np.meshgrid(np.arange(-30, 30, 0.25), np.arange(-30, 30, 0.25))
    ground = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, -1.7)])
    points = np.vstack([ground, _box_surface((-14.0, -6.0), (5.2, 2.45, 2.1), -1.7)])
    result = segment_ground(points)
    nonground = points[~result.ground]
    under = ground_under(nonground, result.heights_m[~result.ground])
    proposed = lidar_proposals(nonground, under, ScanView(nonground, ground_xyz=points[result.ground]))
    assert [r.cls for r in proposed] == ["Van"]
    assert proposed[0].box.size[:2] == pytest.approx((5.2, 2.45), abs=0.3)

    frame = Synthetic(SyntheticConfig(frames=30, seed=11))[0]  # (the scene depends on its length)
    nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
    van = next(g for g in frame.gt if g.cls == "Van")
    assert van.box.size[1] > 2.3 and van.box.center[0] < 0  # behind the sensor, out of the camera's view
    boxes = lidar_proposals(nonground, under, view, seen=_seen(frame, nonground))
    assert max(bev_iou(r.box, van.box) for r in boxes if r.cls == "Van") >= 0.5
