"""``latte-ros prelabel SOURCE --out DIR``: the node graph over a bag or KITTI folder in lockstep.

Runs ``launch_scripts/prelabel.yaml`` (or ``--config``) with the source, output folder and
model filled in, shows progress (frames, frames/s, ETA) from the recorder's progress file,
and ends with a summary. A rerun on the same folder resumes after the last completed frame
(track ids continue above the ones written); a node that dies fails the run loudly, and no
frame is ever half-written (see ``latte_ros.recording``). A frame whose cloud cannot be read
is recorded as unreadable and the run goes on; it then ends with ``UNREADABLE_EXIT``.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from latte_ros.config_params import config_from_parameters
from latte_ros.datasets import BAG_OPTIONS, DatasetError, open_dataset, player_parameter, points_at
from latte_ros.ground import GroundConfig
from latte_ros.launcher import LAUNCH_DIR, GraphError, GraphRun, load_graph
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.label_refine import refine_labels
from latte_ros.recording import LabelStore
from latte_ros.source_info import describe_source, use_scan_odometry
from latte_ros.track_backfill import BackfillConfig, needed_frames
from latte_ros.track_consensus import ConsensusConfig

UNREADABLE_EXIT = 6  # every frame accounted for, some of them unreadable (listed in progress.json)


@dataclass
class PrelabelResult:
    code: int
    frames_total: int
    frames_done: int
    frames_this_run: int
    seconds: float
    summary: dict


class Progress:
    """One status line: frames done of total, frames/s over this run, ETA."""

    def __init__(self, store_root: Path, total: int, done_before: int, stream=None) -> None:
        stream = stream or sys.stderr
        self.path, self.total, self.before, self.stream = store_root / "progress.json", total, done_before, stream
        self.first: tuple[float, int] | None = None
        self.shown = -1
        self.changed = time.monotonic()

    def done(self) -> int:
        try:
            return len(json.loads(self.path.read_text()).get("frames", {}))
        except (OSError, ValueError):
            return self.before

    def update(self, final: bool = False) -> None:
        done = self.done()
        if done == self.shown and not final:
            return
        if done != self.shown:
            self.changed = time.monotonic()  # rates are taken when a frame completes
        self.shown = done
        if self.first is None and done > self.before:
            self.first = (time.monotonic(), done)  # rate from the first frame on: start-up is not throughput
        elapsed = self.changed - self.first[0] if self.first else 0.0
        rate = (done - self.first[1]) / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else float("nan")
        width = 30
        filled = int(width * done / max(self.total, 1))
        line = (f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} frames  {rate:5.2f} frames/s  "
                f"ETA {eta:5.0f} s" if eta == eta else
                f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} frames  starting...")
        print(line, end="\n" if final else "", file=self.stream, flush=True)


def _quiet_info(name: str, line: str) -> bool:
    """Node log lines worth showing during a run: warnings, errors, and anything not a log."""
    return "[INFO]" not in line


def run_prelabel(source: str, out: str | Path, config: str | Path | None = None, model: str = "",
                 max_frames: int = -1, synthetic_frames: int = 30, synthetic_seed: int = 7,
                 extra: dict[str, dict] | None = None, verbose: bool = False, stream=None,
                 env: dict[str, str] | None = None, bag_options: dict[str, str] | None = None,
                 consensus: bool = True, sensor_xyz: tuple[float, float, float] | None = (0.0, 0.0, 0.0),
                 scan_odometry: str = "auto") -> PrelabelResult:
    """``bag_options``: a bag's ``points_topic``, ``image_topic``, ``camera_info_topic`` (default: its
    largest PointCloud2, its Image and CameraInfo), ``world_frame`` and ``rectify`` (see ``Bag``);
    ``consensus``: once the graph is done, give each track one class and size over the run
    (``track_consensus``; the per-frame originals stay in each box's ``extra.online``) and
    carry it back over the frames before its first box (``track_backfill``);
    ``sensor_xyz``: where the LiDAR is in the cloud's frame (m), for the lines of sight of box
    completion; None for a cloud merged from several LiDARs (no lines of sight);
    ``scan_odometry`` (auto, on, off): the tracker's world frame from the scans themselves
    (``odometry``), by default when the source is a sequence without poses. Last, the
    labels bag (``bags/labels``) is written from the label files, with or without ``consensus``.
    A source of unrelated snapshots (a KITTI object split) is labelled frame by frame: the
    tracker carries nothing from one to the next, and there is no consensus."""
    stream = stream or sys.stderr
    out = Path(out).resolve()
    source_key = source if source == "synthetic" else str(Path(source).resolve())
    store = LabelStore(out)
    if store.source and store.source != source_key:
        raise DatasetError(f"{out} holds labels of {store.source}, not {source_key}: choose another --out")
    bag_options = {k: v for k, v in (bag_options or {}).items() if v}
    unknown = set(bag_options) - set(BAG_OPTIONS)
    if unknown:
        raise ValueError(f"unknown bag options {sorted(unknown)} (known: {', '.join(BAG_OPTIONS)})")
    info = describe_source(source, synthetic_frames, bag_options)
    total, sequential = info.frames, info.sequential
    if info.frame_names:
        store.name_frames(info.frame_names)
    if not sequential:
        print(f"prelabel: the frames of {source} are unrelated snapshots: each is labelled alone (no tracking, "
              f"no track consensus or backfill)", file=stream)
        consensus = False
    odometry = use_scan_odometry(scan_odometry, info)
    if info.odometry_topic and not odometry:
        print(f"prelabel: the LiDAR's poses come from the odometry on {info.odometry_topic}", file=stream)
    if scan_odometry == "on" and not sequential:
        print("prelabel: no scan odometry between unrelated snapshots", file=stream)
    if odometry:
        print("prelabel: the LiDAR's poses come from its scans (scan odometry, KISS-ICP)"
              + (f": {source}'s own poses are ignored" if info.has_poses else f": {source} has none"), file=stream)
    if max_frames >= 0:
        total = min(total, max_frames)
    start = store.next_frame
    started = time.monotonic()
    options = {"frames": synthetic_frames, "seed": synthetic_seed} if source == "synthetic" else bag_options
    store.save_source_options(options)
    store.save_sensor_xyz(sensor_xyz)
    lidar_xyz = [float(v) for v in sensor_xyz or (0.0, 0.0, 0.0)]
    overrides = {
        "player": {"source": source_key, "start": start, "max_frames": total - start,
                   "synthetic_frames": synthetic_frames, "synthetic_seed": synthetic_seed,
                   **{player_parameter(k): v for k, v in bag_options.items()}},
        "image_fusion": {"model_path": model, "sight.enabled": sensor_xyz is not None, "sight.sensor_xyz": lidar_xyz},
        "box_tracker": {"first_track_id": store.max_track_id + 1, "sight.sensor_xyz": lidar_xyz,
                        "independent_frames": not sequential, "scan_odometry": odometry},
        "label_recorder": {"out_dir": str(out), "source": source_key},
    }
    for node, params in (extra or {}).items():
        overrides.setdefault(node, {}).update(params)
    graph = load_graph(config or LAUNCH_DIR / "prelabel.yaml", overrides)
    refine = Refine(_node_config(graph, "ground_segmentation", GroundConfig), consensus, odometry or info.has_poses)
    if start >= total:
        print(f"prelabel: all {total} frames of {source} are already done in {out}", file=stream)
        refine.run(store, stream)
        return PrelabelResult(_unreadable_code(0, store, stream), total, len(store.done), 0, 0.0, store.summary())
    if start:
        print(f"prelabel: resuming at frame {start} ({len(store.done)} done)", file=stream)
    run = GraphRun(graph, out=stream, env=env, log_filter=None if verbose else _quiet_info)
    progress = Progress(out, total, len(store.done), stream)
    run.start()
    code = run.wait(on_poll=progress.update)
    progress.update(final=True)
    done_before = len(store.done)
    store = LabelStore(out)
    refine.run(store, stream)
    missing = [k for k in range(total) if not store.accounted(k)]
    if code == 0 and missing:
        print(f"prelabel: the graph ended with {len(missing)} frames unlabelled (first {missing[0]})", file=stream)
        code = 5
    code = _unreadable_code(code, store, stream)
    return PrelabelResult(code, total, len(store.done), len(store.done) - done_before, time.monotonic() - started,
                          store.summary())


def _node_config(graph, node_name: str, config_type: type):
    """``config_type`` as ``node_name`` of ``graph`` runs with it (its parameters in the graph
    file and the overrides)."""
    node = next((n for n in graph.nodes if n.name == node_name), None)
    try:
        return config_from_parameters(config_type, node.parameters if node else {})
    except ValueError as error:
        raise GraphError(f"{node_name}: {error}") from error


@dataclass(frozen=True)
class Refine:
    """What runs after the graph: the track consensus and backfill (unless ``consensus`` is
    off), then the labels bag, so that it shows what the label files now hold. The backfill
    segments the ground with ``ground``, the graph's ground_segmentation settings; it reads the
    source as the run did (the store's ``source`` and ``source_options``), and resizes boxes
    about their corner nearest the LiDAR, where the run put it (the store's ``sensor_xyz``)."""

    ground: GroundConfig
    consensus: bool = True
    world_frame: bool = True  # the tracker tracked in a world frame (the source's poses, or scan odometry)

    def run(self, store: LabelStore, stream) -> None:
        if self.consensus and store.corrected:
            print(f"prelabel: {store.root}'s labels hold a person's corrections (latte-ros import): the track "
                  f"consensus and backfill are not run again, as they would undo deletions", file=stream)
        elif self.consensus:
            self._consensus_and_backfill(store, stream)
        try:
            store.write_labels_bag()
        except (OSError, DatasetError) as error:
            print(f"prelabel: could not write {store.labels_bag_path}: {error} (the label files are complete)",
                  file=stream)

    def _consensus_and_backfill(self, store: LabelStore, stream) -> None:
        """Over every labelled frame (again after a resume: both start from what the tracker
        wrote, so the result is the same). The backfill reads the points of the frames it
        looks at from the source; a source that cannot be read then is reported, and the
        consensus is made alone."""
        if not store.done:
            return
        started = time.monotonic()
        wanted = needed_frames(store.by_frame())
        try:
            clouds = (points_at(open_dataset(store.source, **store.source_options), sorted(wanted))
                      if wanted else {})
        except DatasetError as error:
            print(f"prelabel: no backfill: {error}", file=stream)
            clouds = {}
        changed, added, dropped = refine_labels(
            store, ConsensusConfig(sensor_xy=store.sensor_xy, world_frame=self.world_frame),
            BackfillConfig().with_ground(self.ground),
            lambda frame: xyz_array(clouds[frame], np.float64) if frame in clouds else None)
        print(f"prelabel: track consensus and backfill: {changed} boxes took their track's class and size, "
              f"were added or dropped; {added} carried back before a track's first frame, {dropped} dropped "
              f"(tracks measured in one frame only, then by their own re-fits) "
              f"({time.monotonic() - started:.1f} s)", file=stream)


def _unreadable_code(code: int, store: LabelStore, stream) -> int:
    """``code``, or ``UNREADABLE_EXIT`` for a run whose only fault is frames it could not read."""
    if not store.unreadable:
        return code
    shown = list(store.unreadable.items())[:5]
    print(f"prelabel: {len(store.unreadable)} frames could not be read and have no labels "
          f"(listed in {store.progress_path}):", file=stream)
    for frame, reason in shown:
        print(f"  frame {frame}: {reason}", file=stream)
    return code or UNREADABLE_EXIT


def print_summary(result: PrelabelResult, out: Path, stream=None) -> None:
    stream = stream or sys.stdout
    s = result.summary
    classes = ", ".join(f"{k} {v}" for k, v in s["boxes_per_class"].items()) or "none"
    unreadable = f" ({s['unreadable']} unreadable)" if s.get("unreadable") else ""
    print(f"prelabel: {result.frames_done}/{result.frames_total} frames labelled{unreadable}, "
          f"{s['boxes']} boxes ({classes}), "
          f"{s['tracks']} tracks, {result.seconds:.1f} s"
          + (f" ({result.frames_this_run / result.seconds:.2f} frames/s this run, start-up included)"
             if result.seconds > 0 else ""), file=stream)
    print(f"prelabel: labels in {out / 'labels'}, bags in {out / 'bags'}", file=stream)


def main_prelabel(options) -> int:
    try:
        result = run_prelabel(options.source, options.out, options.config, options.model or "",
                              options.max_frames, verbose=options.verbose,
                              bag_options={option: getattr(options, option) for option in BAG_OPTIONS},
                              consensus=not options.per_frame, sensor_xyz=options.sensor_xyz,
                              scan_odometry=options.scan_odometry)
    except (DatasetError, GraphError, FileNotFoundError, ValueError) as error:
        print(f"latte-ros prelabel: {error}", file=sys.stderr)
        return 2
    print_summary(result, Path(options.out).resolve())
    if result.code == UNREADABLE_EXIT:
        print(f"latte-ros prelabel: every readable frame is labelled; {result.summary['unreadable']} "
              f"unreadable frames have none (code {UNREADABLE_EXIT})", file=sys.stderr)
    elif result.code:
        print(f"latte-ros prelabel: failed (code {result.code}); rerun the same command to resume", file=sys.stderr)
    return result.code
