"""The pre-labelling product end to end: a synthetic sequence written as a bag, pre-labelled
through the separate-process graph; the same labels as the in-process pipeline; a node
killed mid-run fails the run loudly and a rerun resumes without losing or duplicating frames."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from latte_ros.datasets.bag import Bag
from latte_ros.datasets.bag_writer import write_bag
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.evaluation_fusion import evaluate_boxes
from latte_ros.labels import read_jsonl, read_kitti_object_labels
from latte_ros.labels_bag import read_labels_bag
from latte_ros.msgs_util.pointcloud2 import xyz_array
from latte_ros.pipeline import PipelineConfig, PrelabelPipeline
from latte_ros.prelabel import UNREADABLE_EXIT, run_prelabel
from latte_ros.recording import LabelStore
from latte_ros.segmentation import open_model
from latte_ros.track_backfill import backfill, without_backfill
from latte_ros.track_consensus import apply_consensus, online

CONFIG = SyntheticConfig(frames=6, seed=7)


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory) -> Path:
    return write_bag(Synthetic(CONFIG), tmp_path_factory.mktemp("bag") / "synthetic.mcap", "mcap")


def _env(domain_id: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id))


def test_prelabel_bag_through_the_graph_matches_in_process(tmp_path, synthetic_bag, domain_id):
    out = tmp_path / "out"
    log = io.StringIO()
    result = run_prelabel(str(synthetic_bag), out, model="synthetic", stream=log, env=_env(domain_id))
    assert result.code == 0, log.getvalue()
    assert result.frames_done == CONFIG.frames and result.summary["boxes"] > 10
    store = LabelStore(out)
    graph_labels = {k: read_jsonl(out / "labels" / "jsonl" / f"{k:06d}.jsonl") for k in range(CONFIG.frames)}
    assert (out / "labels" / "kitti_object" / "label_2" / "000005.txt").is_file()
    assert (out / "labels" / "kitti_tracking" / "label_02" / "0000.txt").is_file(), log.getvalue()
    assert store.summary()["tracks"] >= 3

    pipeline = PrelabelPipeline(open_model("synthetic"))
    frames = list(Bag(synthetic_bag))
    in_process = {frame.index: pipeline.run_frame(frame) for frame in frames}
    # the graph's per-frame boxes (kept in each label's extra) are the pipeline's, and so are
    # the track consensus and backfill the run applied to them
    per_frame = {k: [online(r) for r in records] for k, records in without_backfill(graph_labels).items()}
    points = {f.index: xyz_array(f.points, np.float64) for f in frames}
    refined = backfill(apply_consensus(in_process), lambda k: points[k][np.all(np.isfinite(points[k]), axis=1)])
    kept = {r.track_id for records in refined.values() for r in records}  # the consensus drops one-frame tracks
    in_process_kept = {k: [r for r in records if r.track_id in kept] for k, records in in_process.items()}
    for expected, written in ((in_process_kept, per_frame), (refined, graph_labels)):
        for index in in_process:
            _assert_same_boxes(expected[index], written[index], index)
    tracks: dict[int, set] = {}
    for records in graph_labels.values():
        for r in records:
            tracks.setdefault(r.track_id, set()).add((r.cls, tuple(np.round(r.box.size, 4))))
    assert all(len(shapes) == 1 for shapes in tracks.values()), tracks  # one class and size per track
    assert any("online" in r.extra for records in graph_labels.values() for r in records)
    assert "track consensus and backfill" in log.getvalue()

    report = evaluate_boxes(Synthetic(CONFIG), graph_labels, "prelabel")
    assert report["overall"]["recall"] > 0.3 and report["overall"]["precision"] > 0.2   # see the closing notes

    assert "did not stop" not in log.getvalue(), log.getvalue()   # a recorder cut short leaves its bag unfinished
    bags = sorted((out / "bags").glob("prelabel_*"))
    assert all((bag / "metadata.yaml").is_file() for bag in bags), log.getvalue()  # the recorder closed it
    with AnyReader(bags) as reader:
        topics = {c.topic for c in reader.connections}
        counts = {t: sum(1 for c in reader.connections if c.topic == t for _ in reader.messages([c]))
                  for t in ("/latte/points/labeled", "/latte/tracker/boxes")}
    assert {"/latte/points", "/latte/points/labeled", "/latte/tracker/boxes", "/latte/fusion/overlay"} <= topics
    assert counts["/latte/points/labeled"] == CONFIG.frames
    # the labels bag shows what the label files hold (after the consensus and backfill), at the
    # stamps of the recorded clouds
    final = read_labels_bag(out / "bags" / "labels")
    assert list(final) == [store.done[k] for k in range(CONFIG.frames)]
    for index, stamp in enumerate(final):
        _assert_same_boxes(graph_labels[index], final[stamp], index)
    assert any(r.source == "backfill" for records in final.values() for r in records) == \
        any(r.source == "backfill" for records in graph_labels.values() for r in records)


def _assert_same_boxes(expected: list, written: list, frame: int) -> None:
    ours, theirs = (sorted(records, key=lambda r: r.track_id) for records in (expected, written))
    assert [(r.track_id, r.cls) for r in ours] == [(r.track_id, r.cls) for r in theirs], frame
    for a, b in zip(ours, theirs):
        np.testing.assert_allclose(a.box.center, b.box.center, atol=1e-4)
        np.testing.assert_allclose(a.box.size, b.box.size, atol=1e-4)


def _pids_of(executable: str, domain_id: int) -> list[int]:
    """Processes running ``executable`` with our ROS_DOMAIN_ID (no other test's)."""
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().split(b"\0")
            environ = (proc / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if any(executable.encode() in part for part in cmdline[:2]) and f"ROS_DOMAIN_ID={domain_id}".encode() in environ:
            pids.append(int(proc.name))
    return pids


def test_killed_node_fails_the_run_and_a_rerun_resumes(tmp_path, synthetic_bag, domain_id):
    out = tmp_path / "out"
    command = [str(Path(sys.executable).parent / "latte-ros"), "prelabel", str(synthetic_bag), "--out", str(out),
               "--model", "synthetic"]
    run = subprocess.Popen(command, env=_env(domain_id), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    progress = out / "progress.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if progress.is_file() and len(json.loads(progress.read_text())["frames"]) >= 2:
            break
        time.sleep(0.1)
    else:
        run.kill()
        pytest.fail("no progress: " + run.communicate()[0])
    victims = _pids_of("latte-ros-box-tracker", domain_id)
    assert victims, "box_tracker process not found"
    for pid in victims:
        os.kill(pid, signal.SIGKILL)
    output, _ = run.communicate(timeout=120)
    assert run.returncode != 0, output
    assert "box_tracker" in output and "rerun the same command to resume" in output
    done_before = set(json.loads(progress.read_text())["frames"])
    assert 2 <= len(done_before) < CONFIG.frames, "the kill came too late to test resumption"
    first_ids = {r.track_id for k in done_before for r in read_jsonl(out / "labels" / "jsonl" / f"{int(k):06d}.jsonl")}

    log = io.StringIO()
    result = run_prelabel(str(synthetic_bag), out, model="synthetic", stream=log, env=_env(domain_id))
    assert result.code == 0, log.getvalue()
    assert "resuming at frame" in log.getvalue()
    frames = json.loads(progress.read_text())["frames"]
    assert sorted(map(int, frames)) == list(range(CONFIG.frames))           # none lost
    files = sorted((out / "labels" / "jsonl").glob("*.jsonl"))
    assert [f.name for f in files] == [f"{k:06d}.jsonl" for k in range(CONFIG.frames)]  # none twice
    later_ids = {r.track_id for k in range(len(done_before), CONFIG.frames)
                 for r in read_jsonl(out / "labels" / "jsonl" / f"{k:06d}.jsonl")}
    assert not later_ids & first_ids or not first_ids  # ids of the resumed run do not collide
    assert len(sorted((out / "bags").glob("prelabel_*"))) == 2
    assert len(read_labels_bag(out / "bags" / "labels")) == CONFIG.frames  # both runs' frames


def test_prelabel_records_an_unreadable_frame_and_labels_the_rest(tmp_path, synthetic_bag, domain_id):
    """A malformed cloud mid-bag: before, the player stopped there and every rerun stopped
    there again, so the frames after it could never be labelled."""
    from conftest import cut_cloud, rewrite_bag

    broken = tmp_path / "broken"
    rewrite_bag(synthetic_bag, broken, cut_cloud(2))
    out, log = tmp_path / "out", io.StringIO()
    result = run_prelabel(str(broken), out, model="synthetic", stream=log, env=_env(domain_id))
    assert result.code == UNREADABLE_EXIT, log.getvalue()
    progress = json.loads((out / "progress.json").read_text())
    assert sorted(map(int, progress["frames"])) == [k for k in range(CONFIG.frames) if k != 2]
    assert list(progress["unreadable"]) == ["2"] and "message 2" in progress["unreadable"]["2"]
    assert not (out / "labels" / "jsonl" / "000002.jsonl").exists()
    assert read_jsonl(out / "labels" / "jsonl" / f"{CONFIG.frames - 1:06d}.jsonl")  # labelled after it
    assert "could not be read" in log.getvalue() and result.summary["unreadable"] == 1
    again = run_prelabel(str(broken), out, model="synthetic", stream=io.StringIO(), env=_env(domain_id))
    assert again.code == UNREADABLE_EXIT and again.frames_this_run == 0  # nothing redone, still reported


def _boxes_differ(ours, theirs) -> str | None:
    """How two frames' boxes differ (track ids, classes or centres), or None if they do not."""
    ours, theirs = sorted(ours, key=lambda r: r.track_id), sorted(theirs, key=lambda r: r.track_id)
    if [(r.track_id, r.cls) for r in ours] != [(r.track_id, r.cls) for r in theirs]:
        return f"tracks {[(r.track_id, r.cls) for r in ours]} != {[(r.track_id, r.cls) for r in theirs]}"
    moved = [(a.track_id, a.box.center.round(3).tolist(), b.box.center.round(3).tolist())
             for a, b in zip(ours, theirs) if not np.allclose(a.box.center, b.box.center, atol=1e-4)]
    return f"centres (track, pipeline's, graph's) {moved}" if moved else None


def _graph_differs(pipeline: PrelabelPipeline, frames, out: Path) -> str | None:
    """The first frame where ``pipeline``'s boxes differ from those the graph's tracker wrote
    to ``out`` (before the consensus, which drops one-frame tracks, and the backfill), or None."""
    graph = [[online(r) for r in read_jsonl(out / "labels" / "jsonl" / f"{k:06d}.jsonl") if r.source != "backfill"]
             for k in range(len(frames))]
    kept = {r.track_id for records in graph for r in records}
    for k, (frame, theirs) in enumerate(zip(frames, graph)):
        difference = _boxes_differ([r for r in pipeline.run_frame(frame) if r.track_id in kept], theirs)
        if difference:
            return f"frame {k}: {difference}"
    return None


def test_prelabel_tracks_a_driving_ego_in_the_world_frame_of_its_bag(tmp_path, domain_id):
    """A bag whose /tf holds odom -> LiDAR: the player publishes each frame's pose, the
    tracker tracks in odom, and the graph's labels are the in-process pipeline's with those
    poses (not the ones it gives without them: from frame 4 on they differ in this scene)."""
    from dataclasses import replace as replace_frame

    drive = SyntheticConfig(frames=8, seed=7, ego_speed_mps=8.0, ego_yaw_rate_dps=10.0)
    bag_path = write_bag(Synthetic(drive), tmp_path / "drive.mcap", "mcap")
    out, log = tmp_path / "out", io.StringIO()
    result = run_prelabel(str(bag_path), out, model="synthetic", stream=log, env=_env(domain_id))
    assert result.code == 0, log.getvalue()
    assert "scan odometry" not in log.getvalue()
    frames = list(Bag(bag_path))
    assert all("T_world_from_lidar" in f.extra for f in frames)
    difference = _graph_differs(PrelabelPipeline(open_model("synthetic")), frames, out)
    assert difference is None, f"{difference}\n{log.getvalue()}"
    assert _graph_differs(PrelabelPipeline(open_model("synthetic")), [replace_frame(f, extra={}) for f in frames], out)


def test_prelabel_finds_the_poses_of_a_bag_without_odometry_from_its_scans(tmp_path, domain_id):
    """The same drive in a bag without /tf odometry: the tracker's world frame comes from the
    scans (scan odometry, on by default for a source without poses), and the graph's labels
    are the in-process pipeline's with scan odometry, not those of the sensor frame."""
    from dataclasses import replace as replace_frame

    drive = SyntheticConfig(frames=8, seed=7, ego_speed_mps=8.0, ego_yaw_rate_dps=10.0)
    bag_path = write_bag((replace_frame(f, extra={}) for f in Synthetic(drive)), tmp_path / "drive.mcap", "mcap")
    out, log = tmp_path / "out", io.StringIO()
    result = run_prelabel(str(bag_path), out, model="synthetic", stream=log, env=_env(domain_id))
    assert result.code == 0, log.getvalue()
    assert "scan odometry" in log.getvalue()
    frames = list(Bag(bag_path))
    assert not any("T_world_from_lidar" in f.extra for f in frames)
    scanned = PrelabelPipeline(open_model("synthetic"), PipelineConfig(scan_odometry=True))
    difference = _graph_differs(scanned, frames, out)
    assert difference is None, f"{difference}\n{log.getvalue()}"
    assert _graph_differs(PrelabelPipeline(open_model("synthetic")), frames, out)


def test_prelabel_real_kitti_raw_through_the_graph(tmp_path, domain_id):
    """Real 120k-point scans and 1242x375 images through the default DDS profile."""
    from conftest import shared_path

    raw = shared_path("kitti_raw_2011_09_26")
    log = io.StringIO()
    result = run_prelabel(str(raw), tmp_path / "out", max_frames=3, stream=log, env=_env(domain_id))
    assert result.code == 0 and result.frames_done == 3, log.getvalue()
    assert "poses come from its scans" in log.getvalue()  # the drive has no OXTS here
    assert (tmp_path / "out" / "labels" / "kitti_object" / "label_2" / "000002.txt").is_file()


def test_prelabel_labels_each_real_kitti_object_frame_alone(tmp_path, domain_id, yolox):
    """The KITTI object split's frames are unrelated snapshots. Labelled as a sequence, the
    tracker held back every box of fewer than 100 points for a second sighting and the
    consensus dropped the one left: 0 boxes in 3 frames, where the image model proposes 5.
    And the labels of 007347.bin were written to label_2/000002.txt."""
    from conftest import MODELS, shared_path
    from latte_ros.datasets.kitti import KittiObject
    from latte_ros.evaluation_fusion import counted_gt, match
    from latte_ros.geometry import image_box_area, image_box_intersection
    from latte_ros.tracking import TrackerConfig

    root = shared_path("kitti_object")
    log = io.StringIO()
    result = run_prelabel(str(root), tmp_path / "out", model=str(MODELS / "yolox_nano" / "yolox_nano.onnx"),
                          stream=log, env=_env(domain_id))
    assert result.code == 0 and result.frames_done == 3, log.getvalue()
    assert "unrelated snapshots" in log.getvalue()
    # the files are named after the split's frames, not their order in it
    ids = ["000000", "000001", "007347"]
    assert sorted(p.stem for p in (tmp_path / "out" / "labels" / "kitti_object" / "label_2").glob("*.txt")) == ids
    labels = [read_jsonl(tmp_path / "out" / "labels" / "jsonl" / f"{name}.jsonl") for name in ids]
    ids = [r.track_id for frame in labels for r in frame]
    assert len(ids) >= 5 and len(set(ids)) == len(ids)  # no track spans two scenes
    frame = KittiObject(root)[2]
    points = xyz_array(frame.points, np.float64)
    gt, _ = counted_gt(frame, points)
    cars = [r for r in gt if r.cls == "Car"]
    pairs = match(cars, labels[2])
    assert len(cars) == 2 and len(pairs) == 2 and min(iou for _, _, iou in pairs) > 0.6, log.getvalue()
    # 000001 is of another drive, with its own calibration. The graph fused it with the latest
    # camera info, a frame in flight's (its truck 0.5 m off), and wrote its KITTI label in
    # frame 0's camera (the truck's bottom 0.76 m off in height)
    frame = KittiObject(root)[1]
    alone = PrelabelPipeline(open_model(str(MODELS / "yolox_nano" / "yolox_nano.onnx")),
                             PipelineConfig(tracker=TrackerConfig(independent_frames=True))).run_frame(frame)
    pairs = match(_in_view(labels[1], frame), _in_view(alone, frame))
    assert len(_in_view(alone, frame)) == 1 and len(pairs) == 1 and pairs[0][2] > 0.95
    assert len(alone) == len(labels[1])  # and the LiDAR's vehicles outside the camera's view
    assert (tmp_path / "out" / "labels" / "kitti_object" / "calib" / "000001.txt").is_file()
    written = read_kitti_object_labels(tmp_path / "out" / "labels" / "kitti_object" / "label_2" / "000001.txt",
                                       frame.calib)
    truck = next(r for r in frame.gt if r.cls == "Truck")
    [seen] = _in_view(written, frame)
    bottom = [r.box.center[2] - 0.5 * r.box.size[2] for r in (seen, truck)]
    shared = image_box_intersection(seen.bbox_2d, truck.bbox_2d)
    assert abs(bottom[0] - bottom[1]) < 0.4, (bottom, seen.box)
    assert shared / (image_box_area(seen.bbox_2d) + image_box_area(truck.bbox_2d) - shared) > 0.8


def test_prelabel_goes_on_past_a_wrong_calibration_and_a_missing_last_image(tmp_path, domain_id, yolox):
    """One wrong calibration file stopped the player, and every rerun stopped there again; a
    last frame without its image waited for it until the player gave up (exit 4)."""
    import shutil

    from conftest import MODELS, shared_path
    from latte_ros.datasets.kitti import KittiObject

    root = tmp_path / "kitti"
    shutil.copytree(shared_path("kitti_object", "training"), root / "training")
    (root / "training" / "calib" / "000001.txt").write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    (root / "training" / "image_2" / "007347.png").unlink()
    log = io.StringIO()
    result = run_prelabel(str(root), tmp_path / "out", model=str(MODELS / "yolox_nano" / "yolox_nano.onnx"),
                          stream=log, env=_env(domain_id))
    assert result.code == UNREADABLE_EXIT and result.frames_done == 2, log.getvalue()
    store = LabelStore(tmp_path / "out")
    assert sorted(store.done) == [0, 2] and "000001.txt" in store.unreadable[1] and "P2" in store.unreadable[1]
    assert [r.cls for r in _in_view(store.by_frame()[0], KittiObject(root)[0])] == ["Pedestrian"]


def _in_view(records: list, frame) -> list:
    """The boxes whose centre the frame's camera sees (the rest: the LiDAR's own proposals)."""
    from latte_ros.fusion import project

    height, width = frame.image.shape[:2]
    return [r for r in records if project(np.array([r.box.center]), frame.calib, width, height).visible[0]]


def test_pipeline_goes_on_through_empty_and_nan_clouds():
    from dataclasses import replace

    dataset = Synthetic(SyntheticConfig(frames=4, seed=7))
    pipeline = PrelabelPipeline(open_model("synthetic"))
    pipeline.run_frame(dataset[0])
    first = dataset[1]
    assert pipeline.run_frame(replace(first, points=first.points[:0])) == []  # an empty sweep
    broken = dataset[2].points.copy()
    broken["x"][::3] = np.nan                                                # a third of it NaN
    assert len(pipeline.run_frame(replace(dataset[2], points=broken))) > 3
    labels = pipeline.run_frame(replace(dataset[3], image=None))             # the camera dropped out
    assert all(r.box is not None and np.all(np.isfinite(r.box.center)) for r in labels)


def test_pipeline_puts_the_lidar_where_fusion_does_for_the_tracker_too():
    """As the graph's box_tracker takes ``sight.sensor_xyz``: the in-process tracker and its
    re-fits assumed the LiDAR at the origin of a cloud in base_link."""
    from dataclasses import replace

    from latte_ros.fusion import FusionConfig
    from latte_ros.occlusion import SightConfig
    from latte_ros.oneclick import OneClickConfig

    lidar = (1.2, 0.0, 1.9)
    fusion = FusionConfig(oneclick=OneClickConfig(sight=SightConfig(sensor_xyz=lidar)))
    pipeline = PrelabelPipeline(None, replace(PipelineConfig(), fusion=fusion))
    assert tuple(pipeline.tracker.sensor_xyz) == lidar
    assert pipeline.config.refit.oneclick.sight.sensor_xyz == lidar


def test_prelabel_labels_every_frame_of_a_topic_that_repeats_stamps(tmp_path, domain_id):
    """A driver that stamps several clouds alike (the real SICK bag's radar: 139 clouds under
    18 stamps): every stage keys frames by stamp, so the player sends a repeat 1 ns later and
    every frame is labelled under its own stamp (before, a third of them were lost)."""
    from dataclasses import replace as replace_frame

    frames = list(Synthetic(SyntheticConfig(frames=4, seed=7)))
    repeated = [replace_frame(f, stamp_ns=frames[k // 2 * 2].stamp_ns, points=f.points[:50], image=None, calib=None,
                              gt=[]) for k, f in enumerate(frames)]
    bag_path = write_bag(repeated, tmp_path / "repeated.mcap", "mcap")
    log = io.StringIO()
    result = run_prelabel(str(bag_path), tmp_path / "out", stream=log, env=_env(domain_id),
                          bag_options={"points_topic": "/points"})
    assert result.code == 0 and result.frames_done == 4, log.getvalue()
    stamps = json.loads((tmp_path / "out" / "progress.json").read_text())["frames"]
    assert sorted(stamps.values()) == [frames[0].stamp_ns, frames[0].stamp_ns + 1,
                                       frames[2].stamp_ns, frames[2].stamp_ns + 1]
