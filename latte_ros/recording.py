"""The output folder of a pre-labelling run: labels per frame, progress, resumption.

Layout under ``root``::

    labels/jsonl/000042.jsonl          one file per frame (the source of truth), named by
                                       its index, or by the source's own name of the frame
                                       (a KITTI object split's id: 007347 for 007347.bin)
    labels/kitti_object/label_2/000042.txt   when a camera calibration is known
    labels/kitti_tracking/label_02/0000.txt  every frame of the run, rewritten as it grows
    labels/calib.txt                   the camera calibration the KITTI files were written with
    labels/kitti_object/calib/000042.txt   a frame's own, where it differs (an object split's
                                       frames come from drives calibrated each on its day)
    progress.json                      frames done (index -> stamp), frames unreadable
                                       (index -> why), highest track id
    frame_names.json                   index -> the source's name of each frame, where it has
                                       names (written once, before the first frame)
    source.json                        how the source was opened (a bag's topics), so that
                                       later steps (backfill, export) read it as the run did
    sight.json                         where the LiDAR is in the cloud's frame (null: a cloud
                                       merged from several), for the steps that resize boxes
    corrected.json                     a person's corrections were imported (what changed)
    bags/prelabel_000/ ...             one output bag per (resumed) run: the graph's topics
    bags/labels/                       the final labels (MarkerArray per frame), rewritten
                                       with the label files after the run

Every file is written atomically (temp file, fsync, rename) and a frame counts as done only
once its label files are on disk, so a run killed at any moment resumes after its last
complete frame without losing or duplicating one.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import replace
from pathlib import Path

from latte_ros.calibration import Calibration, CalibrationError, read_kitti_calib
from latte_ros.io_util import write_text_atomic
from latte_ros.labels import (LabelRecord, kitti_object_text, kitti_tracking_text, read_jsonl, write_jsonl)
from latte_ros.labels_bag import write_labels_bag

DEFAULT_OUT_DIR = "latte_out"  # the label recorder's out_dir when none is given
TRACKING_REWRITE_EVERY = 25  # frames; the per-frame JSON lines always hold everything


class LabelStore:
    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.jsonl_dir = self.root / "labels" / "jsonl"
        self.kitti_dir = self.root / "labels" / "kitti_object" / "label_2"
        self.tracking_path = self.root / "labels" / "kitti_tracking" / "label_02" / "0000.txt"
        self.progress_path = self.root / "progress.json"
        self.calib_path = self.root / "labels" / "calib.txt"
        self.done: dict[int, int] = {}
        self.unreadable: dict[int, str] = {}  # frames whose cloud could not be read: no labels, never lost
        self.max_track_id = 0
        self.calib: Calibration | None = None
        self.source = ""
        self.names_path = self.root / "frame_names.json"
        self.names: dict[int, str] = {}  # index -> the source's name of the frame, where it has one
        if self.names_path.is_file():
            self.names = self._load_names()
        self.source_options_path = self.root / "source.json"
        self.source_options: dict = self._load_source_options() if self.source_options_path.is_file() else {}
        self.sight_path = self.root / "sight.json"
        # the LiDAR in the cloud's frame (m); the origin unless the run said otherwise
        self.sensor_xyz: tuple[float, float, float] | None = (
            self._load_sensor_xyz() if self.sight_path.is_file() else (0.0, 0.0, 0.0))
        if self.progress_path.is_file():
            self._load_progress()
        self._saved_calib = ""
        if self.calib_path.is_file():
            self.calib = self._load_calib()
        self.frame_calibs: dict[int, Calibration | None] = {}  # a frame's own calibration (None: calib.txt's)
        self.records: dict[int, list[LabelRecord]] = {}
        self._tracking_text: dict[int, str] = {}  # frame -> its lines of the tracking file, as last written
        self._unsaved_tracking = 0

    def _load_progress(self) -> None:
        try:
            data = json.loads(self.progress_path.read_text())
            self.done = {int(k): int(v) for k, v in data.get("frames", {}).items()}
            self.unreadable = {int(k): str(v) for k, v in data.get("unreadable", {}).items()}
            self.max_track_id = int(data.get("max_track_id", 0))
            self.source = str(data.get("source", ""))
        except (ValueError, TypeError, AttributeError) as error:
            raise ValueError(f"{self.progress_path}: unreadable progress file ({error}); "
                             "remove it to start over") from error
        # a frame whose label file is missing is not done (the progress file may be newer)
        self.done = {k: v for k, v in self.done.items() if (self.jsonl_dir / f"{self.stem(k)}.jsonl").is_file()}

    def stem(self, frame: int) -> str:
        """The name of frame ``frame``'s label files."""
        return self.names.get(frame, f"{frame:06d}")

    def name_frames(self, names: list[str]) -> None:
        """Name the label files after the source's frames (a KITTI object split's ids, so
        that ``label_2/007347.txt`` goes with ``velodyne/007347.bin``); a run begun without
        names keeps its index names."""
        named = dict(enumerate(names))
        if named != self.names and (self.names or not self.done):
            self.names = named
            write_text_atomic(self.names_path, json.dumps({str(k): v for k, v in named.items()}, indent=0) + "\n")

    @property
    def corrected_path(self) -> Path:
        return self.root / "corrected.json"

    @property
    def corrected(self) -> bool:
        """A person's corrections were imported: the labels are no longer the machine's alone."""
        return self.corrected_path.is_file()

    def mark_corrected(self, info: dict) -> None:
        """Record an import of corrections (``info``: from where, what changed) and the track
        ids it added, so that a resumed run numbers new tracks after them."""
        self.max_track_id = max([self.max_track_id] + [r.track_id for r in self.all_records()])
        self._write_progress()
        history = json.loads(self.corrected_path.read_text()) if self.corrected else []
        write_text_atomic(self.corrected_path, json.dumps(history + [info], indent=1) + "\n")

    def save_source_options(self, options: dict) -> None:
        """How the run opens its source (``open_dataset`` options: a bag's topics, the synthetic
        scene's frames and seed)."""
        if options != self.source_options:
            self.source_options = dict(options)
            write_text_atomic(self.source_options_path, json.dumps(self.source_options, indent=1) + "\n")

    def save_sensor_xyz(self, sensor_xyz: tuple[float, float, float] | None) -> None:
        """Where the run put the LiDAR in the cloud's frame (m; None: no one line of sight)."""
        xyz = None if sensor_xyz is None else tuple(float(v) for v in sensor_xyz)
        if xyz != self.sensor_xyz or not self.sight_path.is_file():
            self.sensor_xyz = xyz
            write_text_atomic(self.sight_path, json.dumps({"sensor_xyz": None if xyz is None else list(xyz)}) + "\n")

    @property
    def sensor_xy(self) -> tuple[float, float]:
        """The LiDAR's BEV position (m), about which a box is resized at its nearest corner
        (the origin for a merged cloud: no better guess)."""
        return (0.0, 0.0) if self.sensor_xyz is None else (self.sensor_xyz[0], self.sensor_xyz[1])

    def _load_sensor_xyz(self) -> tuple[float, float, float] | None:
        try:
            value = json.loads(self.sight_path.read_text())["sensor_xyz"]
            if value is None:
                return None
            xyz = tuple(float(v) for v in value)
            if len(xyz) != 3:
                raise ValueError(f"{len(xyz)} coordinates")
            return xyz
        except (ValueError, TypeError, KeyError) as error:
            raise ValueError(f"{self.sight_path}: expected {{\"sensor_xyz\": [x, y, z] or null}} ({error}); "
                             "remove it to start over") from error

    def _load_source_options(self) -> dict:
        try:
            options = json.loads(self.source_options_path.read_text())
        except ValueError as error:
            raise ValueError(f"{self.source_options_path}: unreadable ({error}); remove it to start over") from error
        if not isinstance(options, dict):
            raise ValueError(f"{self.source_options_path}: expected a mapping of options, got {options!r}")
        return options

    def _load_names(self) -> dict[int, str]:
        try:
            return {int(k): str(v) for k, v in json.loads(self.names_path.read_text()).items()}
        except (ValueError, TypeError, AttributeError) as error:
            raise ValueError(f"{self.names_path}: unreadable frame names ({error}); remove it to start over") from error

    def _load_calib(self) -> Calibration | None:
        self._saved_calib = self.calib_path.read_text()
        return _read_calib(self.calib_path)

    def _save_calib(self) -> None:
        text = _calib_text(self.calib)
        if text != self._saved_calib:
            write_text_atomic(self.calib_path, text)
            self._saved_calib = text

    def _frame_calib(self, frame: int) -> Calibration | None:
        """The calibration frame ``frame``'s KITTI files are in: its own where it was saved."""
        if frame not in self.frame_calibs:  # looked for once: the tracking file asks for every frame
            path = self._own_calib_path(frame)
            self.frame_calibs[frame] = _read_calib(path) if path.is_file() else None
        return self.frame_calibs[frame] or self.calib

    def _own_calib_path(self, frame: int) -> Path:
        """Where a frame whose calibration is not calib.txt's keeps its own."""
        return self.kitti_dir.parent / "calib" / f"{self.stem(frame)}.txt"

    @property
    def next_frame(self) -> int:
        return max([*self.done, *self.unreadable], default=-1) + 1

    def accounted(self, frame: int) -> bool:
        """True when ``frame`` is labelled or recorded as unreadable."""
        return frame in self.done or frame in self.unreadable

    def bag_path(self) -> Path:
        """A new output bag for this run (resumed runs do not touch earlier bags)."""
        bags = self.root / "bags"
        bags.mkdir(parents=True, exist_ok=True)
        index = len(list(bags.glob("prelabel_*")))
        return bags / f"prelabel_{index:03d}"

    def write_frame(self, frame: int, stamp_ns: int, records: list[LabelRecord],
                    calib: Calibration | None = None) -> None:
        """Write one frame's labels (``calib``: its camera's, for the KITTI files; the first
        one known is the run's); the frame is done when this returns."""
        records = [replace(r, frame=frame) for r in records if r.box is not None]
        self.calib = self.calib or calib
        if calib is not None and not calib.same_camera(self.calib):
            write_text_atomic(self._own_calib_path(frame), _calib_text(calib))
            self.frame_calibs[frame] = calib
        self.write_label_files(frame, records)
        self.done[frame] = stamp_ns
        self.max_track_id = max([self.max_track_id] + [r.track_id for r in records])
        self._unsaved_tracking += 1
        if self._unsaved_tracking >= TRACKING_REWRITE_EVERY:
            self.write_tracking()
        self._write_progress()

    def write_label_files(self, frame: int, records: list[LabelRecord]) -> None:
        write_jsonl(self.jsonl_dir / f"{self.stem(frame)}.jsonl", records)
        if self.calib is not None:
            self._save_calib()
            write_text_atomic(self.kitti_dir / f"{self.stem(frame)}.txt",
                              kitti_object_text(records, self._frame_calib(frame), True))
        self.records[frame] = records
        self._tracking_text.pop(frame, None)

    @property
    def labels_bag_path(self) -> Path:
        return self.root / "bags" / "labels"

    def write_labels_bag(self) -> Path | None:
        """(Re)write ``bags/labels``: every done frame's labels as they are in the files now."""
        if not self.done:
            return None
        return write_labels_bag(self.labels_bag_path, self.by_frame(), self.done)

    def write_unreadable(self, frame: int, reason: str) -> None:
        """Record that ``frame`` could not be read, and why; it then counts as accounted for."""
        self.unreadable[frame] = reason
        self._write_progress()

    def _write_progress(self) -> None:
        data = {"source": self.source, "frames": {str(k): v for k, v in sorted(self.done.items())},
                "unreadable": {str(k): v for k, v in sorted(self.unreadable.items())},
                "last_frame": self.next_frame - 1, "max_track_id": self.max_track_id}
        write_text_atomic(self.progress_path, json.dumps(data) + "\n")  # no indent: the C encoder, 5x faster

    def all_records(self) -> list[LabelRecord]:
        return [r for frame in sorted(self.done) for r in self.frame_records(frame)]

    def frame_records(self, frame: int) -> list[LabelRecord]:
        """The labels written for a done frame (read from its file once)."""
        if frame not in self.records:
            self.records[frame] = read_jsonl(self.jsonl_dir / f"{self.stem(frame)}.jsonl")
        return self.records[frame]

    def by_frame(self) -> dict[int, list[LabelRecord]]:
        """Every done frame's labels, by frame index (read from the files once)."""
        self.all_records()
        return {frame: self.records[frame] for frame in self.done}

    def write_tracking(self) -> None:
        """Rewrite the KITTI tracking file; each frame's lines are formatted once (a long run
        rewrites it every ``TRACKING_REWRITE_EVERY`` frames: formatting every line each time
        made a frame's write grow with the run, 91 ms at 2000 frames)."""
        if self.calib is not None and self.done:
            by_frame = self.by_frame()
            for frame in by_frame.keys() - self._tracking_text.keys():  # each frame in its own camera
                self._tracking_text[frame] = kitti_tracking_text(by_frame[frame], self._frame_calib(frame), True)
            write_text_atomic(self.tracking_path, "".join(self._tracking_text[frame] for frame in sorted(by_frame)))
        self._unsaved_tracking = 0

    def summary(self) -> dict:
        records = self.all_records()
        return {"frames": len(self.done), "unreadable": len(self.unreadable), "boxes": len(records),
                "boxes_per_class": dict(sorted(Counter(r.cls for r in records).items())),
                "tracks": len({r.track_id for r in records if r.track_id >= 0})}


def _calib_text(calib: Calibration) -> str:
    text = calib.to_kitti_text()
    if calib.image_size is not None:
        text += "image_size: {} {}\n".format(*calib.image_size)
    return text


def _read_calib(path: Path) -> Calibration:
    """A calibration as ``_calib_text`` wrote it."""
    try:
        calib = read_kitti_calib(path)
    except CalibrationError as error:
        raise ValueError(f"{path}: {error}; remove it to start over") from error
    words = next((line.split() for line in path.read_text().splitlines() if line.startswith("image_size:")), [])
    return calib.with_image_size(int(words[1]), int(words[2])) if len(words) == 3 else calib
