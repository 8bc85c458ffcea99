"""Sensor fusion: model adapters (the real YOLOX-nano and small graphs with the exact output
signatures of the other formats), projection against KITTI's own boxes, point labels,
proposals and crops."""

from __future__ import annotations

import cv2
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from conftest import MODELS, box_surface, detector_fusion, shared_path
from latte_ros.calibration import Calibration
from latte_ros.datasets.kitti import KittiObject, KittiRaw
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.evaluation_fusion import evaluate_fusion
from latte_ros.fusion import LABEL_CLASSES, crop_for_box, label_points, project, proposals
from latte_ros.geometry import Box3D, bev_iou
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.oneclick import prepare
from latte_ros.segmentation import (Detection, ImageLabels, ImageModel, ModelError, SegmentationConfig, open_model,
                                    recognise_format, riders_to_cyclists)

COCO = {"person": 0, "bicycle": 1, "car": 2}


def _iou_2d(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - ix * iy
    return ix * iy / union


def _constant_model(path, input_shape, outputs: dict[str, np.ndarray], input_name="images"):
    """A graph whose outputs are the given tensors (the input feeds a zero term, so it is used)."""
    x = helper.make_tensor_value_info(input_name, TensorProto.FLOAT, input_shape)
    nodes = [helper.make_node("ReduceMean", [input_name], ["mean"], keepdims=0),
             helper.make_node("Mul", ["mean", "zero"], ["nothing"])]
    inits = [numpy_helper.from_array(np.array(0.0, np.float32), "zero")]
    infos = []
    for name, value in outputs.items():
        inits.append(numpy_helper.from_array(value.astype(np.float32), f"{name}_value"))
        nodes.append(helper.make_node("Add", [f"{name}_value", "nothing"], [name]))
        infos.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, list(value.shape)))
    model = helper.make_model(helper.make_graph(nodes, "signature", [x], infos, inits),
                              opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return str(path)


def test_recognise_each_signature():
    assert recognise_format([[1, 3, 416, 416]], [[1, 3549, 85]]) == "yolox"
    assert recognise_format([[1, 3, 640, 640]], [[1, 84, 8400]]) == "yolov8"
    assert recognise_format([[1, 3, 640, 640]], [[1, 116, 8400], [1, 32, 160, 160]]) == "yolov8-seg"
    assert recognise_format([[3, "h", "w"]], [["n", 4], ["n"], ["n"], ["n", 1, 28, 28]]) == "maskrcnn"
    assert recognise_format([[1, 3, 188, 621]], [[1, 6, 188, 621]]) == "semantic"
    with pytest.raises(ModelError):
        recognise_format([[1, 3, 10, 10]], [[5]])


def test_yolov8_adapter_undoes_the_letterbox(tmp_path):
    table = np.zeros((1, 84, 8400))          # one column per cell of the 80/40/20 grids of 640 px
    table[0, :4, 3] = (320, 320, 64, 32)   # centre of the 640 letterbox, 64 x 32 px
    table[0, 4 + COCO["car"], 3] = 0.9
    table[0, :4, 5] = (100, 300, 20, 20)
    table[0, 4 + COCO["person"], 5] = 0.1  # under the score threshold
    model = ImageModel(SegmentationConfig(model_path=_constant_model(tmp_path / "v8.onnx", [1, 3, 640, 640],
                                                                     {"output0": table})))
    assert model.format == "yolov8"
    labels = model(np.zeros((320, 1280, 3), np.uint8))  # scale 0.5, 160 px bars above and below
    assert len(labels.detections) == 1
    car = labels.detections[0]
    assert car.cls == "Car" and car.score == pytest.approx(0.9)
    np.testing.assert_allclose(car.box_xyxy, [576, 128, 704, 192], atol=1e-3)


def test_yolov8_seg_masks(tmp_path):
    table = np.zeros((1, 4 + 80 + 32, 2100))
    table[0, :4, 0] = (160, 160, 100, 100)
    table[0, 4 + COCO["person"], 0] = 0.8
    table[0, 84, 0] = 10.0                   # coefficient on prototype 0
    protos = np.full((1, 32, 80, 80), -10.0)
    protos[0, 0, 30:50, 30:50] = 1.0         # prototype 0: the middle of the 320 px input
    model = ImageModel(SegmentationConfig(model_path=_constant_model(tmp_path / "seg.onnx", [1, 3, 320, 320],
                                                                     {"output0": table, "output1": protos})))
    assert model.format == "yolov8-seg"
    person = model(np.zeros((320, 320, 3), np.uint8)).detections[0]
    assert person.cls == "Pedestrian" and person.mask.shape == (320, 320)
    assert person.mask[160, 160] and not person.mask[20, 20] and not person.mask[160, 300]
    assert 100 * 100 * 0.5 < person.mask.sum() <= 100 * 100


def test_maskrcnn_adapter(tmp_path):
    boxes = np.array([[10, 20, 50, 100], [0, 0, 5, 5]], np.float32)
    labels = np.array([COCO["car"] + 1, COCO["person"] + 1], np.float32)  # 1-based, background 0
    scores = np.array([0.95, 0.05], np.float32)
    masks = np.zeros((2, 1, 28, 28), np.float32)
    masks[0, 0, :, :14] = 1.0                                            # the left half of the box
    path = _constant_model(tmp_path / "mrcnn.onnx", [3, "height", "width"],
                           {"boxes": boxes, "labels": labels, "scores": scores, "masks": masks}, "image")
    model = ImageModel(SegmentationConfig(model_path=path))
    assert model.format == "maskrcnn"
    found = model(np.zeros((120, 160, 3), np.uint8)).detections
    assert len(found) == 1 and found[0].cls == "Car"
    assert found[0].mask[60, 20] and not found[0].mask[60, 45] and not found[0].mask[5, 5]


def test_semantic_adapter_and_class_map(tmp_path):
    logits = np.zeros((1, 3, 40, 80))
    logits[0, 0] = 5.0                        # background everywhere...
    logits[0, 2, 10:30, 20:40] = 10.0         # ...but a Car patch
    labels_file = tmp_path / "seg.labels"
    labels_file.write_text("background\nPedestrian\nCar\n")
    model = ImageModel(SegmentationConfig(model_path=_constant_model(tmp_path / "seg.onnx", [1, 3, 40, 80],
                                                                     {"logits": logits})))
    out = model(np.zeros((80, 160, 3), np.uint8))  # twice the model's size: upsampled back
    assert out.class_map.shape == (80, 160)
    assert out.classes[out.class_map[40, 60]] == "Car" and out.class_map[5, 5] == -1
    # a pixel torn between two object classes is still surely an object
    logits[0, 1, 10:30, 20:40] = 10.0
    (tmp_path / "torn.labels").write_text(labels_file.read_text())
    model = ImageModel(SegmentationConfig(model_path=_constant_model(tmp_path / "torn.onnx", [1, 3, 40, 80],
                                                                     {"logits": logits})))
    out = model(np.zeros((80, 160, 3), np.uint8))
    assert out.score_map[40, 60] == pytest.approx(0.5, abs=0.01)
    assert out.object_map[40, 60] == pytest.approx(1.0, abs=0.01) and out.object_map[5, 5] < 0.05


def test_a_vehicle_the_model_cannot_name_is_still_a_vehicle():
    """A van 20 m ahead that a pixel model paints half Van, half Truck (each about 0.5): no
    class is sure, but that it is an object is, so it is one instance and gets a box; a
    patch the model doubts is an object at all is still dropped."""

    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    rear = np.array([(20.0, y, z) for y in np.arange(-1.0, 1.0, 0.05) for z in np.arange(-1.6, 0.4, 0.05)])
    projection = project(rear, calib, width, height)
    painted = _painted_hull(projection, np.arange(len(rear)), (height, width))
    columns = np.arange(width)[None, :].repeat(height, axis=0)
    class_map = np.where(painted == 0, columns % 2, -1)  # alternate columns Van / Truck
    score = np.full((height, width), 0.5, np.float32)
    for objectness, instances in ((0.98, 1), (0.6, 0)):
        image_labels = ImageLabels(class_map=class_map, score_map=score, classes=("Van", "Truck"),
                                   object_map=np.full((height, width), objectness, np.float32))
        labels = label_points(rear, image_labels, projection)
        assert len(labels.instances) == instances
    boxes = proposals(rear, label_points(rear, ImageLabels(class_map=class_map, score_map=score,
                                                           classes=("Van", "Truck")), projection))
    assert boxes == []  # without objectness (a model giving only scores), the old rule holds


def test_bad_models_are_clear_errors(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        ImageModel(SegmentationConfig(model_path=str(tmp_path / "missing.onnx")))
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ModelError, match="not a readable"):
        ImageModel(SegmentationConfig(model_path=str(tmp_path / "junk.onnx")))
    path = _constant_model(tmp_path / "odd.onnx", [1, 3, 8, 8], {"out": np.zeros(7)})
    with pytest.raises(ModelError, match="unrecognised"):
        ImageModel(SegmentationConfig(model_path=path))


def test_riders_become_cyclists():
    person = Detection(np.array([100.0, 50, 140, 150]), "Pedestrian", 0.8)
    bike = Detection(np.array([90.0, 100, 150, 170]), "@two_wheeler", 0.6)
    lone_bike = Detection(np.array([400.0, 100, 450, 170]), "@two_wheeler", 0.7)
    walker = Detection(np.array([600.0, 50, 640, 150]), "Pedestrian", 0.9)
    out = riders_to_cyclists([person, bike, lone_bike, walker])
    assert sorted(d.cls for d in out) == ["Cyclist", "Pedestrian"]
    cyclist = next(d for d in out if d.cls == "Cyclist")
    np.testing.assert_allclose(cyclist.box_xyxy, [90, 50, 150, 170])


def test_projection_lands_in_kittis_own_2d_boxes():
    for frame in KittiObject(shared_path("kitti_object")):
        xyz = xyz_array(frame.points).astype(float)
        height, width = frame.image.shape[:2]
        for record in frame.gt:
            if record.box is None or record.bbox_2d is None:
                continue
            inside = xyz[record.box.contains(xyz)]
            if len(inside) < 10:
                continue
            projection = project(inside, frame.calib, width, height)
            uv = projection.uv[projection.visible]
            x0, y0, x1, y1 = record.bbox_2d
            held = (uv[:, 0] >= x0 - 2) & (uv[:, 0] <= x1 + 2) & (uv[:, 1] >= y0 - 2) & (uv[:, 1] <= y1 + 2)
            assert held.mean() > 0.95, f"{record.cls} in frame {frame.index}: {held.mean():.2f}"
        behind = project(np.array([[-10.0, 0.0, 0.0]]), frame.calib, width, height)
        assert not behind.visible.any()


def test_box_frustum_picks_the_object_not_the_wall_or_the_pole():
    """A car 15 m ahead, a wall 6 m behind it, a thin pole 5 m in front, all in the 2D box."""
    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    car = np.array([(x, y, z) for x in (15.0,) for y in np.arange(-0.9, 0.9, 0.05) for z in np.arange(-1.4, 0.0, 0.05)])
    side = np.array([(x, -0.9, z) for x in np.arange(15.0, 19.0, 0.1) for z in np.arange(-1.4, 0.0, 0.1)])
    wall = np.array([(21.0, y, z) for y in np.arange(-3, 3, 0.05) for z in np.arange(-1.4, 2.0, 0.05)])
    pole = np.array([(10.0, 0.3, z) for z in np.arange(-1.6, 1.5, 0.05)])
    points = np.vstack([car, side, wall, pole])
    projection = project(points, calib, width, height)
    uv = projection.uv[: len(car) + len(side)]
    box = np.concatenate([uv.min(axis=0) - 3, uv.max(axis=0) + 3])

    labels = label_points(points, ImageLabels(detections=[Detection(box, "Car", 0.9)]), projection)
    chosen = np.flatnonzero(labels.label == LABEL_CLASSES.index("Car") + 1)
    # not the wall, not the pole; and the whole car, though the box is shrunk by 10 % a side
    # against bleeding edges before the object is chosen
    assert sorted(chosen.tolist()) == list(range(len(car) + len(side)))
    boxes = proposals(points, labels)
    assert len(boxes) == 1 and boxes[0].cls == "Car"
    assert bev_iou(boxes[0].box, Box3D((17.0, 0.0, -0.7), (4.0, 1.8, 1.4), 0.0)) > 0.5


def test_a_detected_person_keeps_arms_and_feet_and_a_bollard_is_no_person():
    """A pedestrian 9 m ahead with arms out (beyond the shrunk box), 1.5 m before a hedge, and
    a 0.8 m bollard a detector took for a person."""

    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    ground_z = -1.73
    body = np.array([(9.0 + 0.1 * abs(y), y, z) for y in np.arange(-0.2, 0.21, 0.04)
                     for z in np.arange(ground_z + 0.05, ground_z + 1.75, 0.04)])
    arms = np.array([(9.05, s * y, ground_z + 1.3) for s in (-1, 1) for y in np.arange(0.22, 0.45, 0.03)])
    hedge = np.array([(10.5, y, z) for y in np.arange(-2, 2, 0.05) for z in np.arange(ground_z + 0.1, ground_z + 1.2, 0.05)])
    bollard = np.array([(8.0, 3.0 + 0.1 * np.cos(a), ground_z + z) for a in np.linspace(0, np.pi, 6)
                        for z in np.arange(0.05, 0.8, 0.04)])
    points = np.vstack([body, arms, hedge, bollard])
    projection = project(points, calib, width, height)
    person = np.arange(len(body) + len(arms))
    boxes_2d = [np.concatenate([projection.uv[idx].min(axis=0) - 2, projection.uv[idx].max(axis=0) + 2])
                for idx in (person, np.arange(len(points) - len(bollard), len(points)))]
    labels = label_points(points, ImageLabels(detections=[Detection(boxes_2d[0], "Pedestrian", 0.9),
                                                          Detection(boxes_2d[1], "Pedestrian", 0.5)]), projection)
    assert sorted(labels.instances[0].members.tolist()) == person.tolist()
    ground = np.array([(x, y, ground_z) for x in np.arange(4, 14, 0.3) for y in np.arange(-4, 5, 0.3)])
    boxes = proposals(points, labels, ground)
    assert [b.cls for b in boxes] == ["Pedestrian"]  # the bollard's 0.8 m is below any person
    assert max(boxes[0].box.size[:2]) > 0.85 and boxes[0].box.contains(points[person]).mean() > 0.98  # arms 0.9 m


def test_semantic_patch_on_a_wall_is_dropped_and_half_a_car_becomes_the_car():
    """A pixel model paints a 1 m patch of a 12 m wall as Car, and only the rear half of a car
    15 m ahead: the wall patch is a small share of its LiDAR object (dropped), the half car most
    of its own (completed to all the car's points)."""
    from latte_ros.fusion import FusionConfig

    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    rear = np.array([(15.0, y, z) for y in np.arange(-0.8, 0.8, 0.05) for z in np.arange(-1.5, -0.1, 0.05)])
    side = np.array([(x, -0.8, z) for x in np.arange(15.05, 19.0, 0.05) for z in np.arange(-1.5, -0.1, 0.05)])
    wall = np.array([(x, 6.0, z) for x in np.arange(12.0, 24.0, 0.05) for z in np.arange(-1.6, 1.5, 0.05)])
    points = np.vstack([rear, side, wall])
    car = np.arange(len(rear) + len(side))
    projection = project(points, calib, width, height)
    assert projection.visible.all()
    painted_car = car[points[car, 0] < 16.5]
    patch = len(car) + np.flatnonzero((wall[:, 0] > 17.0) & (wall[:, 0] < 18.0) & (wall[:, 2] < 0.0))
    class_map = np.full((height, width), -1, dtype=np.int64)
    painted_uv = projection.uv[np.concatenate([painted_car, patch])].astype(int)
    class_map[painted_uv[:, 1], painted_uv[:, 0]] = 0
    class_map = np.where(cv2.dilate((class_map == 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0, 0, -1)
    image_labels = ImageLabels(class_map=class_map, score_map=np.ones((height, width), np.float32),
                               classes=("Car",))
    labels = label_points(points, image_labels, projection)
    assert len(labels.instances) == 1
    assert set(labels.instances[0].members.tolist()) == set(car.tolist())
    assert not labels.label[len(car):].any()
    boxes = proposals(points, labels)
    assert len(boxes) == 1 and bev_iou(boxes[0].box, Box3D((17.0, 0.0, -0.8), (4.0, 1.6, 1.4), 0.0)) > 0.8
    # without the check the patch is a car and the box holds only the painted part
    unchecked = FusionConfig(min_component_share=0.0, adopt_component=False)
    labels = label_points(points, image_labels, projection, unchecked)
    assert len(labels.instances) == 2 and labels.label[len(car):].any()


def _painted_hull(projection, members, shape) -> np.ndarray:
    """A class map with the convex hull of the members' pixels painted class 0 (a model
    paints regions, not the pixels the beams happen to hit)."""
    class_map = np.zeros(shape, dtype=np.uint8)
    hull = cv2.convexHull(projection.uv[members].astype(np.int32))
    cv2.fillConvexPoly(class_map, hull, 1)
    return np.where(class_map > 0, 0, -1)


def _passing_van():
    """(points, projection, image size) of a van passing on the left, its side and rear seen,
    most of it beyond the image's side edge."""
    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    side = np.array([(x, 4.5, z) for x in np.arange(1.0, 6.1, 0.05) for z in np.arange(-1.6, 0.5, 0.05)])
    rear = np.array([(6.1, y, z) for y in np.arange(4.5, 6.4, 0.05) for z in np.arange(-1.6, 0.5, 0.05)])
    points = np.vstack([side, rear])
    return points, project(points, calib, width, height), (width, height)


def test_semantic_instance_of_an_object_leaving_the_view_takes_all_of_it():
    """A van passing on the left, mostly beyond the image's side edge: the painted part is the
    whole of what is in view, so the instance is the whole van, and so is its box."""

    points, projection, (width, height) = _passing_van()
    assert 0.05 < projection.visible.mean() < 0.6  # most of the van is out of view
    image_labels = ImageLabels(class_map=_painted_hull(projection, np.flatnonzero(projection.visible),
                                                       (height, width)),
                               score_map=np.ones((height, width), np.float32), classes=("Van",))
    labels = label_points(points, image_labels, projection)
    assert len(labels.instances) == 1 and len(labels.instances[0].members) == len(points)
    boxes = proposals(points, labels, np.array([(x, y, -1.7) for x in range(0, 9) for y in range(2, 9)], float))
    assert len(boxes) == 1 and bev_iou(boxes[0].box, Box3D((3.55, 5.45, -0.6), (5.1, 1.9, 2.2), 0.0)) > 0.8


def test_paint_spilt_on_an_object_leaving_the_view_does_not_keep_it_from_taking_all_of_it():
    """The same van with its top rows painted apart, a second, small blob: of the same class it
    is paint spilt on the van, and the van is still taken whole; of another class it may be a
    second object on the van's points, and the van keeps its painted part in view."""

    points, projection, (width, height) = _passing_van()
    visible = np.flatnonzero(projection.visible)
    body = _painted_hull(projection, visible[points[visible, 2] < 0.0], (height, width))
    top = _painted_hull(projection, visible[points[visible, 2] > 0.3], (height, width)) == 0
    ground = np.array([(x, y, -1.7) for x in range(0, 9) for y in range(2, 9)], float)
    for top_class, whole in ((0, True), (1, False)):
        class_map = np.where(top, top_class, body)
        image_labels = ImageLabels(class_map=class_map, score_map=np.ones((height, width), np.float32),
                                   classes=("Van", "Car"))
        labels = label_points(points, image_labels, projection)
        van = max(labels.instances, key=lambda i: len(i.members))
        assert van.cls == "Van" and (len(van.members) == len(points)) == whole
        assert whole == (bev_iou(proposals(points, labels, ground)[0].box,
                                 Box3D((3.55, 5.45, -0.6), (5.1, 1.9, 2.2), 0.0)) > 0.8)


def test_a_detected_car_cut_by_the_image_edge_takes_its_part_beyond():
    """A car beside the ego, its rear beyond the image's side edge: the detector's box touches
    the edge, so the car is its LiDAR object in view and beyond (a box made from the part in
    view alone is too short or sits too far forward); a box away from the edge takes nothing
    beyond, and a wall along the street beyond the edge is not taken."""

    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    ground_z = -1.73
    side = np.array([(x, 3.2, z) for x in np.arange(2.6, 6.5, 0.05) for z in np.arange(ground_z + 0.3, ground_z + 1.5, 0.05)])
    rear = np.array([(2.6, y, z) for y in np.arange(3.2, 4.8, 0.05) for z in np.arange(ground_z + 0.3, ground_z + 1.5, 0.05)])
    car = np.vstack([side, rear])
    wall = np.array([(x, 9.0, z) for x in np.arange(-5.0, 5.0, 0.1) for z in np.arange(ground_z + 0.2, ground_z + 2.0, 0.1)])
    ground = np.array([(x, y, ground_z) for x in range(-2, 10) for y in range(0, 10)], float)
    for points, car_count in ((car, len(car)), (np.vstack([car, wall]), len(car))):
        projection = project(points, calib, width, height)
        in_view = projection.visible[:car_count]
        assert 0.2 < in_view.mean() < 0.9  # the car's rear is out of view
        uv = projection.uv[:car_count][in_view]
        touching = np.array([0.0, uv[:, 1].min(), uv[:, 0].max(), float(height)])  # left and bottom edges
        labels = label_points(points, ImageLabels(detections=[Detection(touching, "Car", 0.9)]), projection)
        assert len(labels.instances) == 1
        members = labels.instances[0].members
        assert set(members.tolist()) == set(range(car_count))
        boxes = proposals(points, labels, ground)
        assert len(boxes) == 1 and bev_iou(boxes[0].box, Box3D((4.55, 4.0, -1.0), (3.9, 1.6, 1.5), 0.0)) > 0.75
    # the same box off the edges: only the part in view
    off_edge = touching + np.array([5.0, 0.0, 0.0, -5.0])
    labels = label_points(car, ImageLabels(detections=[Detection(off_edge, "Car", 0.9)]), project(car, calib, width, height))
    assert len(labels.instances) == 1 and project(car, calib, width, height).visible[labels.instances[0].members].all()


def test_a_cyclist_behind_a_car_in_one_painted_blob_is_its_own_object():
    """A cyclist 1.5 m behind a car's rear, overlapping it in the image: one blob of object
    pixels, and along the ray their gap counts little (``blob_radial_scale``), but they are
    two LiDAR objects whose pixels say vehicle and person: two instances, not a 'truck'."""

    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    car = np.array([(10.0, y, z) for y in np.arange(-0.8, 0.8, 0.05) for z in np.arange(-1.6, -0.3, 0.05)])
    cyclist = np.array([(11.5, y, z) for y in np.arange(0.5, 0.8, 0.05) for z in np.arange(-1.6, 0.0, 0.05)])
    points = np.vstack([car, cyclist])
    projection = project(points, calib, width, height)
    assert projection.visible.all()
    painted = np.full((height, width), -1, dtype=np.int32)
    for members, cls in ((np.arange(len(car)), 0), (len(car) + np.arange(len(cyclist)), 1)):
        hull = cv2.convexHull(projection.uv[members].astype(np.int32))
        cv2.fillConvexPoly(painted, hull, cls)
    class_map = painted.astype(np.int64)
    image_labels = ImageLabels(class_map=class_map, score_map=np.ones((height, width), np.float32),
                               classes=("Car", "Cyclist"))
    assert cv2.connectedComponents((class_map >= 0).astype(np.uint8))[0] == 2  # background + one blob
    labels = label_points(points, image_labels, projection)
    found = {inst.cls: set(inst.members.tolist()) for inst in labels.instances}
    assert found == {"Car": set(range(len(car))), "Cyclist": set(range(len(car), len(points)))}


def test_a_person_touching_a_wall_beyond_the_view_is_not_the_wall():
    """A pedestrian at the image's side edge leaning on a garden wall that runs on out of
    view: their LiDAR object is the wall too, 11 m long. A person takes only their own
    points, so the box is a pedestrian's, not an 11 m "truck"; a van along that wall still
    takes its part beyond the edge (``test_semantic_instance_of_an_object_leaving_the_view``)."""

    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    ground_z = -1.73
    edge_y = 8.0 * np.tan(np.deg2rad(35.0))  # the wall runs from in view to well beyond the edge
    person = np.array([(8.0 + 0.3 * np.cos(a), edge_y - 1.0 + 0.3 * np.sin(a), z)
                       for a in np.linspace(np.pi / 2, 1.5 * np.pi, 12) for z in np.arange(ground_z + 0.1, ground_z + 1.75, 0.05)])
    wall = np.array([(x, edge_y - 0.5, z) for x in np.arange(8.0, 1.0, -0.1) for z in np.arange(ground_z + 0.1, ground_z + 1.2, 0.05)])
    points = np.vstack([person, wall])
    projection = project(points, calib, width, height)
    on_person = np.arange(len(person))
    assert projection.visible[on_person].all() and projection.visible[len(person):].mean() < 0.5
    class_map = _painted_hull(projection, on_person, (height, width))
    image_labels = ImageLabels(class_map=class_map, score_map=np.ones((height, width), np.float32),
                               classes=("Pedestrian",))
    labels = label_points(points, image_labels, projection)
    assert len(labels.instances) == 1
    members = labels.instances[0].members
    assert (members < len(person)).mean() > 0.9  # the person, not the wall
    ground = np.array([(x, y, ground_z) for x in range(0, 12) for y in range(-2, 12)], float)
    boxes = proposals(points, labels, ground)
    assert [b.cls for b in boxes] == ["Pedestrian"] and max(boxes[0].box.size[:2]) < 1.2


def _upright(x: float, y: float, half_width_m: float, z_from: float, z_to: float) -> np.ndarray:
    """Points on the sensor-facing surface of an upright object (a person, a pole, a bush)."""
    return np.array([(x + 0.1 * abs(dy), y + dy, z) for dy in np.arange(-half_width_m, half_width_m + 1e-9, 0.05)
                     for z in np.arange(z_from, z_to, 0.04)])


def test_a_person_the_model_painted_only_a_head_of_is_still_a_person():
    """A semantic model that paints only a few pixels of a dark pedestrian 25 m ahead (their
    head) finds too few points for an instance; the LiDAR object under those pixels is a
    person seen from feet to top, and becomes one. The same few person pixels on a pole whose
    top the highest beam cut, on a 1.1 m bush and on a tree's crown (nothing under it) make
    no person."""
    from latte_ros.fusion import FusionConfig

    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    ground_z = -1.73
    objects = [_upright(25.0, 0.0, 0.2, ground_z + 0.05, ground_z + 1.75),  # the pedestrian
               _upright(25.0, 3.0, 0.05, ground_z + 0.05, ground_z + 2.0),  # a pole up to the highest beam
               _upright(25.0, -3.0, 0.5, ground_z + 0.05, ground_z + 1.1),  # a bush
               _upright(25.0, 6.0, 0.6, ground_z + 1.1, ground_z + 1.7)]    # a tree's crown
    points = np.vstack(objects)
    starts = np.cumsum([0] + [len(o) for o in objects])
    projection = project(points, calib, width, height)
    assert projection.visible.all()
    class_map = np.full((height, width), -1, dtype=np.int64)
    for start, obj in zip(starts, objects):
        top = start + np.argsort(-obj[:, 2])[:4]  # the model painted the top four points' pixels
        uv = projection.uv[top].astype(int)
        class_map[uv[:, 1], uv[:, 0]] = 0
    image_labels = ImageLabels(class_map=class_map, score_map=np.full((height, width), 0.9, np.float32),
                               classes=("Pedestrian",))
    ground = np.array([(x, y, ground_z) for x in np.arange(20, 30, 0.5) for y in np.arange(-5, 9, 0.5)])
    boxes = proposals(points, label_points(points, image_labels, projection), ground)
    assert [b.cls for b in boxes] == ["Pedestrian"]
    assert boxes[0].box.contains(objects[0]).mean() > 0.95 and 1.6 < boxes[0].box.size[2] < 1.9
    # a glimpse is not an instance without the rule: the person is lost
    off = FusionConfig(min_glimpse_points=0)
    assert proposals(points, label_points(points, image_labels, projection, off), ground, config=off) == []


def test_a_person_whose_legs_a_car_in_front_hides_is_still_a_person():
    """A pedestrian 25 m ahead behind a car at 20 m: the scan sees them from 1.1 m up, and the
    model paints only their head. Their box stands on the ground, since something nearer
    hides the space under their lowest point; the same upper body with nothing in front of
    it (a crown in the air) is no person."""
    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    ground_z = -1.73
    hidden = _upright(25.0, 0.0, 0.2, ground_z + 1.1, ground_z + 1.75)
    car = np.array([(20.0, y, z) for y in np.arange(-1.0, 1.0, 0.05) for z in np.arange(ground_z + 0.2, ground_z + 1.2, 0.05)])
    floating = _upright(25.0, 4.0, 0.2, ground_z + 1.1, ground_z + 1.75)
    building = np.array([(40.0, y, z) for y in np.arange(-10.0, 10.0, 0.1) for z in np.arange(ground_z, ground_z + 6.0, 0.1)])
    points = np.vstack([hidden, car, floating, building])
    projection = project(points, calib, width, height)
    class_map = np.full((height, width), -1, dtype=np.int64)
    for start, obj in ((0, hidden), (len(hidden) + len(car), floating)):
        uv = projection.uv[start + np.argsort(-obj[:, 2])[:4]].astype(int)  # their heads' pixels
        class_map[uv[:, 1], uv[:, 0]] = 0
    _, boxes = _semantic_proposals(points, projection, class_map, ground_z, (15, 30), (-5, 8), score=0.9)
    assert [b.cls for b in boxes] == ["Pedestrian"]
    box = boxes[0].box
    assert box.contains(hidden).mean() > 0.95 and abs(box.bottom_z - ground_z) < 0.05 and 1.6 < box.size[2] < 1.9


def _semantic_proposals(points, projection, class_map, ground_z, x_range, y_range, score=0.95,
                        classes=("Pedestrian",)):
    """(point labels, proposals) of a semantic model that painted ``class_map`` with ``score``,
    over flat ground at ``ground_z`` sampled every 0.5 m across the ranges."""

    height, width = class_map.shape
    image_labels = ImageLabels(class_map=class_map, score_map=np.full((height, width), score, np.float32),
                               classes=classes)
    labels = label_points(points, image_labels, projection)
    ground = np.array([(x, y, ground_z) for x in np.arange(*x_range, 0.5) for y in np.arange(*y_range, 0.5)])
    return labels, proposals(points, labels, ground)


def test_a_walker_brushing_a_hedge_is_a_person_and_a_patch_on_a_wall_is_not():
    """A pedestrian walks 0.1 m in front of a hedge: one LiDAR object with it, of which the
    person is a small share, and the model's paint bleeds onto the hedge beside them. Their
    points stand as a person (nothing of the hedge over them), so they become one, without
    the hedge. A person-sized patch the model painted on a 3 m wall is as small a share of
    its object, but the wall stands over it: no person."""

    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    ground_z = -1.73
    walker = _upright(20.0, 4.45, 0.2, ground_z + 0.05, ground_z + 1.75)
    hedge = np.array([(x, 4.75, z) for x in np.arange(15.0, 25.0, 0.05) for z in np.arange(ground_z + 0.05, ground_z + 1.2, 0.05)])
    azimuth = np.arctan2(hedge[:, 1], hedge[:, 0])
    walker_azimuth = np.arctan2(walker[:, 1], walker[:, 0])
    hedge = hedge[(azimuth < walker_azimuth.min()) | (azimuth > walker_azimuth.max())]  # hidden by the walker
    wall = np.array([(x, -6.0, z) for x in np.arange(15.0, 25.0, 0.05) for z in np.arange(ground_z + 0.05, ground_z + 3.0, 0.05)])
    points = np.vstack([walker, hedge, wall])
    on_walker = np.arange(len(walker))
    patch = len(walker) + len(hedge) + np.flatnonzero((np.abs(wall[:, 0] - 20.0) < 0.25) & (wall[:, 2] < ground_z + 1.7))
    projection = project(points, calib, width, height)
    assert projection.visible.all()
    # the paint bleeds onto the hedge just beside the walker (0.4 deg of azimuth)
    hedge_azimuth = np.arctan2(hedge[:, 1], hedge[:, 0])
    bleed = len(walker) + np.flatnonzero((hedge_azimuth > walker_azimuth.max())
                                         & (hedge_azimuth < walker_azimuth.max() + np.deg2rad(0.4)))
    assert len(bleed) >= 10
    painted = np.maximum(_painted_hull(projection, on_walker, (height, width)), _painted_hull(projection, patch, (height, width)))
    uv = projection.uv[bleed].astype(int)
    painted[uv[:, 1], uv[:, 0]] = 0
    labels, boxes = _semantic_proposals(points, projection, painted, ground_z, (12, 28), (-8, 8))
    assert [b.cls for b in boxes] == ["Pedestrian"]
    box = boxes[0].box
    assert box.contains(walker).mean() > 0.95 and max(box.size[:2]) < 1.0
    person = next(i for i in labels.instances if np.isin(on_walker, i.members).all())
    assert np.isin(person.members, np.concatenate([on_walker, bleed])).all()  # not the hedge


def test_a_person_painted_in_one_blob_with_a_pole_beside_them_is_boxed_alone():
    """A pedestrian walks past a pole 0.9 m nearer the sensor and 0.4 m aside, and the model
    paints both in one blob: one blob, gaps along the ray counting little, but two LiDAR
    objects. A person is one object, so the instance is the one holding most of it, and the
    box holds the person, not the person and the pole."""

    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    ground_z = -1.73
    walker = _upright(12.0, -1.0, 0.2, ground_z + 0.05, ground_z + 1.75)
    pole = _upright(11.1, -0.45, 0.05, ground_z + 0.05, ground_z + 1.95)
    points = np.vstack([walker, pole])
    projection = project(points, calib, width, height)
    assert projection.visible.all()
    painted = _painted_hull(projection, np.arange(len(points)), (height, width))
    _, boxes = _semantic_proposals(points, projection, painted, ground_z, (8, 16), (-4, 3))
    assert [b.cls for b in boxes] == ["Pedestrian"]
    box = boxes[0].box
    assert box.contains(walker).mean() > 0.95 and not box.contains(pole).any()
    assert max(box.size[:2]) < 1.0


def test_a_person_the_model_is_unsure_of_is_boxed_when_seen_whole_and_a_bush_or_car_is_not():
    """A model unsure of its paint (mean probability 0.7, under ``min_semantic_confidence``)
    on a pedestrian, on a 1.1 m bush it took for one and on a car. A person-class instance it
    is unsure of is kept if its box shows a whole person, feet to a person's height: the
    pedestrian is boxed, the bush is not; an unsure car is dropped as before (a patch of wall)."""

    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    ground_z = -1.73
    walker = _upright(14.0, 2.0, 0.2, ground_z + 0.05, ground_z + 1.75)
    bush = _upright(14.0, -1.0, 0.5, ground_z + 0.05, ground_z + 1.1)
    car = np.array([(x, -4.0, z) for x in np.arange(12.0, 16.0, 0.05) for z in np.arange(ground_z + 0.2, ground_z + 1.5, 0.05)])
    # unpainted, higher in the sensor's view than any of them: no top is cut by the highest beam
    building = np.array([(30.0, y, z) for y in np.arange(-8.0, 8.0, 0.1) for z in np.arange(ground_z, ground_z + 6.0, 0.1)])
    points = np.vstack([walker, bush, car, building])
    starts = np.cumsum([0, len(walker), len(bush), len(car)])
    projection = project(points, calib, width, height)
    assert projection.visible.all()
    class_map = np.full((height, width), -1, dtype=np.int64)
    for cls_index, (start, end) in zip((0, 0, 1), zip(starts[:-1], starts[1:])):
        class_map = np.maximum(class_map, np.where(_painted_hull(projection, np.arange(start, end), (height, width)) == 0,
                                                   cls_index, -1))
    image_labels = ImageLabels(class_map=class_map, score_map=np.full((height, width), 0.7, np.float32),
                               classes=("Pedestrian", "Car"))
    ground = np.array([(x, y, ground_z) for x in np.arange(10, 18, 0.5) for y in np.arange(-6, 4, 0.5)])
    boxes = proposals(points, label_points(points, image_labels, projection), ground)
    assert [b.cls for b in boxes] == ["Pedestrian"]
    assert boxes[0].box.contains(walker).mean() > 0.95
    # a model sure of the same paint is trusted: the car, and the bush as a 1.1 m person
    sure = ImageLabels(class_map=class_map, score_map=np.full((height, width), 0.9, np.float32),
                       classes=("Pedestrian", "Car"))
    assert sorted(b.cls for b in proposals(points, label_points(points, sure, projection), ground)) == \
        ["Car", "Pedestrian", "Pedestrian"]


def test_a_pole_by_the_sensor_painted_as_a_rider_is_no_person():
    """Near the sensor the highest beam cuts a pole and a tall person alike; the model paints
    both as cyclists. The pole, 0.24 m across, is no person; the person, as wide as their
    shoulders, is still one."""

    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    ground_z = -1.73
    top_beam = np.tan(np.deg2rad(2.0))  # the elevation of the highest point either shows
    pole = np.array([(4.0 - 0.12 * np.cos(a), 1.5 + 0.12 * np.sin(a), z) for a in np.linspace(-1.2, 1.2, 7)
                     for z in np.arange(ground_z + 0.05, 4.0 * top_beam, 0.04)])
    person = _upright(4.5, -1.0, 0.22, ground_z + 0.05, 4.5 * top_beam)
    points = np.vstack([pole, person])
    projection = project(points, calib, width, height)
    assert projection.visible.mean() > 0.5  # their feet are below the image: the LiDAR object is adopted whole
    class_map = np.maximum(_painted_hull(projection, np.arange(len(pole)), (height, width)),
                           _painted_hull(projection, len(pole) + np.arange(len(person)), (height, width)))
    image_labels = ImageLabels(class_map=class_map, score_map=np.full((height, width), 0.95, np.float32),
                               classes=("Cyclist",))
    ground = np.array([(x, y, ground_z) for x in np.arange(1, 9, 0.5) for y in np.arange(-4, 4, 0.5)])
    boxes = proposals(points, label_points(points, image_labels, projection), ground)
    assert len(boxes) == 1 and boxes[0].box.contains(person).mean() > 0.95


def test_semantic_blob_joins_a_grazing_side_and_splits_objects_apart_in_depth():
    """A truck's side seen at a grazing angle is sampled in beam columns 1.2 m apart along the
    ray: one painted blob, one instance. Two cars one behind the other, 6 m apart, overlap in
    the image as one blob: two instances."""

    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    zs = np.arange(-1.6, 1.2, 0.1)
    truck = np.array([(x, -3.0, z) for x in np.arange(12.0, 22.0, 1.2) for z in zs])
    projection = project(truck, calib, width, height)
    labels = label_points(truck, ImageLabels(class_map=_painted_hull(projection, np.arange(len(truck)),
                                                                     (height, width)),
                                             score_map=np.ones((height, width), np.float32), classes=("Truck",)),
                          projection)
    assert len(labels.instances) == 1 and len(labels.instances[0].members) == len(truck)

    def car_rear(x: float) -> np.ndarray:
        return np.array([(x, y, z) for y in np.arange(-0.8, 0.8, 0.1) for z in np.arange(-1.6, -0.2, 0.1)])

    cars = np.vstack([car_rear(15.0), car_rear(21.0) + (0.0, 0.5, 0.3)])
    projection = project(cars, calib, width, height)
    labels = label_points(cars, ImageLabels(class_map=_painted_hull(projection, np.arange(len(cars)),
                                                                    (height, width)),
                                            score_map=np.ones((height, width), np.float32), classes=("Car",)),
                          projection)
    assert sorted(len(i.members) for i in labels.instances) == [len(cars) // 2, len(cars) // 2]


def test_cars_parked_in_a_row_painted_as_one_blob_are_one_box_each():
    """Seen down the road, two cars parked 1.2 m apart are one painted blob, and with the gap
    along the ray counting little (the grazing side above) they were one 9 m instance: a
    Truck over both (the synthetic street, seed 26: BEV IoU 0.23 and 0.31 with the cars).
    Each LiDAR object in it as long as a vehicle is one now, and its size names it a car."""
    calib = Synthetic(SyntheticConfig(frames=1)).calib
    width, height = calib.image_size
    size = (4.0, 1.7, 1.5)  # parked along the road (+x), their near sides 4.5 m to the left
    first_box, second_box = (Box3D((x, 5.35, -0.98), size, 0.0) for x in (10.0, 15.2))
    first, second = (box_surface(box.center[:2], size, -1.73) for box in (first_box, second_box))
    points = np.vstack([first, second])
    projection = project(points, calib, width, height)
    assert projection.visible.mean() > 0.9
    painted = ImageLabels(class_map=_painted_hull(projection, np.arange(len(points)), (height, width)),
                          score_map=np.full((height, width), 0.9, np.float32), classes=("Truck",))
    labels = label_points(points, painted, projection)
    assert sorted(len(i.members) for i in labels.instances) == sorted([len(first), len(second)])
    ground = np.array([(x, y, -1.73) for x in np.arange(2, 22, 0.5) for y in np.arange(0, 9, 0.5)])
    boxes = proposals(points, labels, ground)
    for truth in (first_box, second_box):
        best = max(boxes, key=lambda r: bev_iou(r.box, truth))
        assert best.cls == "Car" and bev_iou(best.box, truth) > 0.7, (best.cls, bev_iou(best.box, truth))


def test_the_parked_cars_the_shipped_model_paints_as_a_truck_are_boxed_as_cars():
    """The synthetic street, seed 26, frame 0: the shipped segmenter paints two cars parked
    in a row 10 and 14 m out as Truck. Measured: Car at BEV IoU 0.95 and 0.82 (before: one
    Truck over both, 0.31 and 0.23)."""
    frame = Synthetic(SyntheticConfig(frames=30, seed=26))[0]
    prepared = prepare(xyz_array(frame.points, np.float64))
    nonground = prepared.nonground_xyz
    projection = project(nonground, frame.calib, frame.image.shape[1], frame.image.shape[0])
    labels = label_points(nonground, open_model("synthetic")(frame.image), projection)
    boxes = proposals(nonground, labels, prepared.ground)
    for track_id in (11, 12):
        truth = next(g for g in frame.gt if g.track_id == track_id)
        best = max(boxes, key=lambda r: bev_iou(r.box, truth.box))
        assert best.cls == "Car" and bev_iou(best.box, truth.box) > 0.75, (track_id, best.cls)


def test_proposals_in_kittis_dontcare_regions_are_not_false():
    """KITTI marks regions of unlabelled objects DontCare (2D only); as in KITTI's own
    evaluation, a proposal there is neither right nor false. Frame 007347 has four."""
    from latte_ros.evaluation_fusion import FusionTally, counted_gt, score_boxes
    from latte_ros.labels import LabelRecord

    frame = KittiObject(shared_path("kitti_object"))[2]
    regions = [r.bbox_2d for r in frame.gt if r.cls == "DontCare"]
    assert len(regions) == 4
    gt, ignored = counted_gt(frame, xyz_array(frame.points).astype(float))
    in_region = Box3D((42.1, 10.6, -0.6), (0.8, 0.6, 1.75), 0.0)   # projects into DontCare (407, 172, 440, 207)
    nowhere = Box3D((20.0, -8.0, -0.8), (0.8, 0.6, 1.75), 0.0)     # on no GT object, in no region
    tally = FusionTally()
    boxes = [LabelRecord(2, "Pedestrian", b) for b in (in_region, nowhere)]
    score_boxes(2, gt, ignored, boxes, {}, tally, calib=frame.calib)
    assert tally.false == {"Pedestrian": 1}
    tally = FusionTally()
    score_boxes(2, gt, ignored, boxes, {}, tally)  # without a camera DontCare cannot apply
    assert tally.false == {"Pedestrian": 2}


def test_a_box_outside_the_cameras_view_counts_only_over_the_whole_scan():
    """In the camera's view GT counts there alone, so a box behind the camera is neither right
    nor false; over the whole scan (a team labelling all around) the same box on nothing is a
    false one, and the objects there count."""
    from latte_ros.evaluation_fusion import evaluate_boxes
    from latte_ros.labels import LabelRecord

    dataset = Synthetic(SyntheticConfig(frames=1, seed=7))
    behind = LabelRecord(0, "Car", Box3D((-6.0, -30.0, -1.0), (3.9, 1.6, 1.5), 0.0), track_id=1)
    assert max(bev_iou(behind.box, g.box) for g in dataset[0].gt) == 0.0
    in_view = evaluate_boxes(dataset, {0: [behind]}, "prelabel")["overall"]
    whole = evaluate_boxes(dataset, {0: [behind]}, "prelabel", full_scan=True)["overall"]
    assert in_view["false_proposals"] == 0 and whole["false_proposals"] == 1
    assert whole["instances"] > 2 * in_view["instances"]  # most objects lie outside a front camera's view


def test_crop_of_a_box():
    frame = KittiObject(shared_path("kitti_object"))[0]
    pedestrian = next(r for r in frame.gt if r.cls == "Pedestrian")
    xyz = xyz_array(frame.points).astype(float)
    patch, (x0, y0, x1, y1) = crop_for_box(pedestrian.box, xyz, frame.image, frame.calib)
    assert patch.shape == (y1 - y0, x1 - x0, 3)
    assert _iou_2d((x0, y0, x1, y1), pedestrian.bbox_2d) > 0.5
    assert x0 <= pedestrian.bbox_2d[0] + 5 and x1 >= pedestrian.bbox_2d[2] - 5
    assert crop_for_box(Box3D((-20, 0, 0), (4, 2, 1.5)), xyz, frame.image, frame.calib) is None  # behind


def test_yolox_nano_on_real_kitti_with_tiles():
    model_path = MODELS / "yolox_nano" / "yolox_nano.onnx"
    if not model_path.is_file():
        pytest.skip(f"model not available: {model_path}")
    dataset = KittiObject(shared_path("kitti_object"))
    whole = open_model(str(model_path), tiles=0)
    tiled = open_model(str(model_path))
    assert whole.format == "yolox" and tiled.config.tiles == 4
    frame = dataset[0]
    pedestrian = next(r for r in frame.gt if r.cls == "Pedestrian")
    found = [d for d in whole(frame.image).detections if d.cls == "Pedestrian"]
    assert max(_iou_2d(d.box_xyxy, pedestrian.bbox_2d) for d in found) > 0.7
    # the far car of frame 1 is too small for the whole image at 416 px; tiles find it
    car = next(r for r in dataset[1].gt if r.cls == "Car")
    assert not [d for d in whole(dataset[1].image).detections if _iou_2d(d.box_xyxy, car.bbox_2d) > 0.5]
    assert [d for d in tiled(dataset[1].image).detections if d.cls == "Car" and _iou_2d(d.box_xyxy, car.bbox_2d) > 0.5]
    # below the score threshold, down to the weak one: evidence of where it saw something
    labels = tiled(dataset[1].image)
    assert labels.detections and all(d.score >= tiled.config.score_threshold for d in labels.detections)
    assert labels.weak_detections and all(tiled.config.weak_score_threshold <= d.score < tiled.config.score_threshold
                                          and d.mask is None for d in labels.weak_detections)
    strict = open_model(str(model_path), weak_score_threshold=tiled.config.score_threshold)(dataset[1].image)
    assert strict.weak_detections == [] and [(d.cls, d.score) for d in strict.detections] == \
        [(d.cls, d.score) for d in labels.detections]  # the weak ones change nothing of the others
    report = evaluate_fusion(dataset, tiled)
    cars = report["classes"]["Car"]
    assert cars["recall"] >= 0.5 and cars["precision"] >= 0.5        # measured 1.0 / 1.0 over 2 cars
    # the near pedestrian's box holds its arms (BEV IoU 0.60; 0.499 from the shrunk box alone)
    assert report["classes"]["Pedestrian"]["recall"] >= 0.5
    assert report["overall"]["precision"] >= 0.8                      # measured 1.0 (0.6 before)
    assert report["point_label_accuracy"]["inside_gt"] > 0.85          # measured 0.907 (0.789)
    assert report["point_label_accuracy"]["outside_gt"] > 0.98


def test_a_far_car_over_the_car_in_front_is_boxed_along_the_road_on_real_kitti_raw(yolox):
    """kitti_raw frame 7: YOLOX sees a car 19 m ahead over the roof of the car in front; its
    points are two beams across the rear window. The detection's width at that range (1.2 m)
    says it is seen from behind: its box runs along the ray, not across the lane."""
    frame = KittiRaw(shared_path("kitti_raw_2011_09_26"))[7]
    nonground, labels, boxes = detector_fusion(frame, yolox)
    far = [r for r in boxes if 17.0 < r.box.center[0] < 24.0 and abs(r.box.center[1]) < 2.5]
    assert far and all(r.extra["num_points"] < 40 for r in far)
    assert all(abs(np.sin(r.box.yaw)) < np.sin(np.deg2rad(15)) for r in far), [(r.box.center, r.box.yaw) for r in far]
    # a box the image's edge cuts says nothing of how wide its object looks
    widths = {int(np.median(nonground[i.members, 1]) > 0): i.across_view_m for i in labels.instances
              if np.median(nonground[i.members, 0]) < 8.0 and abs(np.median(nonground[i.members, 1])) > 2.0}
    assert widths and all(w is None for w in widths.values()), widths   # the cars beside the ego


def test_shipped_synthetic_model_runs_fusion_on_synthetic_frames():
    dataset = Synthetic(SyntheticConfig(frames=4, seed=7))
    model = open_model("synthetic")
    assert model.format == "semantic" and model.config.tiles == 0
    report = evaluate_fusion(dataset, model)
    assert report["overall"]["recall"] > 0.6          # measured 0.79
    assert report["overall"]["precision"] > 0.6       # measured 0.73
    # the class comes from the image: a cyclist's 1.8 x 0.6 m footprint alone could be a car's rear
    assert report["classes"]["Cyclist"]["recall"] >= 0.5 and report["classes"]["Truck"]["recall"] >= 0.5
    assert report["point_label_accuracy"]["inside_gt"] > 0.9    # measured 0.98
    assert report["point_label_accuracy"]["outside_gt"] > 0.97  # measured 0.995
    frame = dataset[0]
    prepared = prepare(xyz_array(frame.points, np.float64))
    projection = project(prepared.nonground_xyz, frame.calib, frame.image.shape[1], frame.image.shape[0])
    labels = label_points(prepared.nonground_xyz, model(frame.image), projection)
    truth = frame.extra["point_class"][~prepared.ground.ground] >= 10  # actor classes
    on_object = labels.label > 0
    assert (on_object & truth).sum() / max(truth[projection.visible].sum(), 1) > 0.8  # objectness recall


def test_a_matched_box_of_another_class_is_counted_as_a_class_error():
    """A van boxed right but called a car costs no geometric operation, yet it is a fix."""
    from latte_ros.evaluation import ClassSummary, report
    from latte_ros.evaluation_fusion import FusionTally, score_boxes
    from latte_ros.labels import LabelRecord

    van = LabelRecord(0, "Van", Box3D((12.0, 3.0, -0.6), (5.1, 1.9, 2.2), 0.0))
    car = LabelRecord(0, "Car", Box3D((20.0, -3.0, -0.9), (3.9, 1.6, 1.5), 0.0))
    boxes = [LabelRecord(0, "Car", van.box, source="tracker"), LabelRecord(0, "Car", car.box, source="tracker")]
    per_class: dict[str, ClassSummary] = {}
    score_boxes(0, [van, car], [], boxes, per_class, FusionTally())
    result = report("fusion", "test", 1, per_class)
    assert result["classes"]["Van"]["class_error_rate"] == 1.0 and result["classes"]["Van"]["ops_per_instance"] == 0
    assert result["classes"]["Car"]["class_error_rate"] == 0.0
    assert result["overall"]["class_error_rate"] == 0.5


def _forward_camera(T_cam_from_cloud_translation) -> Calibration:
    """A 1242 x 375 camera looking along the cloud's +x (x right, y down, z forward), the
    cloud's origin at ``T_cam_from_cloud_translation`` in camera coordinates."""
    P = np.array([[720.0, 0.0, 621.0, 0.0], [0.0, 720.0, 187.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    rotation = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    return Calibration(P, np.eye(3), np.column_stack([rotation, T_cam_from_cloud_translation]), (1242, 375))


@pytest.mark.parametrize("bearing_deg", [0.0, 30.0])
def test_how_wide_a_detection_looks_does_not_depend_on_where_the_clouds_origin_is(bearing_deg):
    # a car's rear 20 m from the camera; once in the camera's own frame, once in a base_link
    # 1.5 m behind and 1.8 m below it (the camera at x 1.5, z 1.8 there)
    bearing = np.deg2rad(bearing_deg)
    across = np.linspace(-0.8, 0.8, 17)
    rear_cam = np.column_stack([20 * np.cos(bearing) - across * np.sin(bearing),
                                20 * np.sin(bearing) + across * np.cos(bearing), np.zeros(17)])
    widths = []
    for origin_in_cloud in (np.zeros(3), np.array([-1.5, 0.0, -1.8])):
        cloud = rear_cam - origin_in_cloud  # points in a frame whose origin sits at -origin from the camera
        calib = _forward_camera(_forward_camera(np.zeros(3)).Tr_velo_to_cam[:, :3] @ origin_in_cloud)
        projection = project(cloud, calib, 1242, 375)
        assert projection.visible.all()
        u = projection.uv[:, 0]
        box = np.array([u.min() - 1.0, 150.0, u.max() + 1.0, 220.0])
        labels = label_points(cloud, ImageLabels(detections=[Detection(box, "Car", 0.9)]), projection)
        widths.append(labels.instances[0].across_view_m)
    assert widths[0] == pytest.approx(1.6, abs=0.1)
    assert widths[1] == pytest.approx(widths[0], rel=1e-6)
