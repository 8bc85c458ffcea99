"""Free space seen beyond a face stops its completion; hidden or unseen space does not."""

import numpy as np
import pytest

from latte_ros.boxfit import fit_box
from latte_ros.datasets.raycast import BoxPrimitive, CylinderPrimitive, ray_box, ray_cylinder, ray_height_plane
from latte_ros.geometry import Box3D, bev_iou
from latte_ros.occlusion import ScanView, Sight

SENSOR_Z = 0.0
GROUND_Z = -1.73


def _trees(radius_m=45.0, every_deg=20.0):
    """Trunks all round, as a street has: the non-ground points then show a scan that looks
    all round (a gap wider than ``SightConfig.fov_gap_deg`` would be taken for a crop)."""
    return [CylinderPrimitive(radius_m * np.cos(a), radius_m * np.sin(a), 0.3, GROUND_Z, GROUND_Z + 4.0)
            for a in np.deg2rad(np.arange(-180.0, 180.0, every_deg))]


def _scan(primitives, azimuth_deg=(-180.0, 180.0), step_deg=0.2):
    """A 64-beam scan (-24.8..+2 deg, like an HDL-64E) of the primitives, trees all round and
    a building across the street's end, on flat ground, LiDAR at the origin."""
    building = BoxPrimitive(np.array([50.0, 0.0, GROUND_Z + 6.0]), np.array([2.0, 40.0, 6.0]), 0.0)
    primitives = list(primitives) + _trees() + [building]
    azimuth = np.deg2rad(np.arange(*azimuth_deg, step_deg))
    elevation = np.deg2rad(np.linspace(-24.8, 2.0, 64))
    az, el = np.meshgrid(azimuth, elevation)
    dirs = np.column_stack([(np.cos(el) * np.cos(az)).ravel(), (np.cos(el) * np.sin(az)).ravel(), np.sin(el).ravel()])
    origin = np.array([0.0, 0.0, SENSOR_Z])
    hits = [ray_height_plane(origin, dirs, 0.0, GROUND_Z)]
    for primitive in primitives:
        hits.append(ray_box(origin, dirs, primitive) if isinstance(primitive, BoxPrimitive)
                    else ray_cylinder(origin, dirs, primitive))
    distance = np.min(hits, axis=0)
    keep = np.isfinite(distance) & (distance < 80.0)
    return origin + dirs[keep] * distance[keep, None]


def _van(center_xy=(20.0, -8.0), yaw=0.3):
    size = np.array([5.2, 2.0, 2.2])
    centre = np.array([*center_xy, GROUND_Z + size[2] / 2])
    return BoxPrimitive(centre, size / 2, yaw), Box3D(tuple(centre), tuple(size), yaw)


def _fit(points, truth: Box3D, cls: str, seeing: bool = True):
    """The box of the points in ``truth``, fitted with the scan's lines of sight or without."""
    nonground = points[points[:, 2] > GROUND_Z + 0.15]
    cluster = nonground[truth.contains(nonground, margin_m=0.1)]
    assert len(cluster) > 50
    return fit_box(cluster, GROUND_Z, cls=cls, view=ScanView(nonground) if seeing else None)[0]


def test_a_face_seen_to_end_is_not_completed_to_a_longer_class():
    """A van the image model calls a truck: its side face ends in free space, so the box
    keeps the van's length instead of a truck's 10 m."""
    primitive, truth = _van()
    points = _scan([primitive])
    blind = _fit(points, truth, "Truck", seeing=False)
    seeing = _fit(points, truth, "Truck")
    assert blind.size[0] > 9.0 and bev_iou(blind, truth) < 0.6
    assert seeing.size[0] == pytest.approx(5.2, abs=0.4)
    assert bev_iou(seeing, truth) > 0.7


def test_a_face_hidden_behind_something_nearer_is_still_completed():
    """A person stands where the face would go on: the rest of a truck may be behind them."""
    primitive, truth = _van()
    far_end = np.array(truth.center[:2]) + 2.6 * np.array([np.cos(0.3), np.sin(0.3)])
    # on the line of sight just past the face's end, halfway to the sensor
    toward = far_end / np.linalg.norm(far_end)
    across = np.array([-toward[1], toward[0]])
    for side in (1.0, -1.0):
        person_xy = 0.6 * far_end + side * 0.6 * across
        person = CylinderPrimitive(float(person_xy[0]), float(person_xy[1]), 0.3, GROUND_Z, GROUND_Z + 1.8)
        box = _fit(_scan([primitive, person]), truth, "Truck")
        if box.size[0] > 9.0:
            return
    pytest.fail("a person in front of the face's continuation did not keep its completion")


def test_the_same_object_split_in_two_clusters_is_completed_over_its_other_part():
    """The truck's rear half, clustered apart, lies on the continuation: not free space."""
    size = np.array([10.0, 2.5, 3.2])
    centre = np.array([20.0, -8.0, GROUND_Z + 1.6])
    yaw = 0.3
    truck = BoxPrimitive(centre, size / 2, yaw)
    points = _scan([truck])
    nonground = points[points[:, 2] > GROUND_Z + 0.15]
    front = Box3D(tuple(centre - np.array([2.5 * np.cos(yaw), 2.5 * np.sin(yaw), 0.0])), (5.0, 2.5, 3.2), yaw)
    cluster = nonground[front.contains(nonground, margin_m=0.1)]
    box, _ = fit_box(cluster, GROUND_Z, cls="Truck", view=ScanView(nonground))
    assert box.size[0] > 9.0


def test_completion_goes_on_where_the_scan_did_not_look():
    """A scan cropped to a camera's view has no points beyond its edge: that is not free space."""
    primitive, truth = _van(center_xy=(20.0, -6.0), yaw=0.3)
    azimuth_of_far_end = np.rad2deg(np.arctan2(-6.0 + 2.6 * np.sin(0.3), 20.0 + 2.6 * np.cos(0.3)))
    cropped = _scan([primitive], azimuth_deg=(azimuth_of_far_end - 30.0, azimuth_of_far_end + 0.5))
    box = _fit(cropped, truth, "Truck")
    assert box.size[0] > 9.0
    whole = _fit(_scan([primitive]), truth, "Truck")
    assert whole.size[0] < 6.0


def test_a_rear_seen_head_on_still_completes_its_hidden_length():
    """Straight ahead, only the rear shows: the length runs away from the sensor, never seen."""
    size = np.array([3.9, 1.6, 1.5])
    centre = np.array([25.0, 0.0, GROUND_Z + 0.75])
    car = BoxPrimitive(centre, size / 2, 0.0)
    truth = Box3D(tuple(centre), tuple(size), 0.0)
    box = _fit(_scan([car]), truth, "Car")
    assert box.size[0] == pytest.approx(3.9, abs=0.2)
    assert bev_iou(box, truth) > 0.8


def test_sight_along_a_line():
    wall = np.column_stack([np.full(50, 10.0), np.linspace(-1.0, 1.0, 50), np.zeros(50)])
    around = np.deg2rad(np.arange(0.0, 360.0, 0.5))
    far = np.column_stack([60.0 * np.cos(around), 60.0 * np.sin(around), np.full(len(around), 1.5)])
    view = ScanView(np.vstack([wall, far]))  # a far wall all round, 1.5 m above the sensor
    # a segment behind the wall is hidden, one in front of it seen through to the far wall
    assert view.sight((20.0, -1.0), (20.0, 1.0), -1.0, 1.0) is Sight.BLOCKED
    assert view.sight((5.0, 2.0), (5.0, 4.0), -1.0, 1.0) is Sight.FREE
    # too narrow to tell, or rays that crossed it above the object's heights
    assert view.sight((20.0, 0.0), (20.05, 0.0), -1.0, 1.0) is Sight.UNKNOWN
    assert view.sight((5.0, 2.0), (5.0, 4.0), -1.0, 0.0) is Sight.UNKNOWN
    # points lower than the object's bottom + min_height_m are ground clutter, not occluders
    assert view.sight((20.0, -1.0), (20.0, 1.0), -0.1, 1.0) is Sight.FREE
    # nothing beyond: no ray says the space is empty
    assert ScanView(wall).sight((5.0, 2.0), (5.0, 4.0), -1.0, 1.0) is Sight.UNKNOWN
    assert ScanView(np.zeros((0, 3))).sight((5.0, 0.0), (5.0, 2.0), -1.0, 1.0) is Sight.UNKNOWN


def test_a_sliver_seen_past_a_corner_is_completed_to_its_class():
    """Half a metre of a car's rear seen past a truck's corner: its sight lines may miss what
    hides the rest, and a car is not 0.5 m long, so the class's size wins over "seen to end"."""
    size = np.array([4.2, 1.8, 1.4])
    centre = np.array([28.0, -5.4, GROUND_Z + 0.7])
    car = BoxPrimitive(centre, size / 2, 0.0)
    points = _scan([car])
    nonground = points[points[:, 2] > GROUND_Z + 0.15]
    rear = Box3D((25.9, -5.9, centre[2]), (0.4, 0.6, 1.4), 0.0)  # the rear face's right end
    sliver = nonground[rear.contains(nonground, margin_m=0.05)]
    assert 5 < len(sliver) and np.ptp(sliver[:, 1]) < 0.7
    box, _ = fit_box(sliver, GROUND_Z, cls="Car", view=ScanView(nonground))
    assert sorted(box.size[:2]) == pytest.approx([1.6, 3.9], abs=0.2)


def test_a_roof_above_the_top_beam_takes_the_class_height():
    """A 3.4 m truck 20 m away rises above the highest beam (+2 deg: 0.7 m over the sensor),
    so its height was not seen and is the class's (3.3 m), not the 0.9 share kept for a roof
    hidden behind something; a car's roof, under the sensor, is seen and keeps its own."""
    size = np.array([10.0, 2.5, 3.4])
    centre = np.array([20.0, -8.0, GROUND_Z + size[2] / 2])
    truck = BoxPrimitive(centre, size / 2, 0.3)
    car_size = np.array([3.9, 1.6, 1.45])
    car_centre = np.array([12.0, 5.0, GROUND_Z + car_size[2] / 2])
    car = BoxPrimitive(car_centre, car_size / 2, 0.0)
    points = _scan([truck, car])
    nonground = points[points[:, 2] > GROUND_Z + 0.15]
    view = ScanView(nonground)
    on_truck = nonground[Box3D(tuple(centre), tuple(size), 0.3).contains(nonground, margin_m=0.1)]
    on_car = nonground[Box3D(tuple(car_centre), tuple(car_size), 0.0).contains(nonground, margin_m=0.1)]
    assert view.top_cut(on_truck) and not view.top_cut(on_car)
    assert fit_box(on_truck, GROUND_Z, cls="Truck", view=view)[0].size[2] == pytest.approx(3.3, abs=0.01)
    assert fit_box(on_truck, GROUND_Z, cls="Truck")[0].size[2] == pytest.approx(0.9 * 3.3, abs=0.01)
    assert fit_box(on_car, GROUND_Z, cls="Car", view=view)[0].size[2] == pytest.approx(1.45, abs=0.1)


def test_sight_lines_grazing_a_side_tell_nothing():
    """A 5.3 m vehicle just ahead in the next lane shows its side at about 4 deg to the rays.
    Rays that flat meet the side's line anywhere a heading error of a degree puts it, so the
    free space past its end is not trusted: classed Truck, it is completed as without sight
    lines (a truck's side seen so flat often ends where the beams stop catching it)."""
    size = np.array([5.3, 2.1, 2.2])
    centre = np.array([14.0, -1.8, GROUND_Z + size[2] / 2])
    vehicle = BoxPrimitive(centre, size / 2, 0.0)
    truth = Box3D(tuple(centre), tuple(size), 0.0)
    points = _scan([vehicle])
    assert _fit(points, truth, "Truck").size[0] == pytest.approx(_fit(points, truth, "Truck", seeing=False).size[0])
    assert _fit(points, truth, "Truck").size[0] > 9.0


def test_a_cloud_in_base_link_gives_the_same_boxes_with_the_sensors_position():
    """The van-called-truck scene and the tall truck published in a ``base_link`` frame, the
    LiDAR 1.2 m ahead of its origin and 1.9 m above: told where the sensor is, the sight lines
    and the boxes are those of the sensor's own frame, moved. Switched off (a cloud merged from
    several LiDARs), no question has an answer."""
    from latte_ros.occlusion import SightConfig

    offset = np.array([1.2, 0.0, 1.9])
    van, van_truth = _van()
    size = np.array([10.0, 2.5, 3.4])
    centre = np.array([20.0, 8.0, GROUND_Z + size[2] / 2])
    truck, truck_truth = BoxPrimitive(centre, size / 2, -0.3), Box3D(tuple(centre), tuple(size), -0.3)
    points = _scan([van, truck])
    nonground = points[points[:, 2] > GROUND_Z + 0.15]
    moved = nonground + offset
    told = ScanView(moved, SightConfig(sensor_xyz=tuple(offset)))
    for truth, cls in ((van_truth, "Truck"), (truck_truth, "Truck")):
        cluster = nonground[truth.contains(nonground, margin_m=0.1)]
        own, _ = fit_box(cluster, GROUND_Z, cls=cls, view=ScanView(nonground))
        based, _ = fit_box(cluster + offset, GROUND_Z + offset[2], cls=cls, view=told)
        np.testing.assert_allclose(np.subtract(based.center, own.center), offset, atol=1e-6)
        assert based.size == pytest.approx(own.size) and based.yaw == pytest.approx(own.yaw)
    on_truck = moved[Box3D(tuple(centre + offset), tuple(size), -0.3).contains(moved, margin_m=0.1)]
    assert told.top_cut(on_truck)
    off = ScanView(moved, SightConfig(sensor_xyz=tuple(offset), enabled=False))
    assert not off.top_cut(on_truck)
    assert off.sight((20.0, 2.0), (20.0, 4.0), -1.0, 1.0) is Sight.UNKNOWN


def _box_on_ground(center_xy, size, yaw=0.0):
    size = np.array(size, dtype=float)
    centre = np.array([*center_xy, GROUND_Z + size[2] / 2])
    return BoxPrimitive(centre, size / 2, yaw), Box3D(tuple(centre), tuple(size), yaw)


def test_a_rear_and_a_glimpse_of_its_side_take_the_length_the_scan_did_not_see_end():
    """A car's rear (1.9 m) and 1.7 m of its side past a post: both look like a width, and the
    size alone makes the side the width, the car 90 deg off. The scan saw free space where
    the rear face would go on as a side, and not past the side's hidden end: the length runs
    along the side."""
    car_primitive, truth = _box_on_ground((20.0, -8.0), (4.25, 1.88, 1.25))
    post, _ = _box_on_ground((11.0, -3.5), (0.4, 0.7, 2.5))  # hides the side's front part
    points = _scan([car_primitive, post])
    blind, seeing = _fit(points, truth, "Car", seeing=False), _fit(points, truth, "Car")
    assert bev_iou(blind, truth) < 0.4                     # the size alone: 90 deg off
    assert abs(np.sin(seeing.yaw)) < 0.05 and bev_iou(seeing, truth) > 0.8


def test_a_face_seen_to_end_far_from_the_sensor_and_hidden_near_it_grows_near_it():
    """A car's rear whose near part a truck beside it hides: its far end is seen to end in
    free space, so what is missing of its width lies on the near side, behind the truck."""
    car_primitive, truth = _box_on_ground((22.0, -5.0), (4.25, 1.88, 1.25))
    truck, _ = _box_on_ground((18.0, -1.8), (9.7, 2.47, 3.0))
    points = _scan([car_primitive, truck])
    nonground = points[points[:, 2] > GROUND_Z + 0.15]
    seen = nonground[truth.contains(nonground, margin_m=0.1)]
    box = _fit(points, truth, "Car")
    far_side, near_side = truth.center[1] - 0.94, truth.center[1] + 0.94
    assert seen[:, 1].min() == pytest.approx(far_side, abs=0.1) and seen[:, 1].max() < near_side - 0.4
    lowest_y = box.center[1] - 0.5 * box.size[1]   # yaw 0: the far side
    assert lowest_y == pytest.approx(seen[:, 1].min(), abs=0.05)   # not grown past where it was seen to end
    assert bev_iou(box, truth) > 0.75
    assert bev_iou(_fit(points, truth, "Car", seeing=False), truth) < 0.65  # grown into the free side


def test_a_pole_in_front_of_the_continuation_farther_on_does_not_make_the_face_go_on():
    """The van's side is seen to end in free space just past its front; a pole 3 m farther
    along, in front of where a truck's side would go on, does not hide that end."""
    primitive, truth = _van()
    u, v = 5.5, 1.0  # along the continuation, 2.9 m past the front, on the near face
    c, s = np.cos(0.3), np.sin(0.3)
    on_line = np.array(truth.center[:2]) + np.array([u * c - v * s, u * s + v * c])
    pole_xy = 0.7 * on_line  # between the sensor and the continuation
    pole = CylinderPrimitive(float(pole_xy[0]), float(pole_xy[1]), 0.15, GROUND_Z, GROUND_Z + 3.0)
    box = _fit(_scan([primitive, pole]), truth, "Truck")
    assert box.size[0] == pytest.approx(5.2, abs=0.4) and bev_iou(box, truth) > 0.7


@pytest.mark.parametrize("center_xy", [(20.0, -6.0), (25.0, 6.0), (15.0, -4.0)])
def test_a_narrow_car_seen_whole_keeps_its_width(center_xy):
    """A 1.42 m wide car is 0.18 m short of the typical width: however little is missing, the
    free space seen right past its faces' ends keeps the width it showed (an annotator fixes
    any width over 10 % off)."""
    primitive, truth = _box_on_ground(center_xy, (3.8, 1.42, 1.5), 0.05)
    points = _scan([primitive])
    assert _fit(points, truth, "Car", seeing=False).size[1] == pytest.approx(1.6, abs=0.01)
    seeing = _fit(points, truth, "Car")
    assert abs(seeing.size[1] - 1.42) < 0.1 * 1.42 and bev_iou(seeing, truth) > 0.9


def test_the_rays_nearest_a_faces_end_tell_whether_it_ends_there():
    """Something in front of the far part of the stretch past a face's end does not hide the
    end; something in front of its near part does."""
    far = np.deg2rad(np.arange(0.0, 360.0, 0.1))
    wall = np.column_stack([60.0 * np.cos(far), 60.0 * np.sin(far), np.full(len(far), 0.0)])
    # a post 5 m out, in front of the stretch from y = 1.6 to 2.0 at x = 10
    post = np.column_stack([np.full(20, 5.0), np.linspace(0.8, 1.0, 20), np.zeros(20)])
    view = ScanView(np.vstack([wall, post]))
    assert view.sight((10.0, 0.0), (10.0, 2.0), -1.0, 1.0) is Sight.FREE      # the post hides its far part
    assert view.sight((10.0, 1.9), (10.0, 0.4), -1.0, 1.0) is Sight.BLOCKED   # ... and here its near part


def _open_road_scan(primitives, step_deg=0.2):
    """The primitives on an empty flat road: past them the rays meet only the ground."""
    azimuth = np.deg2rad(np.arange(-180.0, 180.0, step_deg))
    elevation = np.deg2rad(np.linspace(-24.8, 2.0, 64))
    az, el = np.meshgrid(azimuth, elevation)
    dirs = np.column_stack([(np.cos(el) * np.cos(az)).ravel(), (np.cos(el) * np.sin(az)).ravel(), np.sin(el).ravel()])
    origin = np.array([0.0, 0.0, SENSOR_Z])
    distance = np.min([ray_height_plane(origin, dirs, 0.0, GROUND_Z)] + [ray_box(origin, dirs, p) for p in primitives],
                      axis=0)
    keep = np.isfinite(distance) & (distance < 80.0)
    return origin + dirs[keep] * distance[keep, None]


def test_the_road_behind_an_object_shows_where_it_ends():
    """On an empty road nothing but the ground lies past a car's faces: a ray that hit the
    road behind it passed its end, so the narrow car keeps the width it showed."""
    primitive, truth = _box_on_ground((20.0, -6.0), (3.8, 1.42, 1.5), 0.05)
    points = _open_road_scan([primitive])
    on_ground = points[:, 2] < GROUND_Z + 0.01
    ground, nonground = points[on_ground], points[~on_ground]
    cluster = nonground[truth.contains(nonground, margin_m=0.1)]
    objects_only = fit_box(cluster, GROUND_Z, cls="Car", view=ScanView(nonground))[0]
    assert objects_only.size[1] == pytest.approx(1.6, abs=0.01)  # no ray beyond: no telling
    seeing = fit_box(cluster, GROUND_Z, cls="Car", view=ScanView(nonground, ground_xyz=ground))[0]
    assert abs(seeing.size[1] - 1.42) < 0.1 * 1.42 and bev_iou(seeing, truth) > 0.9


def test_the_road_in_front_of_a_line_hides_nothing():
    """A return off the road nearer than a line is not something standing in front of it."""
    road = _open_road_scan([])
    segment = ((12.0, 2.0), (12.0, 4.0))
    as_objects = ScanView(road)
    assert as_objects.hidden_in_front(*segment, GROUND_Z - 0.5, GROUND_Z + 1.5)
    as_ground = ScanView(np.zeros((0, 3)), ground_xyz=road)
    assert not as_ground.hidden_in_front(*segment, GROUND_Z - 0.5, GROUND_Z + 1.5)
    assert as_ground.sight(*segment, GROUND_Z - 0.5, GROUND_Z + 1.5) is Sight.FREE
