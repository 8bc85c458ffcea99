"""Vehicles the LiDAR alone proposes where no image model looks: on synthetic streets with
known answers (outside the camera's view), on a hand-made scene of the clutter that looks
nothing like a vehicle, and on the real kitti_raw drive against YOLOX's fusion proposals."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import box_surface, shared_path
from latte_ros.datasets.kitti import KittiRaw
from latte_ros.datasets.synthetic import CLASS_IDS, Synthetic, SyntheticConfig
from latte_ros.fusion import FusionConfig, frame_proposals, label_points, project
from latte_ros.geometry import bev_iou
from latte_ros.ground import ground_under, segment_ground
from latte_ros.lidar_proposals import FIT_MAX_POINTS, LidarProposalConfig, lidar_proposals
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
            assert record.extra["lidar_only"] and record.source == "proposal"
            # a truck (or a building's corner) is a candidate its motion confirms
            assert record.cls in ("Car", "Van") or record.cls == "Truck" and record.extra["moving_only"]
            if record.cls == "Truck":
                continue
            beside_the_camera += seen[record.box.contains(nonground)].mean() > 0.5
            best = max((bev_iou(record.box, g.box) for g in frame.gt if g.cls in VEHICLES), default=0.0)
            true += best >= 0.5
            false += best < 0.1
    assert beside_the_camera == 0  # what the camera sees is the image model's
    # measured 19 and 0 (seed 7), 17 and 0 (seed 13); 2 and 5 false before bushes as tall as a
    # car were told from cars by their rough surface (``max_roughness_m``)
    assert true >= 15 and false <= 1, (true, false)


def test_cars_beside_the_sensor_are_fitted_from_one_point_a_voxel_as_well_as_from_all():
    """Two cars 6-7 m from the sensor (seed 7, frame 0) return 5689 and 4644 points; above
    FIT_MAX_POINTS a proposal's fit takes one point per FIT_VOXEL_M voxel (kitti_raw's tanker
    beside the sensor: 30k points, 30-80 ms a fit). Measured: BEV IoU 0.968 and 0.968 (all
    points: 0.956 and 0.963)."""
    frame = Synthetic(SyntheticConfig(frames=1, seed=7))[0]
    near = [g for g in frame.gt if g.extra["num_points"] > FIT_MAX_POINTS]
    assert len(near) == 2
    nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
    proposed = lidar_proposals(nonground, under, view, LidarProposalConfig(where="everywhere"))
    for truth in near:
        best = max(proposed, key=lambda r: bev_iou(r.box, truth.box))
        assert best.cls == "Car" and best.extra["num_points"] > FIT_MAX_POINTS
        assert bev_iou(best.box, truth.box) > 0.93


def test_a_parked_car_with_a_post_beside_it_is_proposed_as_a_car():
    """The synthetic street, seed 72: a car parked 20 m behind the sensor is one cluster with
    the post beside it (57 of its 457 points), whose top (2.39 m) made it taller than a van
    and no vehicle: missed in all 30 frames (s72: 0.964 -> 0.734 operations per object over
    the whole scan). Without the post it is a car (measured BEV IoU 0.89)."""
    frame = Synthetic(SyntheticConfig(frames=30, seed=72))[0]
    truth = next(g for g in frame.gt if g.track_id == 12)
    nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
    proposed = lidar_proposals(nonground, under, view, LidarProposalConfig(where="everywhere"))
    best = max(proposed, key=lambda r: bev_iou(r.box, truth.box))
    assert best.cls == "Car" and bev_iou(best.box, truth.box) > 0.8
    assert best.box.size[2] < 1.8 and best.extra["num_points"] > 400  # the post's points counted, not boxed


def test_a_car_and_a_person_are_proposed_and_a_wall_a_pole_a_hedge_and_a_tree_crown_are_not():
    gx, gy = np.meshgrid(np.arange(-30, 30, 0.25), np.arange(-30, 30, 0.25))
    ground = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, -1.7)])
    car = box_surface((12.0, 4.0), (4.2, 1.8, 1.5), -1.7)
    clutter = [box_surface((-15.0, 8.0), (12.0, 0.3, 3.5), -1.7),   # a wall
               box_surface((8.0, -6.0), (0.2, 0.2, 4.5), -1.7),     # a pole
               box_surface((-8.0, -9.0), (4.0, 1.0, 0.9), -1.7),    # a hedge
               box_surface((5.0, 10.0), (0.5, 0.4, 1.75), -1.7),    # a person
               box_surface((-12.0, -3.0), (3.0, 2.0, 1.8), 0.5)]    # a tree crown, 2.2 m up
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
    not vehicles: there is no ground truth here to tell). Truck candidates, which only their
    motion confirms, are counted apart: measured 14, 6 of them YOLOX's truck 15-17 m ahead
    (BEV IoU 0.71-1.0 to its box), the others 45-60 m off, where YOLOX boxes nothing."""
    agree = total = 0
    trucks: list[float] = []
    everywhere = LidarProposalConfig(where="everywhere", people=False)
    for frame in list(KittiRaw(shared_path("kitti_raw_2011_09_26")))[::2]:
        nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
        seen = _seen(frame, nonground)
        height, width = frame.image.shape[:2]
        labels = label_points(nonground, yolox(frame.image), project(nonground, frame.calib, width, height))
        image_boxes = frame_proposals(nonground, labels, FusionConfig(lidar=LidarProposalConfig(where="off")),
                                      ground_under_points=under, ground_xyz=view.ground_xyz)
        for record in lidar_proposals(nonground, under, view, everywhere):
            if seen[record.box.contains(nonground)].mean() <= 0.5:
                continue
            best = max((bev_iou(record.box, b.box) for b in image_boxes if b.cls == record.cls
                        or record.cls != "Truck"), default=0.0)
            if record.extra.get("moving_only"):
                trucks.append(best)
                continue
            total += 1
            agree += best > 0.3
    assert total >= 30 and agree >= 0.75 * total, (agree, total)
    assert sum(iou > 0.7 for iou in trucks) >= 5, trucks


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
    points = np.vstack([ground, box_surface((-14.0, -6.0), (5.2, 2.45, 2.1), -1.7)])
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


def _proposed(*objects: np.ndarray, config: LidarProposalConfig = LidarProposalConfig(people=False)) -> list:
    """The LiDAR proposals of objects standing on flat ground 1.7 m below the sensor."""
    gx, gy = np.meshgrid(np.arange(-40, 40, 0.25), np.arange(-30, 30, 0.25))
    points = np.vstack([np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, -1.7)]), *objects])
    result = segment_ground(points)
    nonground = points[~result.ground]
    under = ground_under(nonground, result.heights_m[~result.ground])
    return lidar_proposals(nonground, under, ScanView(nonground, ground_xyz=points[result.ground]), config)


def test_a_truck_taller_than_a_van_is_a_candidate_its_motion_confirms_and_a_wall_is_not():
    """Taller than a van: a truck's L (9.5 x 2.5 x 3.2 m), or a truck's rear seen end-on, is
    proposed as a Truck with ``moving_only`` (a building's corner looks the same where the
    beams end below its first storey); a wall as tall shows one long face and is not. On the
    9 synthetic scenes the whole scan's operations per object went 5.424 -> 4.997 (a truck
    driving behind the sensor in two scenes had never been boxed)."""
    truck = box_surface((-20.0, 6.0), (9.5, 2.5, 3.2), -1.7)
    rear = _face(25.0, 1.25, -1.4, 1.5)  # 2.5 m wide, up to 3.2 m above the ground
    wall = box_surface((-15.0, -12.0), (12.0, 0.3, 3.5), -1.7)
    proposed = _proposed(truck, rear, wall)
    assert sorted((r.cls, bool(r.extra.get("moving_only"))) for r in proposed) == [("Truck", True)] * 2
    side = min(proposed, key=lambda r: r.box.center[0])
    assert side.box.center[:2] == pytest.approx((-20.0, 6.0), abs=0.3)
    assert side.box.size == pytest.approx((9.5, 2.5, 3.2), abs=0.3)
    end_on = max(proposed, key=lambda r: r.box.center[0])
    assert abs(np.sin(end_on.box.yaw)) < 0.1 and end_on.box.center[0] - end_on.box.size[0] / 2 == pytest.approx(
        25.0, abs=0.15)  # along the line of sight, from its rear face on, away
    assert _proposed(truck, rear, config=LidarProposalConfig(people=False, trucks=False)) == []


def test_a_truck_passing_close_by_under_the_highest_beam_is_a_truck_candidate():
    """6 m off, a 3.2 m truck's top lies above the highest beam: the LiDAR sees its lowest
    2 m alone, a van's height but no van's length. Where the scan's beams reach higher (a
    pole's top up there), a 9.5 m long, 2 m tall thing is no vehicle."""
    low = box_surface((2.0, 7.25), (9.5, 2.5, 2.0), -1.7)  # what the beams show of it
    assert [(r.cls, r.extra.get("moving_only")) for r in _proposed(low)] == [("Truck", True)]
    pole = box_surface((5.0, -8.0), (0.2, 0.2, 8.0), -1.7)
    assert [r.cls for r in _proposed(low, pole)] == []


def _face(x_m: float, half_width_m: float, z0_m: float, z1_m: float, yaw: float = 0.0, step_m: float = 0.08):
    """Points on an upright face at ``x_m`` ahead (turned ``yaw`` about its centre), as a sensor
    at the origin sees it."""
    ys, zs = np.meshgrid(np.arange(-half_width_m, half_width_m + 1e-9, step_m), np.arange(z0_m, z1_m + 1e-9, step_m))
    local = np.column_stack([np.zeros(ys.size), ys.ravel(), zs.ravel()])
    c, s = np.cos(yaw), np.sin(yaw)
    return local @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) + np.array([x_m, 0.0, 0.0])


def test_a_car_seen_end_on_is_proposed_along_the_line_of_sight_and_a_panel_seen_edge_on_is_not():
    """A car straight ahead or behind shows its rear (or front) alone: a car's width across
    the line of sight and little depth along it, which the extent gates (1.5 m along, 1 m
    across) refused. End-on, its box lies along the line of sight, away from the sensor."""
    gx, gy = np.meshgrid(np.arange(-40, 40, 0.25), np.arange(-10, 10, 0.25))
    ground = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, -1.7)])
    # the bumper, the boot lid, the rear window sloping up to the roof
    rear = _rear_profile(20.0, [(0.0, -1.4), (0.0, -0.8), (0.5, -0.8), (1.0, -0.25)])
    panel = _face(-15.0, 0.8, -1.7, -0.2, yaw=np.pi / 2)   # 1.6 m wide, along the line of sight
    cabinet = _face(-12.0, 0.45, -1.7, -0.2)[:, [1, 0, 2]] + np.array([0.0, 12.0, 0.0])  # 0.9 m wide, to the left
    points = np.vstack([ground, rear, panel, cabinet])
    result = segment_ground(points)
    nonground = points[~result.ground]
    under = ground_under(nonground, result.heights_m[~result.ground])
    view = ScanView(nonground, ground_xyz=points[result.ground])
    proposed = [r for r in lidar_proposals(nonground, under, view) if not r.extra.get("moving_only")]
    assert [r.cls for r in proposed] == ["Car"]
    box = proposed[0].box
    assert abs(np.sin(box.yaw)) < 0.1  # its length along the line of sight
    assert box.size[:2] == pytest.approx((3.9, 1.6), abs=0.2)
    assert box.center[0] - box.size[0] / 2 == pytest.approx(20.0, abs=0.15)  # from the rear face on, away
    assert abs(box.center[1]) < 0.1
    assert lidar_proposals(nonground, under, view, LidarProposalConfig(end_on=False, people=False)) == []


def test_vehicles_seen_end_on_outside_the_view_are_boxed_on_the_synthetic_street():
    """Out of the front camera's view: a car 36 m off seen from behind (seed 21 driving and
    turning, frame 5), and the lower half of a van 30 m off, split from its cabin's rear in
    the clustering (seed 3, frame 12). The van's box is a van's from its rear face on."""
    cases = [(dict(seed=21, ego_speed_mps=10.0, ego_yaw_rate_dps=-4.0), 5, "Car"), (dict(seed=3), 12, "Van")]
    for scene, index, cls in cases:
        frame = Synthetic(SyntheticConfig(frames=30, **scene))[index]
        nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
        seen = _seen(frame, nonground)
        truth = [g for g in frame.gt if g.cls == cls and 25 < np.hypot(*g.box.center[:2]) < 50
                 and abs(np.sin(g.box.yaw - np.arctan2(g.box.center[1], g.box.center[0]))) < 0.3
                 and g.box.contains(nonground).sum() >= 10 and not seen[g.box.contains(nonground)].any()]
        assert truth, (scene, index)
        for end_on, least in ((False, 0.0), (True, 0.5)):
            config = LidarProposalConfig(end_on=end_on, join_stacked=False)  # (joined, the car's parts pass)
            boxes = lidar_proposals(nonground, under, view, config, seen=seen)
            best = max((bev_iou(r.box, g.box) for r in boxes for g in truth if r.cls == cls), default=0.0)
            assert best >= least if end_on else best < 0.1, (scene, end_on, best)


def test_a_person_whose_legs_something_nearer_hides_is_a_candidate_and_a_floating_sign_is_not():
    """Behind a parked car a pedestrian shows the torso alone: its lowest points lie 0.6 m
    above the ground, which alone would make it float like a sign or a crown. Where what lies
    below is hidden by something nearer, it stands; under a sign the rays pass and hit the
    ground beyond, unless a wall in front hides that too."""
    frame = Synthetic(SyntheticConfig(frames=30, seed=21))[15]
    truth = min((g for g in frame.gt if g.cls == "Pedestrian"),
                key=lambda g: np.hypot(g.box.center[0] + 18.85, g.box.center[1] - 8.62))
    nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
    inside = truth.box.contains(nonground)
    assert np.percentile(nonground[inside, 2] - under[inside, 2], 2) > 0.6  # its legs unseen
    for hidden_bottom in (False, True):
        config = LidarProposalConfig(person_hidden_bottom=hidden_bottom)
        boxes = lidar_proposals(nonground, under, view, config, seen=_seen(frame, nonground))
        best = max((bev_iou(r.box, truth.box) for r in boxes if r.cls == "Pedestrian"), default=0.0)
        assert best >= 0.5 if hidden_bottom else best < 0.1, (hidden_bottom, best)
        assert all(r.extra["moving_only"] for r in boxes if r.cls == "Pedestrian")

    gx, gy = np.meshgrid(np.arange(-30, 30, 0.2), np.arange(-30, 30, 0.2))
    ground = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, -1.7)])
    sign = box_surface((12.0, 4.0), (0.5, 0.4, 1.1), -0.9)  # 0.8-1.9 m above the ground
    wall = _face(9.0, 1.5, -1.7, -0.6) + np.array([0.0, 3.0, 0.0])  # 1.1 m tall, in front of it
    behind = ground[:, 0] > 9.0  # what the wall hides: rays crossing x = 9 m below its top
    at_wall = ground[behind] * (9.0 / ground[behind, :1])
    seen = np.ones(len(ground), dtype=bool)
    seen[behind] = ~((at_wall[:, 1] >= 1.5) & (at_wall[:, 1] <= 4.5) & (at_wall[:, 2] <= -0.6))
    for scene, proposed in ((ground, False), (np.vstack([ground[seen], wall]), True)):
        points = np.vstack([scene, sign])
        result = segment_ground(points)
        nonground = points[~result.ground]
        under = ground_under(nonground, result.heights_m[~result.ground])
        people = [r for r in lidar_proposals(nonground, under, ScanView(nonground, ground_xyz=points[result.ground]))
                  if r.cls == "Pedestrian" and np.hypot(r.box.center[0] - 12.0, r.box.center[1] - 4.0) < 0.5]
        assert len(people) == int(proposed), proposed


def _rear_profile(x_m: float, profile_xz, half_width_m: float = 0.8) -> np.ndarray:
    """Points on a vehicle's rear seen from straight behind: ``profile_xz`` (m past ``x_m``,
    height) are the corners of its outline in the vertical plane along the line of sight."""
    stations = np.vstack([np.linspace(p, q, 8, endpoint=False) for p, q in zip(profile_xz[:-1], profile_xz[1:])])
    across = np.arange(-half_width_m, half_width_m + 1e-9, 0.08)
    return np.array([(x_m + x, y, z) for x, z in stations for y in across])


def test_a_car_split_into_its_bumper_and_its_rear_window_is_joined_and_a_queue_of_cars_is_not():
    """35 m behind the sensor a car seen end-on falls into two clusters: its bumper and boot
    (0.15-0.76 m above the ground) and, 1.4 m farther along the line of sight, its rear window
    and roof (0.64-1.32 m); the boot lid between returned nothing. Joined, they are one car
    (seed 7 driving, frame 15: boxed in none of its 30 frames before). Two cars queued one
    behind the other are not joined: the front one is no low part."""
    frame = Synthetic(SyntheticConfig(frames=30, seed=7, ego_speed_mps=8.0))[15]
    truth = min((g for g in frame.gt if g.cls == "Car"), key=lambda g: np.hypot(g.box.center[0] + 35.57,
                                                                               g.box.center[1] + 1.8))
    nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
    for join, least in ((False, 0.0), (True, 0.7)):
        boxes = lidar_proposals(nonground, under, view, LidarProposalConfig(join_stacked=join),
                                seen=_seen(frame, nonground))
        best = max((bev_iou(r.box, truth.box) for r in boxes if r.cls == "Car"), default=0.0)
        assert best >= least if join else best < 0.1, (join, best)

    gx, gy = np.meshgrid(np.arange(-40, 40, 0.25), np.arange(-10, 10, 0.25))
    ground = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, -1.7)])
    front = _rear_profile(20.0, [(0.0, -1.4), (0.0, -0.8), (0.5, -0.8), (1.0, -0.25)])
    behind = _rear_profile(25.0, [(0.6, -0.45), (1.0, -0.2)])  # its rear window over the front car's roof
    points = np.vstack([ground, front, behind])
    result = segment_ground(points)
    nonground = points[~result.ground]
    under = ground_under(nonground, result.heights_m[~result.ground])
    cars = lidar_proposals(nonground, under, ScanView(nonground, ground_xyz=points[result.ground]))
    assert [r.cls for r in cars] == ["Car"] and cars[0].box.size[0] == pytest.approx(3.9, abs=0.2)


def test_a_vans_stepped_back_is_joined_and_a_person_behind_a_car_is_not():
    """The synthetic van's lower body (1.8 m) ends 1.35 m behind its cab's rear, as a pickup's
    bed does: seen end-on 33 m behind the driving sensor (seed 21, frame 10) the scan split it
    into its lower rear (top 1.73 m) and, behind and above it, its cab (1.9-2.1 m). Each was
    boxed, a Car of 3.9 m and a Van of 5.1 (BEV IoU 0.69 and 0.62), and the track took the
    car's class and a length between (d21: 2.87 operations per van box). Joined, they are one
    Van. A person standing behind a car (as high above it, but a third of its width) is not
    joined to it."""
    frame = Synthetic(SyntheticConfig(frames=30, seed=21, ego_speed_mps=10.0, ego_yaw_rate_dps=-4.0))[10]
    truth = next(g for g in frame.gt if g.track_id == 7)
    nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
    joined = lidar_proposals(nonground, under, view, seen=_seen(frame, nonground))
    on_van = [(r.cls, bev_iou(r.box, truth.box)) for r in joined if bev_iou(r.box, truth.box) > 0]
    assert len(on_van) == 1 and on_van[0][0] == "Van" and on_van[0][1] > 0.85, on_van
    apart = lidar_proposals(nonground, under, view, LidarProposalConfig(join_stacked=False),
                            seen=_seen(frame, nonground))
    assert max(bev_iou(r.box, truth.box) for r in apart) < 0.75

    car = _rear_profile(20.0, [(0.0, -1.5), (0.0, -0.75), (0.6, -0.7), (1.3, -0.2)])  # top 1.5 m
    person = np.array([(22.4 + dx, y, z) for dx in (0.0, 0.15) for y in np.arange(-0.25, 0.26, 0.08)
                       for z in np.arange(-0.7, 0.1, 0.08)])  # 1.0-1.8 m above the ground, 1.1 m behind
    (box,) = _proposed(car, person, config=LidarProposalConfig())
    assert box.cls == "Car" and box.box.size[0] == pytest.approx(3.9, abs=0.2)


@pytest.mark.parametrize("index", [17, 19, 20])
def test_a_person_walking_past_a_bush_is_parted_from_it_and_proposed_as_a_person(index):
    """Synthetic turn scene, frames 17-20: a pedestrian 11-13 m behind the sensor walks past a
    low bush and is one cluster with it (frame 19: 221 of its 479 points), which used to be
    proposed as a 3.9 m Car. The bush's points are rough to the beams, the person's not:
    parted, the person is a candidate its motion confirms, and the bush nothing. In frames 17
    and 20 some of the bush's points lay where its beams happen to run smooth, and joined the
    person (a Cyclist's box 0.7 m off, or nothing): they are rough as the points around them."""
    dataset = Synthetic(SyntheticConfig(frames=30, seed=7, ego_speed_mps=8.0, ego_yaw_rate_dps=6.0))
    frame = dataset[index]
    person = next(g for g in frame.gt if g.track_id == 17)
    assert person.cls == "Pedestrian"
    nonground, under, view = _prepared(xyz_array(frame.points, np.float64))
    proposals = lidar_proposals(nonground, under, view, LidarProposalConfig(where="everywhere"))
    over = [r for r in proposals if bev_iou(r.box, person.box) > 0.0]
    assert [r.cls for r in over] == ["Pedestrian"], [(r.cls, r.box) for r in over]
    assert over[0].extra["moving_only"] and bev_iou(over[0].box, person.box) > 0.5
    # nothing is proposed on the bush beside it
    vegetation = {t.instance for t in dataset.static if t.cls == "vegetation"}
    instance = frame.extra["point_instance"][np.all(np.isfinite(xyz_array(frame.points, np.float64)), axis=1)]
    bush = np.isin(instance, list(vegetation))
    points = prepare(xyz_array(frame.points, np.float64)).points_xyz
    for record in proposals:
        if np.hypot(*np.subtract(record.box.center[:2], person.box.center[:2])) > 3.0:
            continue
        inside = record.box.contains(points)
        assert bush[inside].mean() < 0.5 if inside.any() else True, record
