"""A run's labels as SUSTechPOINTS scenes, so that a person corrects the pre-labels there.

Layout of a scene (what SUSTechPOINTS' ``scene_reader`` lists)::

    SCENE/lidar/000042.pcd             the frame's cloud (x, y, z, intensity; LiDAR frame)
    SCENE/label/000042.json            [{"obj_id", "obj_type", "psr": {"position", "scale", "rotation"}}]
    SCENE/camera/front/000042.jpg      the frame's image, when it has one
    SCENE/calib/camera/front.json      {"extrinsic": 4x4 LiDAR -> camera, "intrinsic": 3x3}

A box's ``position`` is its centre in the LiDAR frame (m), ``scale`` its length (x), width (y)
and height (z), ``rotation.z`` its yaw about the LiDAR's z axis, 0 along +x, counter-clockwise:
the tool's own convention (its KITTI converter writes ``rotation.z = -pi/2 - rotation_y``),
which is the LiDAR-frame box this package keeps. ``obj_id`` is the track id. A source of
unrelated snapshots (a KITTI object split, each frame calibrated on its own day) becomes one
scene per frame, as the tool keeps one camera calibration per scene.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from latte_ros.calibration import Calibration
from latte_ros.io_util import write_bytes_atomic, write_text_atomic
from latte_ros.labels import LabelRecord
from latte_ros.pcd import pcd_bytes
from latte_ros.recording import LabelStore

CAMERA = "front"


class ExportError(ValueError):
    """An export that would lose something (a person's corrections) or has nothing to export."""


@dataclass
class ExportResult:
    scenes: list[str] = field(default_factory=list)
    frames: int = 0
    boxes: int = 0
    without_image: list[int] = field(default_factory=list)
    skipped: dict[int, str] = field(default_factory=dict)  # frame -> why it has no files (unreadable)
    other_calibration: list[int] = field(default_factory=list)  # frames of a scene calibrated otherwise


def sustech_object(record: LabelRecord) -> dict:
    """One box as a SUSTechPOINTS label object."""
    box = record.box
    return {"obj_id": str(record.track_id) if record.track_id >= 0 else "", "obj_type": record.cls,
            "psr": {"position": dict(zip("xyz", map(float, box.center))),
                    "scale": dict(zip("xyz", map(float, box.size))),
                    "rotation": {"x": 0.0, "y": 0.0, "z": float(box.yaw)}}}


def sustech_camera_calib(calib: Calibration) -> dict:
    """A camera's calibration as SUSTechPOINTS projects with it: pixel ~ intrinsic @
    (extrinsic @ point)[:3]. A projection P with an offset column (KITTI's P2: camera 2 beside
    the rectified reference camera) has the offset moved into the extrinsic."""
    offset = np.eye(4)
    offset[:3, 3] = np.linalg.solve(calib.K, calib.P[:, 3])
    return {"extrinsic": (offset @ calib.T_cam_from_lidar).ravel().tolist(), "intrinsic": calib.K.ravel().tolist()}


def _jpeg(image_rgb: np.ndarray) -> bytes:
    import cv2  # only an export with images needs it

    ok, data = cv2.imencode(".jpg", np.ascontiguousarray(image_rgb[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 95])
    if not ok:
        raise ExportError(f"cannot encode a {image_rgb.shape} image as JPEG")
    return data.tobytes()


def _refuse_overwriting_labels(scene_dir: Path) -> None:
    existing = sorted((scene_dir / "label").glob("*.json"))
    if existing:
        raise ExportError(f"{scene_dir / 'label'} already holds {len(existing)} label files, which may hold "
                          f"corrections made in SUSTechPOINTS: export to another folder, or pass --force")


@dataclass(frozen=True)
class SceneLayout:
    """Which frames go to which scene: every ``every``-th done frame (the tool's habit is to
    annotate 2 of a 10 Hz LiDAR's frames a second), ``scene_frames`` of them a scene (0: all
    in one); a source of unrelated snapshots has a scene per frame."""

    scene: str
    every: int = 1
    scene_frames: int = 0

    def scenes(self, store: LabelStore, sequential: bool) -> dict[int, str]:
        """Frame index -> its scene, for the frames exported."""
        if self.every < 1 or self.scene_frames < 0:
            raise ExportError(f"every ({self.every}) must be >= 1 and scene_frames ({self.scene_frames}) >= 0")
        frames = sorted(store.done)[::self.every]
        if not sequential:
            return {k: f"{self.scene}_{store.stem(k)}" for k in frames}
        if not self.scene_frames:
            return {k: self.scene for k in frames}
        return {k: f"{self.scene}_{n // self.scene_frames:03d}" for n, k in enumerate(frames)}


def export_sustechpoints(store: LabelStore, dataset, target: str | Path, scene: str | SceneLayout,
                         sequential: bool = True, force: bool = False) -> ExportResult:
    """The done frames of ``store`` (``SceneLayout``: which, in which scenes) with their
    clouds, images and camera from ``dataset`` (the run's source) under ``target``: one scene,
    or for a source of unrelated snapshots (``sequential`` false) one per frame,
    ``scene_<frame name>``. Each file is written atomically; label files already there are
    not overwritten unless ``force``."""
    if not store.done:
        raise ExportError(f"{store.root} has no labelled frame to export")
    target = Path(target)
    layout = scene if isinstance(scene, SceneLayout) else SceneLayout(scene)
    scene_of = layout.scenes(store, sequential)
    if not force:
        for name in sorted(set(scene_of.values())):
            _refuse_overwriting_labels(target / name)
    labels = store.by_frame()
    result = ExportResult(skipped={k: why for k, why in store.unreadable.items()})
    scene_calibs: dict[str, Calibration] = {}
    remaining = set(scene_of)
    for frame in dataset:
        if frame.index not in remaining:
            continue
        remaining.discard(frame.index)
        if frame.error:
            result.skipped[frame.index] = frame.error
            continue
        stem, name = store.stem(frame.index), scene_of[frame.index]
        scene_dir = target / name
        if name not in result.scenes:
            result.scenes.append(name)
        records = [r for r in labels[frame.index] if r.box is not None]
        write_bytes_atomic(scene_dir / "lidar" / f"{stem}.pcd", pcd_bytes(frame.points))
        if frame.image is not None:
            write_bytes_atomic(scene_dir / "camera" / CAMERA / f"{stem}.jpg", _jpeg(frame.image))
        else:
            result.without_image.append(frame.index)
        if frame.calib is not None:
            if name not in scene_calibs:
                scene_calibs[name] = frame.calib
                write_text_atomic(scene_dir / "calib" / "camera" / f"{CAMERA}.json",
                                  json.dumps(sustech_camera_calib(frame.calib)) + "\n")
            elif not frame.calib.same_camera(scene_calibs[name]):
                result.other_calibration.append(frame.index)
        write_text_atomic(scene_dir / "label" / f"{stem}.json", json.dumps([sustech_object(r) for r in records]))
        result.frames += 1
        result.boxes += len(records)
        if not remaining:
            break
    for index in sorted(remaining):
        result.skipped[index] = "the source has no such frame (it is shorter than when it was labelled)"
    return result


def export_run(out: str | Path, target: str | Path, scene: str = "", force: bool = False, every: int = 1,
               scene_frames: int = 0) -> ExportResult:
    """``latte-ros export OUT --to TARGET``: the labels of a ``prelabel`` output folder, with
    the source it was run on, read as the run read it (``source.json``)."""
    from latte_ros.datasets import DatasetError, is_sequence, open_dataset

    out = Path(out)
    store = LabelStore(out)
    if not store.source:
        raise ExportError(f"{out} is not the output of latte-ros prelabel (no progress.json naming its source)")
    try:
        dataset = open_dataset(store.source, **store.source_options)
    except DatasetError as error:
        raise ExportError(f"cannot read the source the labels were made from: {error}") from error
    layout = SceneLayout(scene or default_scene(store), every, scene_frames)
    return export_sustechpoints(store, dataset, target, layout, sequential=is_sequence(dataset), force=force)


def default_scene(store: LabelStore) -> str:
    """A run's scene name: its source's (the bag's or the folder's name)."""
    return Path(store.source).stem if store.source != "synthetic" else "synthetic"
