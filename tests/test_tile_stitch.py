"""Objects the detector's tiles cut into pieces: joined into one detection (boxes laid out as
YOLOX's four 375 px tiles over KITTI's 1242 px frames: 0-375, 289-664, 578-953, 867-1242),
and the real YOLOX-nano on the real kitti_raw drive, where the car ahead spans two tiles."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import detector_fusion, shared_path
from latte_ros.datasets.kitti import KittiRaw
from latte_ros.segmentation import RawDetections, stitch_tiles, tile_windows

WIDTH, HEIGHT = 1242, 375
WINDOWS = tile_windows(WIDTH, HEIGHT, 4)
CAR, PERSON = 2, 0


def _stitch(pieces: list[tuple[int, list[float], int]], masks: bool = False) -> RawDetections:
    """``pieces``: (tile index, box, class id); each tile's detections in full-image pixels."""
    parts = []
    for tile in range(len(WINDOWS)):
        mine = [(box, cls) for t, box, cls in pieces if t == tile]
        boxes = np.array([b for b, _ in mine], np.float32).reshape(-1, 4)
        tile_masks = None
        if masks:
            tile_masks = []
            for box in boxes:
                mask = np.zeros((HEIGHT, WIDTH), bool)
                mask[int(box[1]):int(box[3]), int(box[0]):int(box[2])] = True
                tile_masks.append(mask)
        parts.append(RawDetections(boxes, np.linspace(0.9, 0.5, len(mine)).astype(np.float32),
                                   np.array([c for _, c in mine], int), tile_masks))
    return stitch_tiles(parts, WINDOWS, WIDTH)


def test_tiles_match_kittis_layout():
    assert [(x, x + w) for x, _, w, _ in WINDOWS] == [(0, 375), (289, 664), (578, 953), (867, 1242)]


def test_a_car_wider_than_the_tiles_overlap_is_one_detection():
    # the car 9 m ahead on kitti_raw frame 8: tile 1 saw it up to its edge, tile 2 from its edge
    joined = _stitch([(1, [549, 187, 663, 339], CAR), (2, [578, 190, 712, 356], CAR)])
    assert joined.boxes.tolist() == [[549, 187, 712, 356]]
    assert joined.scores.tolist() == pytest.approx([0.9])


def test_a_car_one_tile_saw_whole_absorbs_the_part_the_next_tile_saw():
    joined = _stitch([(2, [839, 149, 927, 183], CAR), (3, [854, 148, 928, 184], CAR)])
    assert joined.boxes.tolist() == [[839, 148, 928, 184]]


def test_masks_of_the_pieces_are_joined():
    joined = _stitch([(1, [549, 187, 663, 339], CAR), (2, [578, 190, 712, 356], CAR)], masks=True)
    assert len(joined.masks) == 1
    columns = np.flatnonzero(joined.masks[0].any(axis=0))
    assert (columns.min(), columns.max()) == (549, 711)


@pytest.mark.parametrize("pieces, why", [
    ([(1, [635, 173, 663, 200], CAR), (2, [577, 181, 598, 202], CAR)],
     "two far cars in the overlap: neither piece covers all of it"),
    ([(1, [560, 190, 663, 340], CAR), (2, [578, 200, 640, 290], CAR)],
     "a nearer car cut at the edge and the farther car it half hides: other rows"),
    ([(1, [560, 190, 663, 340], CAR), (2, [578, 190, 712, 340], PERSON)], "a person beside a car"),
    ([(0, [62, 182, 375, 371], CAR), (2, [579, 188, 700, 341], CAR)], "tiles that do not overlap"),
    ([(0, [0, 180, 200, 370], CAR), (1, [290, 180, 420, 370], CAR)], "pieces that do not overlap"),
    ([(1, [500, 190, 600, 340], CAR), (2, [640, 190, 700, 340], CAR)], "neither piece is cut"),
])
def test_separate_objects_are_not_joined(pieces, why):
    assert len(_stitch(pieces).boxes) == 2, why


def test_an_object_at_the_images_own_edge_is_not_cut():
    # both end at x = 0 / x = 1242: an image edge, which no other tile sees past
    joined = _stitch([(0, [0, 180, 120, 370], CAR), (3, [1150, 180, 1242, 370], CAR)])
    assert len(joined.boxes) == 2


def test_the_car_ahead_on_real_kitti_raw_is_one_detection_and_one_box(yolox):
    drive = KittiRaw(shared_path("kitti_raw_2011_09_26"))
    for index in (1, 7, 10):  # where the two halves of it had become two cars
        frame = drive[index]
        ahead = [d for d in yolox(frame.image).detections if d.box_xyxy[0] < 600 < 690 < d.box_xyxy[2]]
        assert len(ahead) == 1 and ahead[0].cls == "Car", (index, [d.box_xyxy for d in ahead])
        _, _, boxes = detector_fusion(frame, yolox)
        # the car 9-10 m ahead in the ego's lane
        on_it = [r for r in boxes if 7.0 < r.box.center[0] < 11.0 and -2.2 < r.box.center[1] < 1.5]
        assert len(on_it) == 1 and on_it[0].cls == "Car", (index, [(r.cls, r.box.center) for r in on_it])
