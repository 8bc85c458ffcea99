"""Kalman box tracker: boxes accepted in one frame become proposals in the next.

Each track runs a filterpy ``KalmanFilter`` with the paper's constant-acceleration model on
the box centre in bird's-eye view: state [px, py, vx, vy, ax, ay] (m, m/s, m/s^2), measured
[px, py]. F is built from the real time between stamps. Process noise is filterpy's
``Q_discrete_white_noise`` with the acceleration changing by ``jerk_std * dt`` per step;
P0 (velocity and acceleration unknown at birth) comes from KITTI tracking labels
(``scripts/fit_tracker_noise.py`` fits it and checks Q; the defaults below are its output).

Rigid classes (Car, Van, Truck) keep a running size (a re-fit moves them, never resizes
them); every class takes the measured yaw, but for a walking pedestrian in a world frame
the heading of its path over the last 1.5 s.
Association is Hungarian (scipy ``linear_sum_assignment``) on BEV centre distance under a
per-class gate, widened to ``gate_sigma`` standard deviations of the track's predicted
position where that is wider (a new track does not know its velocity). A person's
correction is a high-certainty measurement and may name its track. Tracks coast through
missed frames for ``max_coast_s`` and are then dropped; re-fits of a track's own prediction
do not count, except for a well-measured track whose re-fits find its object alone in every
frame (``refit_coast_s``). A track begun by a person-sized
cluster the LiDAR alone proposed (``extra.moving_only``: it may as well be a pole) is not
reported until its path moves in a world frame (``moving_only_min_speed_mps``).

Output boxes have source "tracker" when measured at their stamp and "predicted" when the
track coasts (or for the next frame).

Frames: without poses everything is in the sensor frame (a parked car seen from a moving
car moves, so a new track's velocity prior also holds ``ego_speed_std_mps``, and a velocity
is not an object's own); with ``T_world_from_sensor`` per step tracks live in the world frame
and come back out in the sensor frame of the step. ``static_sensor`` says the sensor frame is
a world frame (a roadside LiDAR).
"""

from __future__ import annotations

import copy
import math
from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

from latte_ros.boxfit import RIGID_CLASSES
from latte_ros.geometry import (Box3D, bev_intersection_area, resized_about_near_corner, wrap_angle,
                                yaw_difference_mod_pi)
from latte_ros.labels import LabelRecord


@dataclass(frozen=True)
class MotionNoise:
    """Per-class filter noise. P0 terms are variances of the unknown initial velocity
    ((m/s)^2) and acceleration ((m/s^2)^2); ``jerk_std`` is in m/s^3."""

    p0_velocity_var: float
    p0_acceleration_var: float
    jerk_std: float


# P0 fitted on the KITTI tracking labels 0000-0010 by scripts/fit_tracker_noise.py (sensor
# frame, so ego motion is in it); jerk: the best on noisy measurements is 8, on clean labels
# 64; 16 is within 8 % of both.
DEFAULT_NOISE: dict[str, MotionNoise] = {
    "Car": MotionNoise(p0_velocity_var=66.4, p0_acceleration_var=6.2, jerk_std=16.0),
    "Pedestrian": MotionNoise(p0_velocity_var=38.8, p0_acceleration_var=3.8, jerk_std=16.0),
    "Cyclist": MotionNoise(p0_velocity_var=28.1, p0_acceleration_var=1.9, jerk_std=16.0),
}
NOISE_CLASS = {"Van": "Car", "Truck": "Car", "Tram": "Car", "Person_sitting": "Pedestrian"}

# a person's correction; a label; a box a person accepted as proposed; a click's fit; ...
MACHINE_SOURCES = ("proposal", "refit")  # boxes no person made or accepted
# a box more than this longer or wider than its points were grown to its class's size (m)
GROWN_M = 0.05
DEFAULT_MEASUREMENT_STD_M = {"correction": 0.02, "gt": 0.05, "accepted": 0.1, "click": 0.15, "refit": 0.25,
                             "proposal": 0.3}


@dataclass(frozen=True)
class TrackerConfig:
    noise: dict[str, MotionNoise] = field(default_factory=lambda: dict(DEFAULT_NOISE))
    measurement_std_m: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_MEASUREMENT_STD_M))
    default_measurement_std_m: float = 0.3
    gate_m: dict[str, float] = field(default_factory=lambda: {"Car": 4.0, "Pedestrian": 1.5, "Cyclist": 2.5})
    default_gate_m: float = 3.0
    # a pair also passes within this many standard deviations of the track's predicted
    # position (its covariance plus the measurement's): a new track, whose velocity is
    # unknown, reaches as far as that velocity may carry it
    gate_sigma: float = 3.0
    # Without ego poses the tracker works in the moving sensor frame, where a parked car moves
    # at the ego's speed: a new track's velocity prior widens by this (m/s).
    ego_speed_std_mps: float = 10.0
    max_coast_s: float = 1.0        # a track not measured (re-fits aside) this long is dropped
    # ...or this long while its re-fits find it frame after frame, apart from anything else
    # (``extra.isolated``), once measured this many times (0 s: as max_coast_s): a car driving
    # away, far off, whose cluster falls short of a proposal's in some frames
    refit_coast_s: float = 1.0
    refit_coast_min_confirmations: int = 5
    min_hits: int = 1               # measurements (re-fits aside) before a track is reported
    # ...unless its first measurement holds this many points (``num_points`` of a proposal):
    # min_hits holds back the one-frame flicker of small fragments, not a car 20 m away.
    # Measured on the synthetic demo with min_hits 2: recall 0.875 -> 0.906, precision 0.961
    # -> 0.962, 1.20 -> 1.09 operations per instance (50 points: 0.911, 0.958).
    instant_min_points: int = 100
    loop_reset_s: float = 1.0       # a stamp this far back means the source restarted: reset
    max_gap_s: float = 5.0          # a forward jump longer than this also resets
    default_period_s: float = 0.1   # frame period assumed until two stamps are seen
    correction_vote: int = 10       # a person's class counts this many proposals
    # A track measured at a stamp is reported at its measurement's centre, not the filter's
    # posterior: in the moving sensor frame the posterior is pulled toward a prediction whose
    # velocity is uncertain (a cyclist coming closer lagged 0.3-0.5 m, BEV IoU 0.3-0.4). The
    # filter still gives the ids, the predictions and the coasting. Measured on the synthetic
    # demo: cyclist BEV IoU 0.55 -> 0.70, 1.33 -> 1.25 operations per instance.
    report_measured_position: bool = True
    # A vehicle's measurement turned (mod 180) further from its track than max_turn_deg plus
    # max_yaw_rate_dps times the time since the last one was completed along the wrong side of
    # a partial view (a wide car's rear taken for its side: the centre 1 m off too): it counts
    # with turned_measurement_std_m and the track keeps its heading and size. Measured on the
    # synthetic demo: Car BEV IoU 0.868 -> 0.887, precision 0.962 -> 0.972, recall 0.906 -> 0.915.
    max_turn_deg: float = 45.0
    max_yaw_rate_dps: float = 90.0
    turned_measurement_std_m: float = 1.0
    # ... unless this many measurements in a row (not re-fits) turned so and agree among
    # themselves: then the track's own heading came from the wrong side of its first views (a
    # car coming head-on from 27 m, its front and bonnet 1.8 x 1.3 m: boxed across the road,
    # and kept so for 8 frames while every proposal after lay along it) and it takes theirs,
    # size and all; each of at least reheading_min_points points (a van 55-63 m off, 14-36
    # points, turned by three such boxes and lost for 2 frames). 0: never
    reheading_measurements: int = 3
    reheading_min_points: int = 50
    # A walking person faces where they walk, which the few points of their front hardly
    # show: a box fit turned a person seen side-on by 90 degrees. From its second measurement
    # on, a track of these classes moving faster than this (m/s, in a world frame) takes its
    # velocity's heading. Measured on the synthetic demo: pedestrians alone, ops 1.88 -> 1.44
    # per pedestrian, all classes 1.058 -> 0.942 (seed 21: 1.143 -> 1.021; seed 3: 1.247 ->
    # 1.215); cyclists too, once vehicle boxes no longer reached person tracks (part_overlap):
    # 0.83 -> 0.69 per cyclist, all 0.924 -> 0.902 (seed 21: 1.021 -> 1.000).
    motion_heading_min_speed_mps: dict[str, float] = field(
        default_factory=lambda: {"Pedestrian": 0.5, "Cyclist": 1.0})
    # That velocity is the Theil-Sen slope of the track's measured centres over the last
    # motion_heading_window_s (s), once they span motion_heading_min_span_s: the filter's
    # velocity follows each centre's jitter (a walker's few points shift 0.1 m a frame) and
    # turned a straight walker by 20-40 degrees for 2 s. Before that span, the filter's.
    # Measured on 9 synthetic scenes: pedestrians' heading ops 68 -> 34, ops per object
    # summed 5.512 -> 5.344 (a 1 s window 5.359, 2.5 s 5.341; a 0.4 s span 5.349).
    motion_heading_window_s: float = 1.5
    motion_heading_min_span_s: float = 0.5
    # A track begun by a measurement that only motion can confirm (``extra.moving_only``: a
    # person-sized cluster the LiDAR alone proposed, which may as well be a pole) is reported
    # once the Theil-Sen speed of its path, over at least moving_only_min_span_s, reaches this
    # (m/s, in a world frame: without one it never is); no other proposal measures it
    # (``_may_measure``), a person's correction naming it does.
    # (0.5 s rather than 0.8: a walker is reported three frames sooner, and one seen under a
    # second at all; 9 synthetic scenes, the tracker's boxes over the whole scan 7.03 -> 6.29
    # operations per object, the labels written 3.79 -> 3.65; 10 more seeds 7.41 -> 6.75)
    moving_only_min_speed_mps: float = 0.5
    moving_only_min_span_s: float = 0.5
    # ...and no faster than its class goes (a jogger's pace; a fast urban cyclist's): a
    # person-sized fragment of a passing car is no pedestrian
    moving_only_max_speed_mps: dict[str, float] = field(
        default_factory=lambda: {"Pedestrian": 3.5, "Cyclist": 12.0})
    # A truck-sized cluster (``lidar_proposals``) moves along its length, faster than this: a
    # building's corner, boxed anew each frame as nearer things hide more or less of it,
    # seems to move up to 2.5 m/s, and mostly across its length
    moving_only_vehicle_min_speed_mps: float = 3.0
    # over at least this (s): over 0.5 s a walker passing a pole made the two a "truck" that
    # moved along its length (synthetic s7: a false truck in 22 frames)
    moving_only_vehicle_min_span_s: float = 0.8
    moving_only_vehicle_max_off_heading_deg: float = 30.0
    static_sensor: bool = False     # the sensor frame is a world frame: a roadside or parked sensor
    # Each stamp is a scene of its own (a KITTI object split: snapshots of unrelated drives):
    # nothing is carried from one frame to the next, and every measurement is reported, since
    # no later frame will confirm it. Measurements at one stamp (a click after the proposals)
    # still meet.
    independent_frames: bool = False
    # A machine-made vehicle box that no track gates but whose footprint lies this much (of the
    # smaller of the two) inside a vehicle track's box is a part of that vehicle: it updates the
    # track as a turned measurement does, or is dropped when the track has one already. With
    # machine boxes of vehicles and people never associated across kinds, measured on the
    # synthetic demo: 0.942 -> 0.924 operations per instance (precision 0.972 -> 0.976, recall
    # 0.915 -> 0.920); the ego driving 8 m/s and turning 6 deg/s: 1.762 -> 1.662 (precision 0.70
    # -> 0.77); at 0.5 instead: 1.700. Nor does a track farther from such a box than that
    # vehicle take it (a young track's wide gate reached it): 9 synthetic scenes 3.280 -> 3.218
    # operations per object, the turn scene's second box on a van gone (0.277 -> 0.215).
    part_overlap: float = 0.3


@dataclass
class Track:
    track_id: int
    kf: KalmanFilter
    cls_votes: Counter
    size_lwh: np.ndarray
    size_weight: np.ndarray         # per (length, width, height): the certainty behind it
    z_center: float
    yaw: float
    stamp_ns: int
    last_measured_ns: int
    hits: int = 1
    source: str = ""
    confirmations: int = 1          # measurements that are not re-fits of the track's own prediction
    last_confirmed_ns: int = 0
    measured_xy: tuple[float, float] | None = None  # centre of the latest measurement
    first_points: int = 0           # points of the measurement that started the track
    measured_points: int = 0        # points of the latest measurement (0: not known)
    measured_score: float = 1.0     # the latest measurement's score (a proposal's: its detection's)
    path: list[tuple[int, float, float]] = field(default_factory=list)  # (stamp ns, x, y) measured lately
    # per dimension, whether a measurement's points showed it (not completed to the class's size)
    size_seen: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=bool))
    # no image model or person has measured it, only the LiDAR's own proposals (and re-fits)
    lidar_only: bool = False
    # begun by a measurement only motion confirms, and not seen moving yet: not reported
    awaiting_motion: bool = False
    # begun by a person's box (a click, a correction): reported at once, min_hits aside
    person_made: bool = False
    # its latest re-fit found the object apart from anything else (``extra.isolated``): no
    # piece of a wall or a hedge it slides along
    refit_isolated: bool = False
    # the measurements in a row that turned away from its heading (``TrackerConfig.reheading_measurements``),
    # and the heading of the latest (rad)
    turned_run: int = 0
    turned_yaw: float = 0.0

    @property
    def cls(self) -> str:
        return self.cls_votes.most_common(1)[0][0]

    @property
    def velocity_xy(self) -> np.ndarray:
        return self.kf.x[2:4, 0].copy()

    def box_at(self, state: np.ndarray) -> Box3D:
        return Box3D((float(state[0, 0]), float(state[1, 0]), self.z_center), tuple(self.size_lwh), self.yaw)


@dataclass
class TrackerStep:
    """What one step gives: the boxes of this stamp, the predictions for ``next_stamp_ns``,
    and what was rejected or reset, for the caller to log."""

    stamp_ns: int
    boxes: list[LabelRecord]
    next_stamp_ns: int
    predictions: list[LabelRecord]
    warnings: list[str] = field(default_factory=list)
    assigned: list[int] = field(default_factory=list)  # track id per measurement, -1: rejected


@dataclass(frozen=True)
class TrackerState:
    """What a step changes, copied (``BoxTracker.snapshot``): its tracks, the next id, its stamp,
    the period between its stamps and where the LiDAR was."""

    tracks: list[Track]
    next_id: int
    stamp_ns: int | None
    period_ns: int
    sensor_xy: tuple[float, float]


def transition_matrix(dt_s: float) -> np.ndarray:
    """Constant-acceleration F for state [px, py, vx, vy, ax, ay]."""
    f = np.eye(6)
    f[0, 2] = f[1, 3] = f[2, 4] = f[3, 5] = dt_s
    f[0, 4] = f[1, 5] = 0.5 * dt_s * dt_s
    return f


def process_noise(dt_s: float, jerk_std: float) -> np.ndarray:
    """Q: the acceleration changes by jerk_std * dt per step (filterpy's discrete white noise)."""
    return Q_discrete_white_noise(dim=3, dt=dt_s, var=(jerk_std * dt_s) ** 2, block_size=2, order_by_dim=False)


def measurement_problem(record: LabelRecord) -> str | None:
    """Why a measurement cannot be used, or None."""
    if record.box is None:
        return "has no box"
    values = (*record.box.center, *record.box.size, record.box.yaw)
    if not all(math.isfinite(v) for v in values):
        return f"has a non-finite box {values}"
    return None


class BoxTracker:
    """``sensor_xyz``: where the LiDAR is in the measurements' frame (m); a resized box keeps
    the corner nearest it, which it saw."""

    def __init__(self, config: TrackerConfig = TrackerConfig(),
                 sensor_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.config = config
        self.tracks: list[Track] = []
        self.next_id = 1
        self.stamp_ns: int | None = None
        self.period_ns = int(config.default_period_s * 1e9)
        self.sensor_xyz = np.asarray(sensor_xyz, dtype=float)
        self.sensor_xy = (float(self.sensor_xyz[0]), float(self.sensor_xyz[1]))  # the LiDAR in the tracks' frame

    # ------------------------------------------------------------------ public
    def step(self, stamp_ns: int, measurements: list[LabelRecord],
             T_world_from_sensor: np.ndarray | None = None) -> TrackerStep:
        """Advance to ``stamp_ns`` and update with ``measurements`` (boxes in the sensor frame).
        A second step at the same stamp adds measurements without moving time."""
        warnings: list[str] = []
        assigned = [-1] * len(measurements)
        if self.config.independent_frames and self.stamp_ns != stamp_ns:
            self.reset()
        if self.stamp_ns is not None:
            dt_ns = stamp_ns - self.stamp_ns
            if self.starts_over(stamp_ns) or dt_ns > self.config.max_gap_s * 1e9:
                warnings.append(f"time jumped by {dt_ns / 1e9:+.3f} s: dropping {len(self.tracks)} tracks")
                self.reset()
            elif dt_ns < 0:
                warnings.append(f"stamp {stamp_ns} is {-dt_ns / 1e9:.3f} s older than the tracker's; "
                                f"{len(measurements)} measurements ignored")
                # answered for the stamp asked (no boxes: the state has moved on), so a caller
                # waiting for that stamp is not left waiting
                return TrackerStep(stamp_ns, [], self.stamp_ns + self.period_ns,
                                   self.predict(self.stamp_ns + self.period_ns, T_world_from_sensor), warnings,
                                   assigned)
            elif dt_ns > 0:
                self.period_ns = dt_ns
        usable: list[tuple[int, LabelRecord]] = []
        for index, record in enumerate(measurements):
            problem = measurement_problem(record)
            if problem:
                warnings.append(f"measurement {record.cls} (track {record.track_id}) {problem}: ignored")
            else:
                usable.append((index, record if T_world_from_sensor is None else
                               record.with_box(record.box.transformed(T_world_from_sensor))))
        self._predict_to(stamp_ns)
        self._drop_stale(stamp_ns)
        moving_frame = T_world_from_sensor is None and not self.config.static_sensor
        lidar = np.append(self.sensor_xyz, 1.0)
        if T_world_from_sensor is not None:
            lidar = np.asarray(T_world_from_sensor) @ lidar
        self.sensor_xy = (float(lidar[0]), float(lidar[1]))
        for index, track_id in self._associate_and_update(usable, stamp_ns, warnings, moving_frame):
            assigned[index] = track_id
        self.stamp_ns = stamp_ns
        return self._report(stamp_ns, T_world_from_sensor, warnings, assigned)

    def predict(self, stamp_ns: int, T_world_from_sensor: np.ndarray | None = None) -> list[LabelRecord]:
        """Boxes of the reported tracks at ``stamp_ns`` without changing any state (none of
        another stamp for independent frames)."""
        if self.config.independent_frames and stamp_ns != self.stamp_ns:
            return []
        out = []
        for track in self._reported():
            dt = max(stamp_ns - track.stamp_ns, 0) / 1e9
            state = transition_matrix(dt) @ track.kf.x
            out.append(self._record(track, track.box_at(state), stamp_ns, T_world_from_sensor, predicted=True))
        return out

    def reset(self) -> None:
        self.tracks = []
        self.stamp_ns = None

    def starts_over(self, stamp_ns: int) -> bool:
        """Whether ``stamp_ns`` lies so far back (``loop_reset_s``) that the source started over
        (a bag played again): a step at it resets the tracker."""
        return self.stamp_ns is not None and self.stamp_ns - stamp_ns > self.config.loop_reset_s * 1e9

    def snapshot(self) -> TrackerState:
        """The tracker as it is now, for ``restore`` to take it back to (steps change the
        tracks in place: they are copied)."""
        return TrackerState(copy.deepcopy(self.tracks), self.next_id, self.stamp_ns, self.period_ns, self.sensor_xy)

    def restore(self, state: TrackerState) -> None:
        """Back to ``state`` (which stays as it is: it may be restored again)."""
        self.tracks = copy.deepcopy(state.tracks)
        self.next_id, self.stamp_ns, self.period_ns, self.sensor_xy = (state.next_id, state.stamp_ns,
                                                                        state.period_ns, state.sensor_xy)

    # ------------------------------------------------------------------ filter
    def _noise(self, cls: str) -> MotionNoise:
        noise = self.config.noise
        return noise.get(cls) or noise.get(NOISE_CLASS.get(cls, "Car")) or next(iter(noise.values()))

    def _measurement_std(self, source: str) -> float:
        return self.config.measurement_std_m.get(source, self.config.default_measurement_std_m)

    def _new_track(self, record: LabelRecord, stamp_ns: int, moving_frame: bool) -> Track:
        noise = self._noise(record.cls)
        kf = KalmanFilter(dim_x=6, dim_z=2)
        kf.x = np.array([[record.box.center[0]], [record.box.center[1]], [0.0], [0.0], [0.0], [0.0]])
        kf.H = np.hstack([np.eye(2), np.zeros((2, 4))])
        r = self._measurement_std(record.source) ** 2
        velocity_var = noise.p0_velocity_var + (self.config.ego_speed_std_mps ** 2 if moving_frame else 0.0)
        kf.P = np.diag([r, r, velocity_var, velocity_var, noise.p0_acceleration_var, noise.p0_acceleration_var])
        votes = Counter({record.cls: self._vote(record)})
        track = Track(self.next_id, kf, votes, np.array(record.box.size), np.full(3, 1.0 / r), record.box.center[2],
                      record.box.yaw, stamp_ns, stamp_ns, source=record.source, last_confirmed_ns=stamp_ns,
                      # a re-fit of a lost track is no fresh sighting: it waits for min_hits
                      first_points=0 if record.source == "refit" else int(record.extra.get("num_points", 0)),
                      measured_points=int(record.extra.get("num_points", 0)), measured_score=float(record.score),
                      path=[(stamp_ns, record.box.center[0], record.box.center[1])], size_seen=~completed(record),
                      lidar_only=bool(record.extra.get("lidar_only")),
                      awaiting_motion=bool(record.extra.get("moving_only")),
                      person_made=record.source not in MACHINE_SOURCES)
        self.next_id += 1
        return track

    def _vote(self, record: LabelRecord) -> int:
        return self.config.correction_vote if record.source == "correction" else 1

    def _predict_to(self, stamp_ns: int) -> None:
        for track in self.tracks:
            dt = (stamp_ns - track.stamp_ns) / 1e9
            if dt > 0:
                track.kf.predict(F=transition_matrix(dt), Q=process_noise(dt, self._noise(track.cls).jerk_std))
                track.stamp_ns = stamp_ns

    def _drop_stale(self, stamp_ns: int) -> None:
        # a re-fit follows the track's own prediction, so re-fits alone keep a track alive
        # only for refit_coast_s, and only while each frame's finds it
        limit = self.config.max_coast_s * 1e9
        refit_limit = max(self.config.refit_coast_s, self.config.max_coast_s) * 1e9
        self.tracks = [t for t in self.tracks if stamp_ns - t.last_confirmed_ns <= limit or (
            stamp_ns - t.last_confirmed_ns <= refit_limit and t.last_measured_ns == self.stamp_ns
            and t.refit_isolated and t.confirmations >= self.config.refit_coast_min_confirmations)]

    def _update(self, track: Track, record: LabelRecord, stamp_ns: int, moving_frame: bool,
                partial: bool = False) -> None:
        completed_lwh = completed(record)
        box = self._placed(track, record, completed_lwh)
        r = self._measurement_std(record.source) ** 2
        since_s = max(stamp_ns - track.last_measured_ns, 0) / 1e9
        turn_limit = np.deg2rad(self.config.max_turn_deg + self.config.max_yaw_rate_dps * since_s)
        turned = partial or (record.source != "correction" and track.cls in RIGID_CLASSES and track.hits >= 2
                             and yaw_difference_mod_pi(box.yaw, track.yaw) > turn_limit)
        if turned and not partial and self._reheads(track, record, box.yaw, turn_limit):
            turned, box = False, record.box
            track.size_weight = np.zeros(3)  # its size was laid along the wrong heading too
            track.size_seen = np.zeros(3, dtype=bool)
            track.yaw = box.yaw
        elif not turned:
            track.turned_run = 0
        if turned:
            # a vehicle does not turn this far in a frame: the box was completed along the wrong
            # side of a partial view, and its centre is off by as much; it moves the track little
            r = max(r, self.config.turned_measurement_std_m ** 2)
        track.kf.update(np.array([[box.center[0]], [box.center[1]]]), R=np.eye(2) * r)
        track.cls_votes[record.cls] += self._vote(record)
        if turned:
            track.measured_xy = None  # reported at the estimate; heading and size kept
        else:
            # a vehicle's re-fit is its own box re-placed on its points and grown to hold all
            # the region took in (ground, a neighbour): it tells where it is, not how big
            size_weight = 0.0 if record.source == "refit" and track.cls in RIGID_CLASSES else 1.0 / r
            self._take_shape(track, box, size_weight, record.source == "correction", completed_lwh)
            self._extend_path(track, stamp_ns)
            if not moving_frame and record.source != "correction":
                self._take_motion_heading(track)
            if track.awaiting_motion and not moving_frame:
                track.awaiting_motion = not self._seen_moving(track)
        track.last_measured_ns = stamp_ns
        track.refit_isolated = record.source == "refit" and bool(record.extra.get("isolated"))
        track.measured_points = int(record.extra.get("num_points", 0))
        track.measured_score = float(record.score)
        track.hits += 1
        track.source = record.source
        if record.source != "refit":
            track.confirmations += 1
            track.last_confirmed_ns = stamp_ns
            track.lidar_only = track.lidar_only and bool(record.extra.get("lidar_only"))
            track.awaiting_motion = track.awaiting_motion and bool(record.extra.get("moving_only"))

    def _reheads(self, track: Track, record: LabelRecord, yaw: float, turn_limit: float) -> bool:
        """Whether a turned measurement (heading ``yaw``) is the ``reheading_measurements``-th
        in a row of ``reheading_min_points`` or more, each within ``turn_limit`` of the one
        before: then the track takes it."""
        if record.source == "refit" or self.config.reheading_measurements <= 0:
            return False
        if int(record.extra.get("num_points", self.config.reheading_min_points)) < self.config.reheading_min_points:
            track.turned_run = 0
            return False
        agrees = track.turned_run > 0 and yaw_difference_mod_pi(yaw, track.turned_yaw) <= turn_limit
        track.turned_run = track.turned_run + 1 if agrees else 1
        track.turned_yaw = yaw
        if track.turned_run < self.config.reheading_measurements:
            return False
        track.turned_run = 0
        return True

    def _placed(self, track: Track, record: LabelRecord, completed_lwh: np.ndarray) -> Box3D:
        """A rigid measurement's box with the track's length or width where it only guessed
        them (``completed_lwh``: completed to the class's size) and the track saw them, about
        the corner the sensor saw: a short car's centre is not put where a typical car's would be."""
        guessed = completed_lwh & track.size_seen
        if track.cls not in RIGID_CLASSES or record.source == "correction" or not guessed.any():
            return record.box
        size = np.where(guessed, track.size_lwh, record.box.size)
        return resized_about_near_corner(record.box, tuple(size), self.sensor_xy)

    @staticmethod
    def _take_shape(track: Track, box: Box3D, weight: float, is_correction: bool,
                    completed_lwh: np.ndarray) -> None:
        """Size, height, heading and centre of a measurement that agrees with the track
        (``weight``: of its size; 0 keeps a rigid track's size; ``completed_lwh``: the
        dimensions its box was grown in past what its points showed)."""
        if is_correction or track.cls not in RIGID_CLASSES:
            track.size_lwh, track.size_weight = np.array(box.size), np.full(3, weight)
            track.size_seen = np.ones(3, dtype=bool) if is_correction else ~completed_lwh
        elif weight > 0:
            # rigid: per dimension a certainty-weighted running mean of what the points showed;
            # a class's typical length is a guess until a view shows the length (a short car
            # seen side-on, 3.2 m, then from behind, made 3.9 m), and then no longer counts
            weights = np.where(completed_lwh & track.size_seen, 0.0, weight)
            total = track.size_weight + weights
            mean = (track.size_lwh * track.size_weight + np.array(box.size) * weights) / np.maximum(total, 1e-12)
            track.size_lwh = np.where(total > 0, mean, track.size_lwh)
            track.size_weight = total
            track.size_seen = track.size_seen | ~completed_lwh
        track.z_center = box.center[2]
        track.measured_xy = (box.center[0], box.center[1])
        track.yaw = _yaw_near(box.yaw, track.yaw)

    def _extend_path(self, track: Track, stamp_ns: int) -> None:
        window_ns = self.config.motion_heading_window_s * 1e9
        track.path = [p for p in track.path if stamp_ns - p[0] <= window_ns]
        track.path.append((stamp_ns, *track.measured_xy))

    def _seen_moving(self, track: Track) -> bool:
        """Whether a track's path moves as one of its class does: a vehicle drives along its
        length (``moving_only_vehicle_*``)."""
        rigid = track.cls in RIGID_CLASSES
        velocity = path_velocity(track.path, self.config.moving_only_vehicle_min_span_s if rigid
                                 else self.config.moving_only_min_span_s)
        if velocity is None:
            return False
        speed = float(np.hypot(*velocity))
        if rigid:
            off_heading = yaw_difference_mod_pi(float(np.arctan2(velocity[1], velocity[0])), track.yaw)
            return (speed >= self.config.moving_only_vehicle_min_speed_mps
                    and np.rad2deg(off_heading) <= self.config.moving_only_vehicle_max_off_heading_deg)
        return self.config.moving_only_min_speed_mps <= speed <= self.config.moving_only_max_speed_mps.get(
            track.cls, np.inf)

    def _take_motion_heading(self, track: Track) -> None:
        """A walking person's heading is their velocity's (``motion_heading_min_speed_mps``)."""
        velocity = path_velocity(track.path, self.config.motion_heading_min_span_s)
        velocity = track.velocity_xy if velocity is None else velocity
        min_speed = self.config.motion_heading_min_speed_mps.get(track.cls)
        # a new track's velocity is zero: this starts with its second measurement
        if min_speed is not None and np.hypot(*velocity) >= min_speed:
            track.yaw = float(np.arctan2(velocity[1], velocity[0]))

    # ------------------------------------------------------------------ association
    def _gate(self, cls: str) -> float:
        gates = self.config.gate_m
        return gates.get(cls) or gates.get(NOISE_CLASS.get(cls, ""), self.config.default_gate_m)

    def _associate_and_update(self, records: list[tuple[int, LabelRecord]], stamp_ns: int,
                              warnings: list[str], moving_frame: bool) -> list[tuple[int, int]]:
        """Update or create a track per (input index, record); returns (input index, track id)."""
        by_id = {t.track_id: t for t in self.tracks}
        claimed: set[int] = set()
        done: list[tuple[int, int]] = []
        free: list[tuple[int, LabelRecord]] = []
        for index, record in records:  # a person's correction may name its track
            track = by_id.get(record.track_id) if record.source == "correction" else None
            if track is None:
                free.append((index, record))
            elif track.track_id in claimed:
                warnings.append(f"two corrections name track {track.track_id}: the second is a new object")
                free.append((index, replace(record, track_id=-1)))
            else:
                claimed.add(track.track_id)
                self._update(track, record, stamp_ns, moving_frame)
                done.append((index, track.track_id))
        # a person's boxes first: a click on an object the machine also proposed this frame
        # measures its track, and the proposal, a part of it now, is dropped (else the click
        # began a second track of the object, and the machine's box stood)
        person = [(i, r) for i, r in free if r.source not in MACHINE_SOURCES]
        machine = [(i, r) for i, r in free if r.source in MACHINE_SOURCES]
        # (the tracks a group's updates move are claimed: no later group nor part sees them)
        walking = self._walking(self.tracks, free, moving_frame)
        for group in (person, machine):
            candidates = [t for t in self.tracks if t.track_id not in claimed]
            for col, track in self._matched(candidates, group, walking):
                claimed.add(track.track_id)
                self._update(track, group[col][1], stamp_ns, moving_frame)
                done.append((group[col][0], track.track_id))
        updated = claimed | {t.track_id for t in self.tracks if t.last_measured_ns == stamp_ns}
        assigned = {index for index, _ in done}
        for index, record in person + machine:
            if index in assigned:
                continue
            host = self._host(record, stamp_ns)
            if host is None:
                track = self._new_track(record, stamp_ns, moving_frame)
                self.tracks.append(track)
                updated.add(track.track_id)
                done.append((index, track.track_id))
            elif host.track_id not in updated and self._may_measure(host, record, walking):
                # its centre is off: it moves the track little (a building's corner the car
                # track stands by, proposed as a truck that has yet to move, is dropped)
                self._update(host, record, stamp_ns, moving_frame, partial=True)
                updated.add(host.track_id)
                done.append((index, host.track_id))
        return done

    def _matched(self, candidates: list[Track], records: list[tuple[int, LabelRecord]],
                 walking: set[int]) -> list[tuple[int, Track]]:
        """(position in ``records``, track) pairs of the cheapest assignment within the gates."""
        if not candidates or not records:
            return []
        cost = np.array([[self._distance(t, r) for _, r in records] for t in candidates])
        gates = np.array([[max(self._gate(t.cls), self._gate(r.cls), self._uncertainty_gate(t, r))
                           if self._same_kind(t, r) and self._may_measure(t, r, walking) else -1.0
                           for _, r in records] for t in candidates])
        for col, (_, record) in enumerate(records):
            host = self._host(record)
            if host is not None:  # a part of that vehicle: no track farther than it takes the box
                gates[cost[:, col] > self._distance(host, record), col] = -1.0
        rows, cols = linear_sum_assignment(np.where(cost <= gates, cost, 1e6))
        return [(col, candidates[row]) for row, col in zip(rows, cols) if cost[row, col] <= gates[row, col]]

    def _host(self, record: LabelRecord, stamp_ns: int | None = None) -> Track | None:
        """The vehicle track whose box holds most of a machine-made vehicle box: a part of
        that vehicle (a truck leaving the camera's view is proposed from its visible end and
        completed the wrong way), not a new object, nor a measurement of a track farther off.
        A track is a host from its second measurement on, or once a person measured it at
        ``stamp_ns`` (a click's new track: the machine's box of that frame is the same object)."""
        if record.source not in MACHINE_SOURCES or record.cls not in RIGID_CLASSES:
            return None
        area = record.box.size[0] * record.box.size[1]
        reach = 0.5 * float(np.hypot(record.box.size[0], record.box.size[1]))
        for track in self.tracks:
            apart = np.hypot(track.kf.x[0, 0] - record.box.center[0], track.kf.x[1, 0] - record.box.center[1])
            if apart > reach + 0.5 * np.hypot(track.size_lwh[0], track.size_lwh[1]):
                continue  # the footprints cannot meet (the polygon clipping is the step's dearest part)
            box = track.box_at(track.kf.x)
            # (a track awaiting its motion is no vehicle yet: a building's corner, perhaps)
            established = not track.awaiting_motion and (track.hits >= 2 or (
                track.last_measured_ns == stamp_ns and track.source not in MACHINE_SOURCES))
            if track.cls in RIGID_CLASSES and established and bev_intersection_area(box, record.box) \
                    >= self.config.part_overlap * min(area, box.size[0] * box.size[1]):
                return track
        return None

    @staticmethod
    def _same_kind(track: Track, record: LabelRecord) -> bool:
        """A machine's vehicle box is never a person's track, nor the other way round (a truck
        leaving the view, proposed from its end, took over the pedestrian beside it); a
        person's own correction may say otherwise."""
        return record.source not in MACHINE_SOURCES or (track.cls in RIGID_CLASSES) == (record.cls in RIGID_CLASSES)

    def _walking(self, tracks: list[Track], records: list[tuple[int, LabelRecord]], moving_frame: bool) -> set[int]:
        """Ids of the tracks seen moving in a world frame (a walker, a truck driving off), where
        a measurement needs it."""
        if moving_frame or not any(r.extra.get("moving_only") for _, r in records):
            return set()
        return {t.track_id for t in tracks if not t.awaiting_motion and self._seen_moving(t)}

    @staticmethod
    def _may_measure(track: Track, record: LabelRecord, walking: set[int]) -> bool:
        """A person-sized or truck-sized cluster only motion confirms (``extra.moving_only``)
        measures a track begun by one, or a person (a truck) seen moving in a world frame
        (``walking``): a pole the image model once took for a pedestrian is not kept alive by
        its own points, nor is a building's corner by a car track that strayed onto it. A track
        awaiting its motion takes nothing else: the pole's one false detection stays a track of
        one frame."""
        if record.extra.get("moving_only"):
            same = record.cls not in RIGID_CLASSES or track.cls == record.cls
            return track.awaiting_motion or track.track_id in walking and same
        return not track.awaiting_motion

    def _uncertainty_gate(self, track: Track, record: LabelRecord) -> float:
        """``gate_sigma`` standard deviations of the predicted position minus the measurement."""
        variance = 0.5 * float(np.trace(track.kf.P[:2, :2])) + self._measurement_std(record.source) ** 2
        return self.config.gate_sigma * float(np.sqrt(variance))

    @staticmethod
    def _distance(track: Track, record: LabelRecord) -> float:
        return float(np.hypot(track.kf.x[0, 0] - record.box.center[0], track.kf.x[1, 0] - record.box.center[1]))

    # ------------------------------------------------------------------ output
    def _reported(self) -> list[Track]:
        return [t for t in self.tracks if not t.awaiting_motion and (
            self.config.independent_frames or t.person_made or t.confirmations >= self.config.min_hits
            or t.first_points >= self.config.instant_min_points)]

    def _record(self, track: Track, box: Box3D, stamp_ns: int, T_world_from_sensor: np.ndarray | None,
                predicted: bool) -> LabelRecord:
        if T_world_from_sensor is not None:
            box = box.transformed(np.linalg.inv(T_world_from_sensor))
        speed = float(np.hypot(*track.velocity_xy))
        extra = {"predicted": predicted, "hits": track.hits, "speed_mps": round(speed, 3), "measured_by": track.source}
        if not predicted and track.measured_points:
            extra["num_points"] = track.measured_points  # what the box was measured from, for consensus
        if track.lidar_only:
            extra["lidar_only"] = True  # for a reviewer: no camera has seen this object
        return LabelRecord(frame=-1, cls=track.cls, box=box, track_id=track.track_id,
                           # a snapshot's box has its one measurement behind it, a track its hits
                           score=track.measured_score if self.config.independent_frames else min(1.0, track.hits / 3.0),
                           source="predicted" if predicted else "tracker", stamp_ns=stamp_ns, extra=extra)

    def _reported_state(self, track: Track, stamp_ns: int) -> np.ndarray:
        if self.config.report_measured_position and track.last_measured_ns == stamp_ns and track.measured_xy:
            return np.array([[track.measured_xy[0]], [track.measured_xy[1]]])
        return track.kf.x

    def _report(self, stamp_ns: int, T_world_from_sensor, warnings: list[str], assigned: list[int]) -> TrackerStep:
        boxes = [self._record(t, t.box_at(self._reported_state(t, stamp_ns)), stamp_ns, T_world_from_sensor,
                              predicted=t.last_measured_ns != stamp_ns) for t in self._reported()]
        next_stamp = stamp_ns + self.period_ns
        return TrackerStep(stamp_ns, boxes, next_stamp, self.predict(next_stamp, T_world_from_sensor), warnings,
                           assigned)


def completed(record: LabelRecord) -> np.ndarray:
    """Per (length, width, height), whether the record's box was grown past the extent its
    points showed (its ``extra["visible_lw"]``, when it tells), so is the class's guess."""
    grown = np.zeros(3, dtype=bool)
    visible = record.extra.get("visible_lw")
    if visible is not None and record.box is not None:
        grown[:2] = np.asarray(record.box.size[:2], dtype=float) > np.asarray(visible, dtype=float)[:2] + GROWN_M
    return grown


def path_velocity(path: list[tuple[int, float, float]], min_span_s: float) -> np.ndarray | None:
    """(vx, vy) in m/s: the Theil-Sen slopes of a path of (stamp ns, x m, y m), robust to a
    centre or two that a bad fit threw off; None for fewer than 3 points or a shorter span."""
    if len(path) < 3:
        return None
    stamps_ns, xs, ys = (np.array(column, dtype=float) for column in zip(*path))
    seconds = (stamps_ns - stamps_ns[0]) / 1e9
    if seconds[-1] - seconds[0] < min_span_s:
        return None
    # Theil-Sen: the median of the slopes between every two points, as scipy's theilslopes
    # gives it, without the confidence interval it also computes (0.54 ms a path against
    # 0.04; the tracker with the LiDAR's person candidates, synthetic street: 115 -> 61 ms a
    # frame under a profiler)
    later = seconds[None, :] - seconds[:, None] > 0
    dt = (seconds[None, :] - seconds[:, None])[later]
    return np.array([np.median((v[None, :] - v[:, None])[later] / dt) for v in (xs, ys)])


def _yaw_near(yaw: float, reference: float) -> float:
    """``yaw`` or ``yaw + pi``, whichever is nearer ``reference`` (box front/back are ambiguous)."""
    flipped = wrap_angle(yaw + np.pi)
    return flipped if abs(wrap_angle(flipped - reference)) < abs(wrap_angle(yaw - reference)) else yaw
