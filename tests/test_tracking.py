"""Kalman box tracker: filter maths, association, time handling, ego motion, the real KITTI
trajectories and the synthetic full loop."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import shared_path
from latte_ros.boxfit import fit_box_to_prior
from latte_ros.datasets.kitti import KittiTracking
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.evaluation_tracking import evaluate_full_loop, evaluate_tracking
from latte_ros.geometry import Box3D, yaw_difference_mod_pi
from latte_ros.labels import LabelRecord
from latte_ros.tracking import (DEFAULT_NOISE, BoxTracker, TrackerConfig, path_velocity, process_noise,
                                transition_matrix)
from latte_ros.tracking_noise import fit_p0, trajectories

NS = 1_000_000_000


def car(x, y, yaw=0.0, source="gt", track_id=-1, cls="Car", size=(4.0, 1.8, 1.5)):
    return LabelRecord(frame=-1, cls=cls, box=Box3D((x, y, -0.9), size, yaw), source=source, track_id=track_id)


def test_transition_and_process_noise_by_hand():
    dt = 0.13
    f = transition_matrix(dt)
    state = np.array([1.0, 2.0, 3.0, -1.0, 0.5, 0.2])
    expected = [1 + 3 * dt + 0.5 * 0.5 * dt ** 2, 2 - dt + 0.5 * 0.2 * dt ** 2, 3 + 0.5 * dt, -1 + 0.2 * dt, 0.5, 0.2]
    np.testing.assert_allclose(f @ state, expected)
    q = process_noise(dt, jerk_std=2.0)
    g = np.array([dt ** 2 / 2, dt, 1.0]) * (2.0 * dt)  # acceleration steps by jerk * dt
    np.testing.assert_allclose(q[np.ix_([0, 2, 4], [0, 2, 4])], np.outer(g, g))
    np.testing.assert_allclose(q[np.ix_([0, 2, 4], [1, 3, 5])], 0.0)


def test_one_predict_update_matches_the_kalman_equations():
    config = TrackerConfig()
    tracker = BoxTracker(config)
    tracker.step(0, [car(10.0, 2.0)])
    track = tracker.tracks[0]
    x0, p0 = track.kf.x.copy(), track.kf.P.copy()
    dt = 0.1
    tracker.step(int(dt * NS), [car(10.5, 2.1)])
    f, q = transition_matrix(dt), process_noise(dt, DEFAULT_NOISE["Car"].jerk_std)
    h = np.hstack([np.eye(2), np.zeros((2, 4))])
    r = np.eye(2) * config.measurement_std_m["gt"] ** 2
    x, p = f @ x0, f @ p0 @ f.T + q
    k = p @ h.T @ np.linalg.inv(h @ p @ h.T + r)
    x = x + k @ (np.array([[10.5], [2.1]]) - h @ x)
    np.testing.assert_allclose(track.kf.x, x, atol=1e-12)
    np.testing.assert_allclose(track.kf.P, (np.eye(6) - k @ h) @ p, atol=1e-9)


def test_constant_acceleration_with_irregular_stamps_is_predicted():
    tracker = BoxTracker()
    rng = np.random.default_rng(1)
    t = 0.0
    for _ in range(40):
        t += rng.uniform(0.05, 0.15)  # a real sensor's jittery period
        tracker.step(int(t * NS), [car(5 + 8 * t + 0.5 * t * t, 1.0 + 0.3 * t)])
    ahead = t + 0.1
    predicted = tracker.predict(int(ahead * NS))[0].box
    assert predicted.center[0] == pytest.approx(5 + 8 * ahead + 0.5 * ahead ** 2, abs=0.02)
    assert predicted.center[1] == pytest.approx(1.0 + 0.3 * ahead, abs=0.02)
    assert tracker.tracks[0].velocity_xy[0] == pytest.approx(8 + t, abs=0.1)


def test_association_gates_births_coasting_and_deletion():
    tracker = BoxTracker(TrackerConfig(max_coast_s=0.35))
    step = tracker.step(0, [car(10, 0), car(10, 8), car(-20, 3, cls="Pedestrian", size=(0.8, 0.6, 1.7))])
    first_ids = step.assigned
    assert len(set(first_ids)) == 3
    # swapped order, small moves: the same ids; a far measurement is a birth
    step = tracker.step(NS // 10, [car(10.3, 8), car(10.3, 0), car(40, 40)])
    assert step.assigned[:2] == [first_ids[1], first_ids[0]]
    assert step.assigned[2] not in first_ids
    # the pedestrian is missed: it coasts (reported as predicted), then is dropped
    coasting = [b for b in step.boxes if b.track_id == first_ids[2]]
    assert coasting and coasting[0].extra["predicted"]
    for k in range(2, 6):
        step = tracker.step(k * NS // 10, [car(10 + 0.3 * k, 0)])
    assert first_ids[2] not in {b.track_id for b in step.boxes}
    assert first_ids[0] in {b.track_id for b in step.boxes}


def test_a_track_only_the_lidar_proposed_says_so_until_an_image_model_measures_it():
    tracker = BoxTracker(TrackerConfig(min_hits=1))
    lidar = replace(car(10, 0), extra={"num_points": 200, "lidar_only": True})
    step = tracker.step(0, [lidar, car(10, 8)])
    alone, seen = step.assigned
    flags = {b.track_id: b.extra.get("lidar_only", False) for b in step.boxes}
    assert flags == {alone: True, seen: False}
    step = tracker.step(NS // 10, [replace(lidar, box=car(10.3, 0).box)])
    assert next(b for b in step.boxes if b.track_id == alone).extra["lidar_only"]
    step = tracker.step(2 * NS // 10, [car(10.6, 0)])  # the image model's proposal of it
    assert "lidar_only" not in next(b for b in step.boxes if b.track_id == alone).extra


def _person_candidate(x, y):
    """A person-sized cluster the LiDAR alone proposed: only its motion tells it from a pole."""
    return replace(car(x, y, cls="Pedestrian", source="proposal", size=(0.6, 0.6, 1.7)),
                   extra={"num_points": 150, "lidar_only": True, "moving_only": True})


@pytest.mark.parametrize("poses", [True, False])
def test_a_person_sized_cluster_is_reported_once_it_moves_in_a_world_frame(poses):
    tracker = BoxTracker(TrackerConfig(min_hits=1))
    world = np.eye(4) if poses else None
    reported = {}
    for k in range(15):  # 1.4 s: a walker at 1.2 m/s beside a pole
        step = tracker.step(k * NS // 10, [_person_candidate(5.0 + 0.12 * k, 3.0), _person_candidate(8.0, -3.0)],
                            world)
        walker, pole = step.assigned
        reported[k] = {b.track_id for b in step.boxes}
        assert pole not in reported[k]
    if not poses:  # in the moving sensor frame a pole moves as the ego does: nothing is reported
        assert all(not ids for ids in reported.values())
        return
    first = min(k for k, ids in reported.items() if walker in ids)
    assert 5 <= first <= 7  # its path spans moving_only_min_span_s (0.5 s) at frame 5
    assert all(walker in reported[k] for k in range(first, 15))
    box = next(b for b in step.boxes if b.track_id == walker)
    assert box.extra["lidar_only"] and box.cls == "Pedestrian"
    # standing still again (at a crossing), it stays reported
    for k in range(15, 25):
        step = tracker.step(k * NS // 10, [_person_candidate(6.8, 3.0)], world)
        assert walker in {b.track_id for b in step.boxes}


def _truck_candidate(x: float, y: float, yaw: float = 0.0) -> LabelRecord:
    return replace(car(x, y, yaw, source="proposal", cls="Truck", size=(10.0, 2.6, 3.3)),
                   extra={"lidar_only": True, "moving_only": True, "num_points": 400})


def test_a_truck_sized_cluster_is_reported_once_it_drives_along_its_length():
    """The LiDAR's truck candidates (or a building's corner, boxed anew each frame as nearer
    things hide more or less of it): reported once the path runs along the box's length at
    3 m/s or more, in a world frame."""
    tracker = BoxTracker(TrackerConfig(min_hits=2))
    world = np.eye(4)
    reported: dict[int, set[int]] = {}
    for k in range(15):
        # 10 m/s along its length; a corner seeming to move 4 m/s across its length; 2.5 m/s along
        step = tracker.step(k * NS // 10, [_truck_candidate(30.0 + 1.0 * k, -4.0),
                                           _truck_candidate(-20.0, 12.0 + 0.4 * k),
                                           _truck_candidate(15.0 + 0.25 * k, 4.0)], world)
        driving, corner, slow = step.assigned
        reported[k] = {b.track_id for b in step.boxes}
    first = min(k for k, ids in reported.items() if driving in ids)
    assert 8 <= first <= 10  # its path spans moving_only_vehicle_min_span_s (0.8 s) at frame 8
    assert all(driving in reported[k] for k in range(first, 15))
    assert not any(corner in ids or slow in ids for ids in reported.values())
    box = next(b for b in step.boxes if b.track_id == driving)
    assert box.cls == "Truck" and box.extra["speed_mps"] == pytest.approx(10.0, abs=0.5)


def test_a_truck_candidate_over_a_car_track_neither_confirms_it_nor_starts_a_track():
    """A building's corner the LiDAR proposes as a truck candidate, over a parked car's
    track: a part of that vehicle it may not measure (only motion confirms it), so dropped;
    it kept a false car track alive in the synthetic turn scene."""
    tracker = BoxTracker(TrackerConfig(min_hits=2))
    for k in range(3):
        tracker.step(k * NS // 10, [car(-20.0, 10.5, source="proposal")], np.eye(4))
    step = tracker.step(3 * NS // 10, [_truck_candidate(-20.0, 11.0)], np.eye(4))
    assert step.assigned == [-1] and [(t.cls, t.confirmations) for t in tracker.tracks] == [("Car", 3)]


def test_a_person_sized_cluster_faster_than_its_class_is_not_reported():
    """A person-sized fragment of a passing car moves at the car's speed: no pedestrian."""
    tracker = BoxTracker(TrackerConfig(min_hits=1))
    cyclist = replace(_person_candidate(0.0, -6.0), cls="Cyclist", box=Box3D((0.0, -6.0, -0.9), (1.8, 0.6, 1.7), 0.0))
    for k in range(15):
        step = tracker.step(k * NS // 10, [_person_candidate(5.0 + 0.8 * k, 3.0),  # 8 m/s
                                           replace(cyclist, box=replace(cyclist.box, center=(0.6 * k, -6.0, -0.9)))],
                            np.eye(4))
    fragment, rider = step.assigned
    assert {b.track_id for b in step.boxes} == {rider}  # a cyclist at 6 m/s is one


def _pedestrian(x, y):
    return car(x, y, cls="Pedestrian", source="proposal", size=(0.6, 0.6, 1.7))


def test_a_person_sized_cluster_measures_only_its_own_track_or_a_person_seen_moving():
    world = np.eye(4)
    # a pole the image model once took for a pedestrian: its points do not keep that track
    # alive, and the pole's own track, awaiting motion, does not take the detection either
    tracker = BoxTracker(TrackerConfig(min_hits=1))
    pole, detection = tracker.step(0, [_person_candidate(8.0, -3.0), _pedestrian(8.0, -3.0)], world).assigned
    assert pole != detection
    step = tracker.step(NS // 10, [_person_candidate(8.0, -3.0)], world)
    assert step.assigned == [pole] and detection not in {b.track_id for b in step.boxes if not b.extra["predicted"]}
    assert BoxTracker(TrackerConfig(independent_frames=True)).step(0, [_person_candidate(5, 3)]).boxes == []
    # a pedestrian the image model saw walk leaves its view: the LiDAR's candidates carry it on
    tracker = BoxTracker(TrackerConfig(min_hits=1))
    walker = tracker.step(0, [_pedestrian(5.0, 3.0)], world).assigned[0]
    for k in range(1, 10):
        tracker.step(k * NS // 10, [_pedestrian(5.0 + 0.12 * k, 3.0)], world)
    for k in range(10, 14):
        step = tracker.step(k * NS // 10, [_person_candidate(5.0 + 0.12 * k, 3.0)], world)
        assert step.assigned == [walker] and walker in {b.track_id for b in step.boxes}


def test_a_person_correction_overrides_and_names_its_track():
    tracker = BoxTracker()
    ids = tracker.step(0, [car(10, 0), car(10, 5)]).assigned
    # the proposal drifted onto the neighbour; the person drags track ids[0] to where it is
    step = tracker.step(NS // 10, [car(10.2, 5.0, source="proposal"),
                                   car(12.0, 0.5, source="correction", track_id=ids[0], size=(4.4, 1.9, 1.6))])
    assert step.assigned == [ids[1], ids[0]]
    track = next(t for t in tracker.tracks if t.track_id == ids[0])
    assert track.kf.x[0, 0] == pytest.approx(12.0, abs=0.05)  # high certainty: it lands there
    assert tuple(track.size_lwh) == (4.4, 1.9, 1.6)
    duplicate = tracker.step(2 * NS // 10, [car(12, 0.5, source="correction", track_id=ids[0]),
                                            car(30, 0.5, source="correction", track_id=ids[0])])
    assert any("two corrections" in w for w in duplicate.warnings)
    assert len(set(duplicate.assigned)) == 2


def test_class_vote_and_rigid_size_running_estimate():
    tracker = BoxTracker()
    tracker.step(0, [car(10, 0, cls="Van", size=(5.0, 2.0, 2.0), source="proposal")])
    for k, length in enumerate((4.0, 4.2, 3.8, 4.0), start=1):
        tracker.step(k * NS // 10, [car(10, 0, size=(length, 1.8, 1.5), source="proposal")])
    track = tracker.tracks[0]
    assert track.cls == "Car"  # 4 votes to 1
    assert track.size_lwh[0] == pytest.approx(np.mean([5.0, 4.0, 4.2, 3.8, 4.0]), abs=1e-9)


def test_a_vehicle_refit_moves_its_track_but_does_not_resize_it():
    """A re-fit is the track's prediction re-placed on its points and grown to hold what the
    region took in (a ring of ground, a neighbour): 2.6-3.6 m wide for a 1.6 m car. The track
    follows its position and keeps the size its proposals gave; a person's re-fit still
    gives the person's size."""
    tracker = BoxTracker()
    for k in range(4):
        tracker.step(k * NS // 10, [car(10 + 0.5 * k, 0, size=(3.9, 1.6, 1.5), source="proposal")])
    for k, width in zip(range(4, 7), (2.6, 3.6, 2.8)):
        step = tracker.step(k * NS // 10, [car(10 + 0.5 * k, 0.3, size=(4.4, width, 1.5), source="refit")])
        box = step.boxes[0].box
        assert box.size[:2] == pytest.approx((3.9, 1.6), abs=1e-9)
        assert box.center[:2] == pytest.approx((10 + 0.5 * k, 0.3), abs=1e-9)  # where the re-fit put it
    person = BoxTracker()
    for k, source in enumerate(("proposal", "proposal", "refit")):
        step = person.step(k * NS // 10, [car(5, 2, cls="Pedestrian", size=(0.8, 0.6 + 0.1 * k, 1.7),
                                              source=source)])
    assert step.boxes[0].box.size[1] == pytest.approx(0.8)


def test_a_short_car_whose_length_was_seen_keeps_it_when_a_view_only_guesses_it():
    """A 3.2 m car 12 m ahead and 5 m to the right, driving away: first seen side-on (the whole
    length), then from behind, where its box is completed to the typical 3.9 m (its proposal
    says so: ``visible_lw``, the extent its points showed). The guess no longer counts once the
    length was seen: the track stays 3.2 m long, and its box is the measurement's cut back to
    that about the corner the sensor saw, so its centre is the car's, not a 3.9 m car's."""
    tracker = BoxTracker()
    true_length = 3.2
    for k in range(10):
        rear_x = 10.4 + 0.2 * k  # the car's rear, nearest the sensor
        seen_side = k < 5
        length = true_length if seen_side else 3.9  # completed away from the sensor
        visible = (true_length, 1.6) if seen_side else (1.6, 1.6)
        record = car(rear_x + 0.5 * length, -5.0, size=(length, 1.6, 1.5), source="proposal")
        record.extra.update(num_points=500, visible_lw=list(visible))
        box = tracker.step(k * NS // 10, [record]).boxes[0].box
    assert box.size[0] == pytest.approx(true_length, abs=0.01)
    assert box.center[0] == pytest.approx(rear_x + 0.5 * true_length, abs=0.02)
    # a proposal that does not tell what it saw counts as before: the mean moves toward 3.9 m
    plain = BoxTracker()
    for k in range(10):
        length = true_length if k < 5 else 3.9
        step = plain.step(k * NS // 10, [car(10.4 + 0.2 * k + 0.5 * length, -5.0, size=(length, 1.6, 1.5),
                                              source="proposal")])
    assert step.boxes[0].box.size[0] > true_length + 0.3


def test_a_resized_box_keeps_the_corner_the_lidar_saw_where_the_lidar_is_not_the_origin():
    """As above, but the cloud's frame is a base_link whose origin is behind the car, and the
    LiDAR sits at (25, -5) in it, ahead of the car: it sees the car's front, and the
    completed 3.9 m views grow backwards from it."""
    true_length, front_x = 3.2, 14.0
    tracker = BoxTracker(sensor_xyz=(25.0, -5.0, 1.9))
    for k in range(10):
        length = true_length if k < 5 else 3.9
        record = car(front_x - 0.5 * length, -5.0, size=(length, 1.6, 1.5), source="proposal")
        record.extra.update(num_points=500, visible_lw=[true_length, 1.6] if k < 5 else [1.6, 1.6])
        box = tracker.step(k * NS // 10, [record]).boxes[0].box
    assert box.size[0] == pytest.approx(true_length, abs=0.01)
    assert box.center[0] + 0.5 * box.size[0] == pytest.approx(front_x, abs=0.02)  # the front stays
    # with the odometry's pose, the LiDAR's place moves with it
    moved = BoxTracker(sensor_xyz=(25.0, -5.0, 1.9))
    T_world_from_cloud = np.eye(4)
    T_world_from_cloud[:2, :2] = [[0.0, -1.0], [1.0, 0.0]]  # turned 90 deg, at (100, 50)
    T_world_from_cloud[:2, 3] = (100.0, 50.0)
    moved.step(0, [car(10.0, 0.0)], T_world_from_sensor=T_world_from_cloud)
    assert moved.sensor_xy == pytest.approx((100.0 + 5.0, 50.0 + 25.0))


def test_bad_measurements_and_time_jumps_never_corrupt_state():
    tracker = BoxTracker()
    tracker.step(NS, [car(10, 0)])
    tracker.step(NS + NS // 10, [car(11, 0)])
    broken = car(11, 0)
    object.__setattr__(broken.box, "center", (float("nan"), 0.0, -0.9))  # as a corrupt message would
    step = tracker.step(NS + 2 * NS // 10, [broken])
    assert any("non-finite" in w for w in step.warnings) and step.assigned == [-1]
    assert np.all(np.isfinite(tracker.tracks[0].kf.x))
    state_after_nan = tracker.tracks[0].kf.x.copy()
    late = tracker.step(NS + NS // 20, [car(50, 50)])  # an old frame arriving late
    assert any("older" in w for w in late.warnings) and len(tracker.tracks) == 1
    np.testing.assert_array_equal(tracker.tracks[0].kf.x, state_after_nan)
    looped = tracker.step(0, [car(3, 3)])  # the bag started over
    assert any("time jumped" in w for w in looped.warnings)
    assert len(tracker.tracks) == 1 and tracker.tracks[0].kf.x[0, 0] == pytest.approx(3.0)
    jumped = tracker.step(100 * NS, [car(3, 3)])
    assert any("time jumped" in w for w in jumped.warnings)


def test_world_frame_tracking_with_ego_poses():
    """A parked car seen from a car driving at 10 m/s: with poses it stands still in the world."""
    with_poses, without = BoxTracker(), BoxTracker()
    for k in range(20):
        ego_x = 1.0 * k  # 10 m/s at 10 Hz
        T_world_from_sensor = np.eye(4)
        T_world_from_sensor[0, 3] = ego_x
        seen = car(30.0 - ego_x, 4.0)  # in the sensor frame
        a = with_poses.step(k * NS // 10, [seen], T_world_from_sensor)
        b = without.step(k * NS // 10, [seen])
    assert np.hypot(*with_poses.tracks[0].velocity_xy) < 0.1
    assert without.tracks[0].velocity_xy[0] == pytest.approx(-10.0, abs=0.2)
    assert a.boxes[0].box.center[0] == pytest.approx(30.0 - 19.0, abs=0.05)  # reported in the sensor frame
    nxt = np.eye(4)
    nxt[0, 3] = 20.0
    assert with_poses.predict(2 * NS, nxt)[0].box.center[0] == pytest.approx(10.0, abs=0.1)
    assert b.predictions[0].box.center[0] == pytest.approx(10.0, abs=0.1)


def test_sensor_frame_gate_follows_pedestrians_past_a_fast_ego():
    """No ego poses, the ego at 16 m/s: two pedestrians standing 1.2 m apart move 1.6 m a frame
    in the sensor frame, beyond the 1.5 m pedestrian gate. A new track's velocity prior holds
    the ego's speed, so each keeps one id, and they never swap; with the fixed gate alone
    every frame makes two new tracks."""
    def person(x, y):
        return car(x, y, cls="Pedestrian", size=(0.8, 0.6, 1.7))

    def assigned_ids(config: TrackerConfig) -> list[list[int]]:
        tracker = BoxTracker(config)
        return [tracker.step(k * NS // 10, [person(30.0 - 1.6 * k, 4.0), person(30.0 - 1.6 * k, 5.2)]).assigned
                for k in range(12)]

    per_frame = assigned_ids(TrackerConfig())
    assert all(ids == per_frame[0] for ids in per_frame), per_frame
    fixed_only = assigned_ids(TrackerConfig(gate_sigma=0.0, ego_speed_std_mps=0.0))
    assert len({i for ids in fixed_only for i in ids}) == 2 * 12


def test_fit_box_to_prior_keeps_an_occluded_prediction():
    prior = Box3D((-31.4, -1.8, -1.0), (4.3, 1.6, 1.4), 0.0)
    # only the cabin's rear face and roof edge are visible, 1 m inside the car's far half
    cabin = np.array([(-32.3, y, z) for y in np.arange(-2.5, -1.1, 0.05) for z in np.arange(-0.9, -0.4, 0.1)])
    kept = fit_box_to_prior(cabin, prior, ground_z=-1.7)
    assert np.hypot(kept.center[0] - prior.center[0], kept.center[1] - prior.center[1]) < 0.05
    # points beyond the prior's front: the box moves just enough to hold them
    ahead = cabin + np.array([4.0, 0.0, 0.0])  # face at x = -28.3, the prior's front is at -29.25
    moved = fit_box_to_prior(ahead, prior, ground_z=-1.7)
    assert moved.center[0] == pytest.approx(-28.3 - 4.3 / 2, abs=0.05)
    assert moved.size == pytest.approx(prior.size)


def test_p0_fit_recovers_known_motion_and_matches_shipped_defaults():
    rng = np.random.default_rng(2)
    frames = []
    speeds = rng.normal(0.0, 5.0, size=(60, 2))  # E[v^2] = 25 per axis
    for k in range(30):
        records = [LabelRecord(k, "Car", Box3D((float(v[0] * k / 10), float(v[1] * k / 10), 0.0), (4, 2, 1.5)),
                               track_id=i) for i, v in enumerate(speeds)]
        frames.append((k * NS // 10, records))
    fitted = fit_p0(trajectories(frames))["Car"]
    assert fitted.velocity_var == pytest.approx(np.mean(speeds ** 2), rel=1e-6)
    assert fitted.acceleration_var == pytest.approx(0.0, abs=1e-9)
    root = shared_path("kitti_tracking")
    runs = []
    for name in KittiTracking.sequences(root):
        dataset = KittiTracking(root, name)
        runs += trajectories([(f.stamp_ns, f.gt) for f in (dataset.frame_labels(k) for k in range(len(dataset)))])
    for group, fit in fit_p0(runs).items():
        assert fit.velocity_var == pytest.approx(DEFAULT_NOISE[group].p0_velocity_var, rel=0.01)
        assert fit.acceleration_var == pytest.approx(DEFAULT_NOISE[group].p0_acceleration_var, rel=0.05)


def test_tracking_on_real_kitti_trajectories_beats_constant_position():
    root = shared_path("kitti_tracking")
    sequences = {name: KittiTracking(root, name) for name in ("0000", "0001", "0003")}
    report = evaluate_tracking(sequences)
    cars = report["classes"]["Car"]
    assert cars["tracks"] > 30 and cars["predictions"] > 1000
    assert cars["error_ratio"] <= 0.3          # target 0.5; measured 0.09 over 0000-0010
    assert cars["iou_ge_0_7"] > 0.85
    noisy = evaluate_tracking(sequences, noise_std_m=0.2)["classes"]["Car"]
    assert noisy["error_ratio"] <= 0.5         # still with 0.2 m noise on every fed box
    assert set(cars) >= {"tracks", "predictions", "pred_center_error_m", "pred_center_error_median_m",
                         "baseline_center_error_m", "error_ratio", "iou_ge_0_7", "instances", "mean_bev_iou"}


def test_full_loop_on_synthetic_points_beats_refit_at_old_position():
    report = evaluate_full_loop(Synthetic(SyntheticConfig(frames=8, seed=7)))
    assert report["overall"]["instances"] > 80
    assert report["accepted_share"] > 0.75                      # measured 0.90 over 30 frames
    assert report["accepted_share"] > report["baseline_accepted_share"] + 0.1
    assert math.isfinite(report["overall"]["pred_center_error_m"])


def test_oxts_poses_put_the_tracker_in_the_world_frame(tmp_path):
    from latte_ros.datasets.oxts import EARTH_RADIUS_M, oxts_poses

    lat, lon = 49.0, 8.4
    step_deg = np.rad2deg(1.0 / (EARTH_RADIUS_M * np.cos(np.deg2rad(lat))))  # 1 m east per frame
    records = np.array([[lat, lon + k * step_deg, 110.0, 0.0, 0.0, 0.0] for k in range(4)])
    poses = oxts_poses(records)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    np.testing.assert_allclose(poses[3][:3, 3], [3.0, 0.0, 0.0], atol=1e-6)
    turned = oxts_poses(np.array([[lat, lon, 110, 0, 0, 0], [lat, lon, 110, 0, 0, np.pi / 2]]))[1]
    np.testing.assert_allclose(turned[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-9)
    # a KITTI tracking folder with oxts: frames carry T_world_from_lidar, the evaluation uses it
    root = shared_path("kitti_tracking")
    work = tmp_path / "training"
    for sub in ("label_02", "calib"):
        (work / sub).mkdir(parents=True)
        (work / sub / "0001.txt").write_text((root / "training" / sub / "0001.txt").read_text())
    dataset = KittiTracking(tmp_path, "0001")
    (work / "oxts").mkdir()
    (work / "oxts" / "0001.txt").write_text("".join(
        f"{lat} {lon + k * step_deg} 110 0 0 0\n" for k in range(len(dataset))))
    dataset = KittiTracking(tmp_path, "0001")
    T = dataset.frame_labels(5).extra["T_world_from_lidar"]
    assert T.shape == (4, 4) and np.linalg.norm(T[:3, 3]) > 4.0  # the IMU drove 5 m, the LiDAR with it
    with_poses = evaluate_tracking({"0001": dataset})["classes"]["Car"]
    without = evaluate_tracking({"0001": dataset}, use_poses=False)["classes"]["Car"]
    assert with_poses["predictions"] == without["predictions"] > 100
    assert np.isfinite(with_poses["pred_center_error_m"])


def test_a_measured_track_is_reported_at_its_measurement():
    """The filter's posterior lies between prediction and measurement; what a pre-labeller
    reports for a measured frame is the measurement (the posterior on request)."""
    def run(config: TrackerConfig) -> tuple[float, float]:
        tracker = BoxTracker(config)
        for k in range(5):  # a car at 10 m/s, then one frame 0.6 m beyond the motion
            x = 10.0 + k + (0.6 if k == 4 else 0.0)
            step = tracker.step(k * NS // 10, [car(x, 0.0)])
        box = step.boxes[0].box
        return box.center[0], float(tracker.tracks[0].kf.x[0, 0])

    reported, posterior = run(TrackerConfig())
    assert reported == pytest.approx(14.6) and posterior < 14.55
    smoothed, posterior_too = run(TrackerConfig(report_measured_position=False))
    assert smoothed == pytest.approx(posterior_too) and 14.0 < smoothed < 14.55


def test_refit_of_a_person_beside_a_wall_keeps_to_the_person():
    """A pedestrian walking along a wall 0.35 m beside it (one cluster with it): the re-fit
    keeps the person's box size and stays on the person (a grown person box swallows more
    wall every frame and drifts along it)."""
    from latte_ros.tracking_refit import refit

    person = np.array([(20.0 + 0.1 * np.cos(a), 0.1 * np.sin(a), z) for a in np.linspace(0, 2 * np.pi, 12)
                       for z in np.arange(-1.6, 0.0, 0.1)])
    wall = np.array([(x, 0.45, z) for x in np.arange(15.0, 25.0, 0.1) for z in np.arange(-1.6, 0.5, 0.1)])
    prediction = car(20.0, 0.0, cls="Pedestrian", size=(0.8, 0.6, 1.7), source="predicted")
    fitted = refit(prediction, np.vstack([person, wall]), None)
    assert fitted is not None and fitted.box.size == pytest.approx(prediction.box.size)
    assert np.hypot(fitted.box.center[0] - 20.0, fitted.box.center[1]) < 0.25
    assert fitted.box.contains(person).all()
    assert fitted.extra["isolated"] is False  # a piece of the wall's region: it carries no track alone


@pytest.mark.parametrize("proposals", [2, 3])
def test_a_refit_grown_into_a_wall_measures_only_a_track_confirmed_three_times(proposals):
    """An image model's false detection, met twice, was kept alive for 6 frames by re-fits on
    the building behind it: a re-fit not isolated from what it touches measures only a track
    ``young_min_confirmations`` proposals confirmed; the young one coasts (predicted)."""
    from latte_ros.tracking_refit import RefitConfig, step_with_refits

    person = np.array([(20.0 + 0.1 * np.cos(a), 0.1 * np.sin(a), z) for a in np.linspace(0, 2 * np.pi, 12)
                       for z in np.arange(-1.6, 0.0, 0.1)])
    wall = np.array([(x, 0.45, z) for x in np.arange(15.0, 25.0, 0.1) for z in np.arange(-1.6, 0.5, 0.1)])
    tracker = BoxTracker(TrackerConfig(min_hits=1))
    for k in range(proposals):
        tracker.step(k * NS // 10, [car(20.0, 0.0, cls="Pedestrian", size=(0.8, 0.6, 1.7), source="proposal")])
    assert RefitConfig().young_min_confirmations == 3
    step = step_with_refits(tracker, proposals * NS // 10, [], np.vstack([person, wall]))
    (box,) = step.boxes
    if proposals < 3:
        assert box.source == "predicted" and tracker.tracks[0].hits == proposals
    else:
        assert box.source == "tracker" and box.extra["measured_by"] == "refit"


def test_refit_of_a_far_car_whose_nearest_point_stands_alone_takes_the_car():
    """A car driving away, 51 m out on the synthetic street (seed 3, frame 14): the point
    nearest its predicted centre stands alone, a beam gap from the rest, and grew no object;
    the re-fit gave nothing there and the next frame, and the car's track was lost. The next
    nearest point in the box seeds again: the car's 30 points."""
    from latte_ros.geometry import bev_iou
    from latte_ros.ground import segment_ground
    from latte_ros.msgs_util.pointcloud2 import xyz_array
    from latte_ros.tracking_refit import refit

    frame = Synthetic(SyntheticConfig(frames=30, seed=3))[14]
    xyz = xyz_array(frame.points, np.float64)
    ground = segment_ground(xyz)
    nonground = xyz[~ground.ground]
    truth = next(r for r in frame.gt if r.track_id == 2)
    for shift_m in (0.0, -0.3):
        box = Box3D((truth.box.center[0] + shift_m, *truth.box.center[1:]), (3.9, 1.62, 1.53), truth.box.yaw)
        fitted = refit(LabelRecord(frame=-1, cls="Car", box=box, source="predicted"), nonground, xyz[ground.ground])
        assert fitted is not None and fitted.extra["num_points"] >= 25 and fitted.extra["isolated"] is True
        assert bev_iou(fitted.box, truth.box) > 0.75


def test_refits_alone_carry_an_established_track_for_refit_coast_s_while_they_find_it():
    """Far off, a car driving away falls short of a proposal's cluster in some frames, and its
    track was dropped ``max_coast_s`` after the last proposal though its re-fits found it in
    every frame. A track measured ``refit_coast_min_confirmations`` times is carried by its
    re-fits for ``refit_coast_s``, while each frame's finds it apart from anything else; a
    young track, one whose re-fit missed a frame, or one whose re-fits take in a piece of
    something larger (a false track sliding along a hedge) is not."""
    def run(proposed: int, refit_frames: set[int], isolated: bool = True, **config) -> list[int]:
        tracker = BoxTracker(TrackerConfig(min_hits=2, max_coast_s=0.5, **config))
        for k in range(proposed):
            tracker.step(k * NS // 10, [car(10 + k, 0, source="proposal")])
        (track_id,) = [t.track_id for t in tracker.tracks]
        alive = []
        for k in range(proposed, proposed + 14):
            refitted = car(10 + k, 0, source="refit")
            refitted.extra.update(isolated=isolated, num_points=40)
            tracker.step(k * NS // 10, [refitted] if k in refit_frames else [])
            if any(t.track_id == track_id for t in tracker.tracks):
                alive.append(k)
        return alive

    # last proposed at frame 5: carried to frame 15 (1.0 s), dropped at 16
    assert run(6, set(range(30))) == list(range(6, 16))
    assert run(6, set(range(30)), refit_coast_s=0.0) == list(range(6, 11))  # 0.5 s
    assert run(3, set(range(30))) == list(range(3, 8))  # young: 3 proposals
    assert run(6, set(range(30)) - {12}) == list(range(6, 13))  # no re-fit at frame 12: dropped at 13
    assert run(6, set(range(30)), isolated=False) == list(range(6, 11))


def test_min_hits_holds_back_small_fragments_not_well_seen_objects():
    from dataclasses import replace as with_fields

    tracker = BoxTracker(TrackerConfig(min_hits=2))
    big = with_fields(car(10, 0, source="proposal"), extra={"num_points": 150})
    small = with_fields(car(10, 8, source="proposal"), extra={"num_points": 20})
    step = tracker.step(0, [big, small])
    assert [b.box.center[1] for b in step.boxes] == [0]  # the fragment waits for its second frame
    step = tracker.step(NS // 10, [with_fields(big, box=car(10.5, 0).box), with_fields(small, box=car(10.5, 8).box)])
    assert sorted(b.box.center[1] for b in step.boxes) == [0, 8]


def test_a_click_in_the_step_of_the_machines_proposal_measures_the_object_once():
    """A live graph's click joins its frame's step with the proposals: the person's box takes
    the track and the proposal of the same car is dropped, for a known and a new object alike."""
    tracker = BoxTracker(TrackerConfig(min_hits=2, max_coast_s=0.5))
    for k in range(5):
        tracker.step(k * NS // 10, [car(-14.9, -5.9, source="proposal")])
    step = tracker.step(5 * NS // 10, [car(-14.9, -5.9, source="proposal"), car(-14.75, -5.9, source="click")])
    assert [(b.extra["measured_by"], b.box.center[0]) for b in step.boxes] == [("click", -14.75)]
    assert step.assigned == [-1, step.boxes[0].track_id]  # the proposal: a part of the clicked car
    # an object the machine proposes for the first time, clicked in the same frame (the
    # proposal comes first): one track, the click's, reported at once despite min_hits
    step = tracker.step(6 * NS // 10, [car(-14.9, -5.9, source="proposal"), car(8.0, 3.0, source="proposal"),
                                       car(8.1, 3.05, source="click", size=(4.3, 1.9, 1.5))])
    clicked = [b for b in step.boxes if b.box.center[0] > 0]
    assert [(b.extra["measured_by"], b.box.center[0], b.box.size[0]) for b in clicked] == [("click", 8.1, 4.3)]
    assert step.assigned[1:] == [-1, clicked[0].track_id] and len(tracker.tracks) == 2


def test_a_vehicle_box_turned_90_degrees_in_a_frame_does_not_turn_the_track():
    """A car driving straight; one frame's box is completed along the wrong side (yaw 90 deg
    off, centre 1 m aside): the track keeps heading and size and stays on its course. A
    person's correction, or the same turn after a long gap, is taken as it is."""
    def drive(final: LabelRecord, gap_frames: int = 1) -> LabelRecord:
        tracker = BoxTracker(TrackerConfig(max_coast_s=5.0))
        for k in range(4):
            tracker.step(k * NS // 10, [car(10.0 + k, 0.0)])
        return tracker.step((3 + gap_frames) * NS // 10, [final]).boxes[0]

    wrong = car(14.0, 1.0, yaw=np.pi / 2, size=(3.9, 1.6, 1.5))
    kept = drive(wrong)
    assert abs(kept.box.yaw) < 0.05 and kept.box.size == pytest.approx((4.0, 1.8, 1.5))
    assert abs(kept.box.center[0] - 14.0) < 0.3 and abs(kept.box.center[1]) < 0.3
    corrected = drive(car(14.0, 1.0, yaw=np.pi / 2, source="correction"))
    assert abs(abs(corrected.box.yaw) - np.pi / 2) < 0.05 and corrected.box.center[1] == pytest.approx(1.0)
    after_a_gap = drive(car(14.0 + 1.5, 1.0, yaw=np.pi / 2), gap_frames=20)  # 2 s later: it may have turned
    assert abs(abs(after_a_gap.box.yaw) - np.pi / 2) < 0.05


def test_a_track_boxed_across_its_car_takes_the_heading_three_proposals_in_a_row_agree_on():
    """A car coming head-on 27 m off: its first two proposals (front and bonnet, 1.8 x 1.3 m)
    lay the box across the road. Every proposal after lies along it (yaw 0). One such box is
    a wrong-side completion and moves the track little; the third in a row that agree is the
    car: the track takes their heading and size (synthetic dseed6: boxed across for 8 frames,
    and 15 more carried back so). With the rule off, or boxes of fewer points than
    ``reheading_min_points`` (a far glimpse's heading says little), it stays across."""
    def approach(config: TrackerConfig, points: int = 150) -> list[LabelRecord]:
        tracker = BoxTracker(config)
        boxes = []
        for k in range(6):
            x = -27.0 + 0.3 * k
            measured = (car(x, 0.3, yaw=np.pi / 2, source="proposal", size=(3.9, 1.8, 1.4)) if k < 2 else
                        car(x - 1.0, 0.3, yaw=0.0, source="proposal", size=(3.7, 1.8, 1.45)))
            boxes.append(tracker.step(k * NS // 10, [replace(measured, extra={"num_points": points})]).boxes[0])
        return boxes

    boxes = approach(TrackerConfig())
    assert abs(abs(boxes[1].box.yaw) - np.pi / 2) < 0.05 and abs(abs(boxes[3].box.yaw) - np.pi / 2) < 0.05
    assert yaw_difference_mod_pi(boxes[4].box.yaw, 0.0) < 0.05 and boxes[4].box.size[0] == pytest.approx(3.7)
    assert abs(boxes[5].box.center[0] - (-27.0 + 1.5 - 1.0)) < 0.2
    assert yaw_difference_mod_pi(boxes[5].box.yaw, 0.0) < 0.05
    for kept_across in (approach(TrackerConfig(reheading_measurements=0)), approach(TrackerConfig(), points=30)):
        assert all(abs(abs(b.box.yaw) - np.pi / 2) < 0.05 for b in kept_across)


def test_a_walking_pedestrian_faces_where_it_walks_in_a_world_frame():
    """Boxes fitted side-on (yaw 90 degrees off the walk along +x): in a world frame (poses,
    or a static sensor) the track takes its velocity's heading; in a frame that may move,
    where a velocity is not the person's own, it keeps the measured yaw."""
    def walk(tracker, poses):
        yaws = []
        for k in range(6):
            person = car(5.0 + 0.14 * k, 3.0, yaw=math.pi / 2, source="proposal", cls="Pedestrian",
                         size=(0.8, 0.6, 1.75))
            step = tracker.step(k * NS // 10, [person], np.eye(4) if poses else None)
            yaws += [r.box.yaw for r in step.boxes]
        return yaws

    world = walk(BoxTracker(), poses=True)
    assert world[0] == pytest.approx(math.pi / 2)  # one measurement: no velocity yet
    assert all(abs(math.remainder(yaw, 2 * math.pi)) < 0.05 for yaw in world[2:])
    assert walk(BoxTracker(TrackerConfig(static_sensor=True)), poses=False) == pytest.approx(world)
    assert walk(BoxTracker(), poses=False) == pytest.approx([math.pi / 2] * 6)
    standing = BoxTracker()
    for k in range(4):
        box = standing.step(k * NS // 10, [car(5.0, 3.0, math.pi / 2, "proposal", cls="Pedestrian",
                                              size=(0.8, 0.6, 1.75))], np.eye(4)).boxes[0]
    assert box.box.yaw == pytest.approx(math.pi / 2)  # standing still: the fitted heading stays


def test_a_walker_whose_centres_jitter_faces_the_way_of_its_path():
    """A pedestrian walks straight at 1.1 m/s, 30 degrees off +x; its fitted centres jitter
    by 0.08 m and one is thrown 0.8 m aside (a bad fit). The filter's velocity follows the
    jitter; once the path spans 1 s, its Theil-Sen slope over the last 1.5 s keeps the
    heading within 10 degrees."""
    heading = math.radians(30.0)
    jitter = np.random.default_rng(4).normal(0.0, 0.08, (30, 2))
    jitter[12] += (0.0, 0.8)

    def errors_deg(config):
        tracker, errors = BoxTracker(config), []
        for k in range(30):
            x, y = np.array([6.0, 2.0]) + 0.11 * k * np.array([math.cos(heading), math.sin(heading)]) + jitter[k]
            person = car(float(x), float(y), yaw=heading + math.pi / 2, source="proposal", cls="Pedestrian",
                         size=(0.8, 0.6, 1.75))
            box = tracker.step(k * NS // 10, [person], np.eye(4)).boxes[0]
            errors.append(math.degrees(abs(math.remainder(box.box.yaw - heading, math.pi))))
        return np.array(errors)

    path = errors_deg(TrackerConfig())
    filtered = errors_deg(TrackerConfig(motion_heading_window_s=0.0))  # the filter's velocity alone
    assert path[10:].max() < 10.0
    assert filtered[10:].max() > 20.0 and path[10:].mean() < 0.5 * filtered[10:].mean()


def test_path_velocity_is_the_robust_slope_of_the_path():
    path = [(k * NS // 10, 1.0 + 0.2 * k, -0.5 * k) for k in range(8)]
    path[3] = (path[3][0], 9.0, 9.0)  # one wild centre
    assert path_velocity(path, 0.4) == pytest.approx([2.0, -5.0])
    assert path_velocity(path[:2], 0.0) is None  # two points: no robust slope
    assert path_velocity(path[:4], 0.4) is None  # 0.3 s is too short to tell
    from scipy.stats import theilslopes  # the estimator's reference, on uneven stamps and noise

    rng = np.random.default_rng(3)
    stamps = np.sort(rng.choice(3 * NS, 16, replace=False))
    xs, ys = rng.normal(0, 1, 16), 1.5 * stamps / NS + rng.normal(0, 0.2, 16)
    seconds = (stamps - stamps[0]) / NS
    assert path_velocity(list(zip(stamps, xs, ys)), 0.0) == pytest.approx(
        [theilslopes(xs, seconds).slope, theilslopes(ys, seconds).slope], abs=1e-12)


def test_a_vehicle_proposal_never_takes_a_person_track_and_a_part_of_a_vehicle_is_no_new_one():
    """A truck leaving the camera's view is proposed from its visible end and completed the
    wrong way: its box's centre lies beyond every gate. Before, the Hungarian match handed it
    to the pedestrian beside the truck (a truck-sized "pedestrian"), or it became a second truck."""
    truck_size = (10.0, 2.6, 3.0)
    tracker = BoxTracker(TrackerConfig(min_hits=1))
    for k in range(3):  # a truck driving along x, and a pedestrian standing 1 m beside its front
        tracker.step(k * NS // 10, [car(10.0 + 0.8 * k, 4.0, source="proposal", cls="Truck", size=truck_size),
                                    car(16.5, 2.2, source="proposal", cls="Pedestrian", size=(0.8, 0.6, 1.75))])
    truck_id, person_id = sorted(t.track_id for t in tracker.tracks)
    # the truck measured by its re-fit; a proposal of its front end, completed 5 m ahead, near the person
    step = tracker.step(3 * NS // 10, [car(12.4, 4.0, source="refit", cls="Truck", size=truck_size),
                                       car(16.4, 3.6, source="proposal", cls="Truck", size=truck_size),
                                       car(16.5, 2.2, source="proposal", cls="Pedestrian", size=(0.8, 0.6, 1.75))])
    assert step.assigned == [truck_id, -1, person_id]  # the part is dropped: its truck has a measurement
    person = next(t for t in tracker.tracks if t.track_id == person_id)
    assert person.cls == "Pedestrian" and tuple(person.size_lwh) == (0.8, 0.6, 1.75)
    assert len(tracker.tracks) == 2
    # no other measurement of the truck: the part updates it, loosely (heading and size kept)
    step = tracker.step(4 * NS // 10, [car(17.8, 4.0, source="proposal", cls="Truck", size=(10.0, 3.2, 3.0),
                                           yaw=0.3)])
    truck = next(t for t in tracker.tracks if t.track_id == truck_id)
    assert step.assigned == [truck_id] and len(tracker.tracks) == 2
    assert truck.yaw == pytest.approx(0.0) and truck.size_lwh[1] == pytest.approx(2.6)
    assert truck.kf.x[0, 0] < 14.5  # moved little toward the part's wrong centre (4.6 m ahead)


def test_a_part_of_a_vehicle_feeds_no_young_track_farther_from_it():
    """The synthetic turn scene: a false car proposal behind a van made a track; the van's
    later proposals, called Truck by the image model and completed 2.3 m ahead of it, lay in
    that young track's wide gate and fed it, a second box on the van for 8 frames."""
    van_size, truck_size = (5.3, 2.1, 2.2), (10.0, 2.6, 3.3)
    tracker = BoxTracker(TrackerConfig(min_hits=1))
    for k in range(4):
        measured = [car(25.0, -10.0, source="proposal", cls="Van", size=van_size)]
        if k == 3:
            measured.append(car(21.0, -11.8, source="proposal", cls="Car"))  # the false one
        tracker.step(k * NS // 10, measured)
    van_id, young_id = sorted(t.track_id for t in tracker.tracks)
    for k in range(4, 8):  # the van re-fitted, and its end proposed as a truck
        step = tracker.step(k * NS // 10, [car(25.0, -10.0, source="refit", cls="Van", size=van_size),
                                           car(27.3, -10.0, source="proposal", cls="Truck", size=truck_size)])
        assert step.assigned == [van_id, -1]  # the part is dropped: its van has a measurement
    young = next(t for t in tracker.tracks if t.track_id == young_id)
    assert young.hits == 1
    # a car of its own, parked in front of a truck whose box was completed over it, keeps its track
    tracker = BoxTracker(TrackerConfig(min_hits=1))
    for k in range(4):
        tracker.step(k * NS // 10, [car(20.0, 4.0, source="proposal", cls="Truck", size=truck_size),
                                    car(23.0, 4.2, source="proposal", cls="Car")])
    truck_id, car_id = sorted(t.track_id for t in tracker.tracks)
    step = tracker.step(4 * NS // 10, [car(20.0, 4.0, source="proposal", cls="Truck", size=truck_size),
                                       car(23.1, 4.2, source="proposal", cls="Car")])
    assert step.assigned == [truck_id, car_id]


def test_independent_frames_carry_nothing_and_report_every_measurement():
    """A KITTI object split's frames are snapshots of unrelated drives stamped 0.1 s apart:
    a sequence's tracker held every far object back for a second sighting that never comes
    (prelabel wrote no box in two of its three frames) and carried boxes into the next scene."""
    far_car = replace(car(35.0, -13.8, source="proposal"), score=0.62)
    far_car.extra["num_points"] = 40  # fewer than instant_min_points
    sequence = BoxTracker(TrackerConfig(min_hits=2))
    assert sequence.step(0, [far_car]).boxes == []  # waits for a second sighting
    assert len(sequence.predict(NS // 10)) == 0
    snapshots = BoxTracker(TrackerConfig(min_hits=2, independent_frames=True))
    first = snapshots.step(0, [far_car])
    assert [b.cls for b in first.boxes] == ["Car"] and first.predictions == []
    assert first.boxes[0].score == pytest.approx(0.62)  # its detection's, not a track's hits
    # a click at the same stamp still meets the proposal's track
    click = snapshots.step(0, [car(35.1, -13.8, source="click")])
    assert click.assigned == first.assigned
    second = snapshots.step(NS // 10, [car(35.2, -13.7, source="proposal")])  # another scene
    assert len(second.boxes) == 1 and second.boxes[0].track_id not in first.assigned
    assert snapshots.step(2 * NS // 10, []).boxes == []  # nothing coasts into the next one
