"""Re-fit a tracker's predicted box on the new frame's points.

The prediction seeds the one-click clustering (the point nearest its centre inside the
predicted box grown by ``search_margin_m`` plays the click). A track keeps its size and only
heading and placement are re-estimated (``boxfit.fit_box_to_prior``); classes listed in
``reshape_classes`` get a fresh box instead, the paper's choice for people, who change shape.
Measured on the synthetic full loop (30 frames), people re-shaped need an operation far more
often (accepted share 0.79 against 0.90 with every class keeping its size), because a fresh
fit of a few dozen points varies by more than the 10 % a scale costs; so the default keeps
every size. No points there: no measurement (the track coasts).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from latte_ros.boxfit import PERSON_CLASSES
from latte_ros.cluster import ClickError, ClusterConfig, cluster_from_click
from latte_ros.ground import GroundResult
from latte_ros.labels import LabelRecord
from latte_ros.oneclick import OneClickConfig, fit_cluster
from latte_ros.tracking import BoxTracker, Track, TrackerStep


@dataclass(frozen=True)
class RefitConfig:
    search_margin_m: float = 1.0   # the object's points lie within the predicted box grown by this
    # ...or by this for people: they move little in a frame and stand beside walls and cars,
    # whose points a 1 m margin drew in (measured on the synthetic demo: 0.5 m takes false
    # pedestrian boxes 14 -> 8, precision 0.933 -> 0.961, recall 0.866 -> 0.875)
    person_margin_m: float = 0.5
    min_points: int = 5
    reshape_classes: tuple[str, ...] = ()  # e.g. ("Pedestrian", "Cyclist") for the paper's split
    # A re-fit whose region grew on past its box (``extra.isolated`` False: a wall, a hedge)
    # measures only a track confirmed this many times: an image model's false detection, met
    # twice, was kept for 6 frames by re-fits on the building behind it. Such a track coasts
    # (its box "predicted", not written) until a proposal measures it again. Synthetic, the
    # tracker's boxes over the whole scan: 9 scenes 6.285 -> 6.245 operations per object,
    # 10 more seeds 9.638 -> 9.509; the labels written 3.650 -> 3.669 and 6.746 -> 6.606.
    young_min_confirmations: int = 3
    # the object is most of its box's crop: grow its region from all neighbour pairs at once;
    # a stray point nearest the prediction is no measurement (the track coasts) rather than a
    # jump to the nearest object (synthetic d21: 0.162 ops/object with the jump, 0.156 without)
    oneclick: OneClickConfig = field(default_factory=lambda: OneClickConfig(
        cluster=ClusterConfig(growth="graph", stray_snap_m=0.0)))


def refit(prediction: LabelRecord, nonground_xyz: np.ndarray, ground: GroundResult | np.ndarray | None,
          config: RefitConfig = RefitConfig()) -> LabelRecord | None:
    """A ``refit`` measurement for the predicted box, or None when its points are not there."""
    box = prediction.box
    near = box.contains(nonground_xyz, margin_m=config.search_margin_m)
    if near.sum() < config.min_points:
        return None
    found = _object_points(box, nonground_xyz, np.flatnonzero(near), prediction.cls, config)
    if found is None:
        return None
    cluster, isolated = found
    keep_size = prediction.cls not in config.reshape_classes
    fitted, _ = fit_cluster(cluster, ground, config.oneclick, cls=prediction.cls, prior_yaw=box.yaw,
                            prior_box=box if keep_size else None)
    return replace(prediction, box=fitted, source="refit",
                   extra={**prediction.extra, "num_points": int(len(cluster)), "isolated": isolated})


STRAY_TRIES = 3  # seeds tried in a box, nearest its centre first
ISOLATED_SHARE = 0.9  # of the grown region inside the box: the object alone


def _object_points(box, nonground_xyz: np.ndarray, near: np.ndarray, cls: str,
                   config: RefitConfig) -> tuple[np.ndarray, bool] | None:
    """The points of the object in the predicted ``box`` (``near``: the indices of the points
    in its search region), grown from the point nearest its centre, and whether they are all
    the region grew (``ISOLATED_SHARE``: no wall or hedge it touches); None where too few.

    Far off, the point nearest a car's centre may stand alone (a roof's or a wheel's, a beam
    gap away from the rest): then the next nearest point outside what it grew seeds again,
    within the box alone. Measured on the synthetic street: a car driving away 50 m out lost
    its re-fits there, and its track."""
    candidates = nonground_xyz[near]
    order = near[np.argsort(np.hypot(candidates[:, 0] - box.center[0], candidates[:, 1] - box.center[1]))]
    margin = config.person_margin_m if cls in PERSON_CLASSES else config.search_margin_m
    tried = np.zeros(len(nonground_xyz), dtype=bool)
    for _ in range(STRAY_TRIES):
        untried = order[~tried[order]]
        if not len(untried):
            return None
        try:
            members = cluster_from_click(nonground_xyz, nonground_xyz[untried[0]], config.oneclick.cluster)
        except ClickError:
            return None
        grown = nonground_xyz[members, :3]
        cluster = grown[box.contains(grown, margin_m=margin)]  # not the neighbour it touches
        if len(cluster) >= config.min_points:
            return cluster, len(cluster) >= ISOLATED_SHARE * len(grown)
        tried[members] = True
        tried[untried[0]] = True
    return None


def refit_uncovered(predictions: list[LabelRecord], nonground_xyz: np.ndarray, measured: list[LabelRecord],
                    near_m: float = 2.0, config: RefitConfig = RefitConfig(), ground=None) -> list[LabelRecord]:
    """Re-fits of the predicted boxes no measurement of the frame is within ``near_m`` of (a
    proposal already measures those; two measurements of one object would make two tracks)."""
    if nonground_xyz is None or not len(nonground_xyz):
        return []
    out = []
    for prediction in predictions:
        centre = np.array(prediction.box.center[:2])
        if any(np.hypot(*(np.array(m.box.center[:2]) - centre)) < near_m for m in measured):
            continue
        # the re-fit keeps only points of the grown box, so it grows its region among those
        # alone (one step of eps beyond): a wall the car touches is never walked
        reach = prediction.box.contains(nonground_xyz, margin_m=config.search_margin_m + config.oneclick.cluster.eps_m)
        fitted = refit(prediction, nonground_xyz[reach], ground, config)
        if fitted is not None:
            out.append(fitted)
    return out


def step_with_refits(tracker: BoxTracker, stamp_ns: int, measured: list[LabelRecord],
                     nonground_xyz: np.ndarray | None, near_m: float = 2.0, config: RefitConfig = RefitConfig(),
                     T_world_from_sensor: np.ndarray | None = None) -> TrackerStep:
    """One pre-labelling step: the frame's boxes plus the re-fits of the tracks they leave
    uncovered (no cloud: the boxes alone)."""
    predictions = tracker.predict(stamp_ns, T_world_from_sensor)
    refits = trusted_refits(refit_uncovered(predictions, nonground_xyz, measured, near_m, config), tracker.tracks,
                            config.young_min_confirmations)
    return tracker.step(stamp_ns, measured + refits, T_world_from_sensor)


def trusted_refits(refits: list[LabelRecord], tracks: list[Track], min_confirmations: int) -> list[LabelRecord]:
    """The re-fits that may measure their track: those of the object alone in its box's reach
    (``extra.isolated``), and any of a track ``min_confirmations`` proposals confirmed."""
    confirmations = {track.track_id: track.confirmations for track in tracks}
    return [r for r in refits if r.extra.get("isolated") or confirmations.get(r.track_id, 0) >= min_confirmations]
