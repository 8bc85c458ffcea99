"""The launcher (graph YAML, log forwarding, stopping, failing loudly), the label store
(atomic per-frame files, resumption), the table mode and the demo."""

from __future__ import annotations

import io
import json
import os
import time
from dataclasses import replace

import numpy as np
import pytest

from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.demo import run_demo
from latte_ros.evaluation_table import evaluate_table, format_table_modes
from latte_ros.geometry import Box3D
from latte_ros.labels import LabelRecord, read_jsonl, read_kitti_object_labels, read_kitti_tracking_labels
from latte_ros.launcher import GraphError, GraphRun, NodeSpec, command_line, load_graph
from latte_ros.pipeline import PrelabelPipeline
from latte_ros.recording import LabelStore
from latte_ros.segmentation import open_model


def _script(path, body: str) -> str:
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(0o755)
    return str(path)


def _graph(tmp_path, nodes: list[dict]) -> str:
    import yaml

    path = tmp_path / "graph.yaml"
    path.write_text(yaml.safe_dump({"dds_profile": "", "nodes": nodes}))
    return str(path)


def test_graph_files_are_checked(tmp_path):
    with pytest.raises(GraphError, match="non-empty 'nodes'"):
        load_graph(_graph(tmp_path, []))
    with pytest.raises(GraphError, match="unique"):
        load_graph(_graph(tmp_path, [{"name": "a", "executable": "x"}, {"name": "a", "executable": "y"}]))
    graph = load_graph(_graph(tmp_path, [{"name": "a", "executable": "x", "parameters": {"k": 1}}]),
                       {"a": {"k": 2, "flag": True}})
    assert graph.nodes[0].parameters == {"k": 2, "flag": True}
    args = command_line(NodeSpec("p", "latte-ros-player", {"on": False, "topics": ["/a:1", "/b:2"], "rate": 0.5},
                                 {"/latte/points": "/velodyne"}), tmp_path)
    assert args[0] == str(tmp_path / "latte-ros-player")
    assert args[1:] == ["--ros-args", "-r", "__node:=p", "-p", "on:=false", "-p", "topics:=['/a:1','/b:2']",
                        "-p", "rate:=0.5", "-r", "/latte/points:=/velodyne"]


def test_a_dying_node_ends_the_run_loudly(tmp_path):
    sleeper = _script(tmp_path / "sleeper.sh", "echo waiting; exec sleep 60")
    crasher = _script(tmp_path / "crasher.sh", "sleep 0.5; echo something broke; exit 3")
    out = io.StringIO()
    run = GraphRun(load_graph(_graph(tmp_path, [{"name": "sleeper", "executable": sleeper},
                                                {"name": "crasher", "executable": crasher}])), out=out,
                   stop_timeout_s=2)
    run.start()
    assert run.wait() == 3
    text = out.getvalue()
    assert "[crasher] something broke" in text and "[sleeper] waiting" in text
    assert "node crasher exited with code 3" in text
    assert all(p.poll() is not None for p in run.processes.values())


def test_the_ending_node_stops_the_others(tmp_path):
    sleeper = _script(tmp_path / "sleeper.sh", "exec sleep 60")
    player = _script(tmp_path / "player.sh", "sleep 0.3; echo done")
    run = GraphRun(load_graph(_graph(tmp_path, [{"name": "sleeper", "executable": sleeper},
                                                {"name": "player", "executable": player, "ends_run": True}])),
                   out=io.StringIO(), stop_timeout_s=2)
    run.start()
    assert run.wait() == 0
    assert run.processes["sleeper"].poll() is not None


def test_a_node_that_ignores_sigint_is_stopped_and_named(tmp_path):
    """A node cut short may leave a file unfinished: the run says which one it had to end."""
    stubborn = _script(tmp_path / "stubborn.sh", "trap '' INT; while true; do sleep 0.1; done")
    player = _script(tmp_path / "player.sh", "sleep 0.3; echo done")
    out = io.StringIO()
    run = GraphRun(load_graph(_graph(tmp_path, [{"name": "stubborn", "executable": stubborn},
                                                {"name": "player", "executable": player, "ends_run": True}])),
                   out=out, stop_timeout_s=0.5)
    run.start()
    assert run.wait() == 0
    assert run.processes["stubborn"].poll() is not None
    assert "node stubborn did not stop within 0.5 s of SIGINT: terminating it" in out.getvalue()


def test_dds_profile_is_used_by_default(tmp_path, monkeypatch):
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    graph = load_graph(os.path.join(os.path.dirname(__file__), "..", "launch_scripts", "prelabel.yaml"))
    run = GraphRun(graph)
    assert run.env["FASTRTPS_DEFAULT_PROFILES_FILE"].endswith("fastdds_large_clouds.xml")
    assert os.path.isfile(run.env["FASTRTPS_DEFAULT_PROFILES_FILE"])


def _store_of_one_car(root, frames: int):
    """A label store of ``frames`` frames, each with the same car (track 7)."""
    calib = Synthetic(SyntheticConfig(frames=1)).calib
    store = LabelStore(root)
    store.calib = calib
    car = LabelRecord(-1, "Car", Box3D((10, 2, -0.9), (4, 1.8, 1.5), 0.1), track_id=7, source="tracker")
    for k in range(frames):
        store.write_frame(k, k * 100, [car])
    return store, car, calib


def test_label_store_writes_atomically_and_resumes(tmp_path):
    store, car, calib = _store_of_one_car(tmp_path, 3)
    store.write_tracking()
    assert not list(tmp_path.rglob("*.tmp"))
    umask = os.umask(0o022)
    os.umask(umask)
    for path in (tmp_path / "labels" / "jsonl" / "000000.jsonl", tmp_path / "progress.json"):
        # as any file is made (before, mkstemp's 0600: unreadable to a viewer or server run as another user)
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask
    again = LabelStore(tmp_path)
    assert again.next_frame == 3 and again.max_track_id == 7 and again.summary()["boxes"] == 3
    tracking = read_kitti_tracking_labels(tmp_path / "labels" / "kitti_tracking" / "label_02" / "0000.txt", calib)
    assert [r.frame for r in tracking] == [0, 1, 2] and {r.track_id for r in tracking} == {7}
    (tmp_path / "labels" / "jsonl" / "000002.jsonl").unlink()  # as if the crash came first
    assert LabelStore(tmp_path).next_frame == 2
    (tmp_path / "progress.json").write_text("{not json")
    with pytest.raises(ValueError, match="unreadable progress"):
        LabelStore(tmp_path)


def test_tracking_file_follows_a_rewritten_frame(tmp_path):
    """The tracking file's lines are formatted once per frame (a long run rewrites the file
    every 25 frames); a frame rewritten after (consensus, imported corrections) is formatted again."""
    store, car, calib = _store_of_one_car(tmp_path, 30)
    store.write_label_files(3, [replace(car, frame=3, cls="Van")])
    store.write_tracking()
    tracking = read_kitti_tracking_labels(tmp_path / "labels" / "kitti_tracking" / "label_02" / "0000.txt", calib)
    assert [r.cls for r in tracking] == ["Car"] * 3 + ["Van"] + ["Car"] * 26


def test_table_mode_on_synthetic():
    table = evaluate_table(Synthetic(SyntheticConfig(frames=6, seed=7)), open_model("synthetic"))
    ops = {mode: table[mode]["overall"]["ops_per_instance"] for mode in ("baseline", "fusion", "oneclick",
                                                                          "tracking", "full")}
    assert ops["baseline"] == 4.0
    assert ops["full"] < ops["oneclick"] < ops["baseline"]     # measured over 30 frames: 0.99 < 2.17 < 4
    assert ops["tracking"] < 2.0
    assert table["baseline"]["overall"]["precision"] is None and table["fusion"]["overall"]["precision"] > 0
    text = format_table_modes(table)
    assert text.count("\n") == 6 and "full" in text
    json.dumps(table)


def test_label_store_names_files_after_the_source_frames_and_resumes_by_them(tmp_path):
    calib = Synthetic(SyntheticConfig(frames=1)).calib
    car = LabelRecord(-1, "Car", Box3D((10, 2, -0.9), (4, 1.8, 1.5), 0.1), track_id=7, source="tracker")
    store = LabelStore(tmp_path)
    store.calib = calib
    store.name_frames(["000000", "000001", "007347"])
    for k in range(3):
        store.write_frame(k, k * 100, [car])
    assert sorted(p.name for p in (tmp_path / "labels" / "kitti_object" / "label_2").iterdir()) == [
        "000000.txt", "000001.txt", "007347.txt"]
    again = LabelStore(tmp_path)
    assert again.next_frame == 3 and again.stem(2) == "007347" and again.summary()["boxes"] == 3
    (tmp_path / "labels" / "jsonl" / "007347.jsonl").unlink()  # as if the crash came first
    assert LabelStore(tmp_path).next_frame == 2
    # a run begun with index names keeps them when resumed
    plain = LabelStore(tmp_path / "plain")
    plain.write_frame(0, 0, [car])
    resumed = LabelStore(tmp_path / "plain")
    resumed.name_frames(["000005", "000009"])
    resumed.write_frame(1, 100, [car])
    assert sorted(p.name for p in (tmp_path / "plain" / "labels" / "jsonl").iterdir()) == ["000000.jsonl",
                                                                                          "000001.jsonl"]


def test_label_store_writes_each_frame_in_its_own_camera(tmp_path):
    """A KITTI object split's frames come from drives calibrated on different days."""
    from conftest import shared_path
    from latte_ros.datasets.kitti import KittiObject

    frames = [KittiObject(shared_path("kitti_object"))[k] for k in range(2)]
    root = tmp_path
    store = LabelStore(root)
    car = LabelRecord(-1, "Car", Box3D((35.0, -13.8, -0.9), (4, 1.8, 1.5), 0.1), track_id=7, source="tracker")
    for k, frame in enumerate(frames):
        store.write_frame(k, k * 100, [car], frame.calib)
    assert (root / "labels" / "kitti_object" / "calib" / "000001.txt").is_file()
    assert not (root / "labels" / "kitti_object" / "calib" / "000000.txt").exists()  # calib.txt's
    for k, frame in enumerate(frames):
        back = read_kitti_object_labels(root / "labels" / "kitti_object" / "label_2" / f"{k:06d}.txt", frame.calib)
        assert np.allclose(back[0].box.center, car.box.center, atol=0.02), k
    resumed = LabelStore(root)  # rewrites (the track consensus) stay in each frame's camera
    resumed.write_label_files(1, [replace(car, frame=1)])
    back = read_kitti_object_labels(root / "labels" / "kitti_object" / "label_2" / "000001.txt", frames[1].calib)
    assert np.allclose(back[0].box.center, car.box.center, atol=0.02)
    resumed.write_tracking()
    lines = (root / "labels" / "kitti_tracking" / "label_02" / "0000.txt").read_text().splitlines()
    for k, frame in enumerate(frames):
        one = root / f"tracking_{k}.txt"
        one.write_text(lines[k] + "\n")
        back = read_kitti_tracking_labels(one, frame.calib)
        assert back[0].frame == k and np.allclose(back[0].box.center, car.box.center, atol=0.02), k


def test_table_mode_carries_nothing_between_real_kitti_object_frames():
    """The split's three frames are unrelated scenes: boxes carried from one into the next
    were all false (tracking precision 0, 4.57 operations per object for the hand's 4)."""
    from conftest import shared_path
    from latte_ros.datasets.kitti import KittiObject

    table = evaluate_table(KittiObject(shared_path("kitti_object")))
    tracking = table["tracking"]["overall"]
    assert tracking["instances"] == 7 and tracking["recall"] == 0.0 and tracking["ops_per_instance"] == 4.0
    assert table["full"]["overall"]["ops_per_instance"] <= table["oneclick"]["overall"]["ops_per_instance"]


def test_demo_runs_the_graph(tmp_path, domain_id, monkeypatch, capsys):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    out = tmp_path / "demo"
    assert run_demo(frames=4, out=out) == 0
    printed = capsys.readouterr().out
    assert "prelabel: 4/4 frames" in printed and "overall" in printed
    assert len(list((out / "labels" / "jsonl").glob("*.jsonl"))) == 4
    assert run_demo(frames=4, out=out) == 0  # a second demo replaces the first
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "precious.txt").write_text("x")
    assert run_demo(frames=4, out=tmp_path / "mine") == 2 and (tmp_path / "mine" / "precious.txt").exists()


def test_shipped_graphs_load_and_name_installed_nodes():
    """Every graph in launch_scripts parses, and each node's executable is an installed entry point."""
    import shutil
    import sys
    from pathlib import Path

    from latte_ros.launcher import LAUNCH_DIR

    graphs = sorted(LAUNCH_DIR.glob("*.yaml"))
    assert {g.name for g in graphs} >= {"prelabel.yaml", "live.yaml"}
    for path in graphs:
        graph = load_graph(path)
        assert graph.dds_profile is None or graph.dds_profile.is_file(), path
        for node in graph.nodes:
            assert shutil.which(node.executable) or (Path(sys.executable).parent / node.executable).is_file(), node
        trackers = [n for n in graph.nodes if n.executable == "latte-ros-box-tracker"]
        assert all(n.parameters.get("odom_topic") == "/latte/odom" for n in trackers), path  # the player's poses


def test_prelabel_sensor_position_option():
    from latte_ros.cli import build_parser

    parse = build_parser().parse_args
    assert parse(["prelabel", "x.mcap", "--out", "o"]).sensor_xyz == (0.0, 0.0, 0.0)
    assert parse(["prelabel", "x.mcap", "--out", "o", "--sensor-xyz", "1.2,0,1.9"]).sensor_xyz == (1.2, 0.0, 1.9)
    assert parse(["prelabel", "x.mcap", "--out", "o", "--sensor-xyz", "none"]).sensor_xyz is None
    for bad in ("1,2", "a,b,c", "1,2,nan"):
        with pytest.raises(SystemExit):
            parse(["prelabel", "x.mcap", "--out", "o", "--sensor-xyz", bad])


def test_work_after_the_graph_takes_the_graph_files_node_settings(tmp_path):
    """The backfill's ground segmentation runs with the ground_segmentation node's parameters
    of the graph file and the overrides, named as the nodes declare them."""
    from latte_ros.config_params import config_from_parameters
    from latte_ros.ground import GroundConfig
    from latte_ros.prelabel import _node_config
    from latte_ros.tracking import TrackerConfig

    graph_file = tmp_path / "graph.yaml"
    graph_file.write_text("nodes:\n  - name: player\n    executable: latte-ros-player\n"
                          "  - name: ground_segmentation\n    executable: latte-ros-ground-segmentation\n"
                          "    parameters: {distance_threshold_m: 0.25, range_edges_m: [0, 10, 200], sectors: 24}\n")
    ground = _node_config(load_graph(graph_file, {"ground_segmentation": {"sectors": 32}}), "ground_segmentation",
                          GroundConfig)
    assert ground == GroundConfig(distance_threshold_m=0.25, range_edges_m=(0.0, 10.0, 200.0), sectors=32)
    assert _node_config(load_graph(graph_file), "no_such_node", GroundConfig) == GroundConfig()
    with pytest.raises(GraphError, match="ground_segmentation: parameter sectors: expected a number"):
        _node_config(load_graph(graph_file, {"ground_segmentation": {"sectors": "many"}}), "ground_segmentation",
                     GroundConfig)
    tracker = config_from_parameters(TrackerConfig, {"gate_m.Car": 3, "noise.Car.jerk_std": 2, "min_hits": 3,
                                                     "step_topic": "/x"})
    default = TrackerConfig()
    assert tracker.gate_m["Car"] == 3.0 and tracker.gate_m["Pedestrian"] == default.gate_m["Pedestrian"]
    assert tracker.noise["Car"].jerk_std == 2.0 and tracker.min_hits == 3


def test_live_graph_labels_every_frame_from_the_first(tmp_path, domain_id):
    """live.yaml plays at the sensor's rate, where nothing is sent again: the player starts only
    once every stage listens, so frame 0 is labelled too (before, the first frames went out
    while the recorder was still starting, and were lost), and every frame's proposals reach
    the tracker."""
    from latte_ros.launcher import LAUNCH_DIR

    out = tmp_path / "live"
    graph = load_graph(LAUNCH_DIR / "live.yaml", {"player": {"synthetic_frames": 6},
                                                  "image_fusion": {"model_path": "synthetic"},
                                                  "label_recorder": {"out_dir": str(out)}})
    log = io.StringIO()
    run = GraphRun(graph, out=log, env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)))
    run.start()
    assert run.wait() == 0, log.getvalue()
    store = LabelStore(out)
    assert sorted(store.done) == list(range(6)), log.getvalue()
    assert sorted(store.done.values()) == [k * 100_000_000 for k in range(6)]  # each frame under its own stamp
    assert "no frame index" not in log.getvalue()
    # each frame is stepped once, when its proposals come after its cloud: the labels are the
    # in-process pipeline's (a step on the cloud left the slower proposals older than the
    # tracker, and ignored: 0.5-0.6 recall where these give 0.74)
    assert "older than the tracker" not in log.getvalue(), log.getvalue()
    pipeline = PrelabelPipeline(open_model("synthetic"))
    for frame in Synthetic(SyntheticConfig(frames=6, seed=7)):
        expected = sorted(pipeline.run_frame(frame), key=lambda r: r.track_id)
        written = sorted(read_jsonl(out / "labels" / "jsonl" / f"{frame.index:06d}.jsonl"), key=lambda r: r.track_id)
        assert [(r.track_id, r.cls) for r in written] == [(r.track_id, r.cls) for r in expected], frame.index
        assert all(np.allclose(a.box.center, b.box.center, atol=1e-4) for a, b in zip(written, expected))


def _parked_car_click(frame_index: int):
    """(the synthetic street's (seed 7) frame, a car parked there all 30 frames, a point of that
    frame's cloud on the car, 0.5 m above its bottom)."""
    from latte_ros.msgs_util.pointcloud2 import xyz_array

    scene = Synthetic(SyntheticConfig(frames=30, seed=7))
    frame = scene[frame_index]
    parked = next(r for r in frame.gt if r.cls == "Car" and any(
        g.track_id == r.track_id and np.allclose(g.box.center, r.box.center, atol=1e-6) for g in scene[29].gt))
    points = xyz_array(frame.points, np.float64)
    return frame, parked, points[parked.box.contains(points) & (points[:, 2] > parked.box.bottom_z + 0.5)][0]


def _click_on_live_graph(out, ros_context, domain_id, clicked_when, click_stamp_ns, on_car) -> tuple[list, str]:
    """live.yaml on 30 synthetic frames at half rate, recording to ``out``; once
    ``clicked_when(tracked stamps)`` holds, RViz's Publish Point on ``on_car`` stamped
    ``click_stamp_ns()``. (click_to_box's answers, the graph's log.)"""
    from geometry_msgs.msg import Point, PointStamped
    from rclpy.node import Node
    from visualization_msgs.msg import MarkerArray

    from latte_ros.launcher import LAUNCH_DIR
    from latte_ros.msgs_util.factory import RCLPY, header, stamp_to_ns
    from latte_ros.msgs_util.markers import marker_array_to_boxes
    from latte_ros.nodes.common import TOPICS, control_qos
    from ros_helpers import Spinner, connected, wait_until

    log = io.StringIO()
    graph = load_graph(LAUNCH_DIR / "live.yaml", {"player": {"synthetic_frames": 30, "rate": 0.5},
                                                  "label_recorder": {"out_dir": str(out)}})
    node = Node("rviz_like", context=ros_context)
    clicks = node.create_publisher(PointStamped, TOPICS["clicked_point"], control_qos())
    tracked, answered = [], []
    node.create_subscription(MarkerArray, TOPICS["tracker_boxes"], lambda m: tracked.extend(
        stamp_to_ns(marker.header.stamp) for marker in m.markers[:1]), control_qos())
    answers = node.create_subscription(MarkerArray, TOPICS["click_boxes"],
                                       lambda m: answered.extend(marker_array_to_boxes(m)), control_qos())
    spinner = Spinner(ros_context, node)
    run = GraphRun(graph, out=log, env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)))
    try:
        run.start()
        assert wait_until(lambda: clicked_when(tracked) and connected([clicks], [answers]), 60), log.getvalue()
        clicks.publish(PointStamped(header=header(RCLPY, click_stamp_ns(), "velodyne"),
                                    point=Point(x=float(on_car[0]), y=float(on_car[1]), z=float(on_car[2]))))
        assert wait_until(lambda: answered, 10), log.getvalue()
        assert run.wait() == 0, log.getvalue()
    finally:
        run.stop()
        spinner.close()
    return answered, log.getvalue()


def test_live_graph_boxes_a_click_stamped_as_rviz_stamps_it(tmp_path, ros_context, domain_id):
    """The live loop: RViz's Publish Point on a parked car while live.yaml plays, stamped with
    the wall clock's time of the click. click_to_box answers it against the cloud on screen,
    the tracker takes it into that frame's step, and the recorder writes the car as the click
    measured it (before, the click was refused: no cloud had its stamp)."""
    from latte_ros.geometry import bev_iou

    _, parked, on_car = _parked_car_click(0)
    out = tmp_path / "live"
    answered, log = _click_on_live_graph(out, ros_context, domain_id, lambda tracked: len(tracked) >= 5,
                                         time.time_ns, on_car)
    assert answered[0].stamp_ns in LabelStore(out).done.values() and bev_iou(answered[0].box, parked.box) > 0.7
    clicked = [r for k in LabelStore(out).done for r in read_jsonl(out / "labels" / "jsonl" / f"{k:06d}.jsonl")
               if r.extra.get("measured_by") == "click"]
    assert clicked and all(bev_iou(r.box, parked.box) > 0.7 for r in clicked), log
    assert "older than the tracker" not in log and "click not answered" not in log


def test_live_graph_takes_a_click_on_a_frame_it_tracked_already(tmp_path, ros_context, domain_id):
    """A click on an earlier frame (click_to_box keeps 20): the tracker had stepped that frame
    and the ones after it, and dropped the click ("older than the tracker"). Now the click
    joins its frame's step, the steps since are redone, and the recorder writes those frames
    again: the frame's label is the click's box, and its track goes on in the frames after."""
    from rosbags.highlevel import AnyReader

    from latte_ros.geometry import bev_iou
    from latte_ros.nodes.common import TOPICS

    frame, parked, on_car = _parked_car_click(2)
    out = tmp_path / "live"
    answered, log = _click_on_live_graph(
        out, ros_context, domain_id, lambda tracked: len({s for s in tracked if s > frame.stamp_ns}) >= 3,
        lambda: frame.stamp_ns, on_car)
    assert answered[0].stamp_ns == frame.stamp_ns
    labels = {k: read_jsonl(out / "labels" / "jsonl" / f"{k:06d}.jsonl") for k in LabelStore(out).done}
    clicked = [r for r in labels[2] if r.extra.get("measured_by") == "click"]
    assert len(clicked) == 1 and bev_iou(clicked[0].box, parked.box) > 0.7, log
    assert clicked[0].track_id in [r.track_id for r in labels[5]]
    assert "frames tracked again" in log and "older than the tracker" not in log
    with AnyReader(sorted((out / "bags").glob("prelabel_*"))) as reader:  # a viewer sees the revision too
        boxes = [c for c in reader.connections if c.topic == TOPICS["tracker_boxes"]]
        at_frame = [stamp for _, stamp, _ in reader.messages(boxes) if stamp == frame.stamp_ns]
    assert len(at_frame) >= 2, at_frame


def test_label_recorder_closes_its_bag_whatever_fails_before(tmp_path, ros_context):
    """A failure writing the tracking file left the output bag without its index and metadata."""
    from rclpy.parameter import Parameter as NodeParameter

    from latte_ros.nodes.label_recorder import LabelRecorderNode

    node = LabelRecorderNode(context=ros_context, parameter_overrides=[NodeParameter("out_dir", value=str(tmp_path))])

    def broken() -> None:
        raise OSError("disk full")

    node.store.write_tracking = broken
    try:
        node.close()
    except OSError:
        pass
    finally:  # closed once: destroying the node must not close it again
        node.bag, node.store.write_tracking = None, lambda: None
        node.destroy_node()
    assert (tmp_path / "bags" / "prelabel_000" / "metadata.yaml").is_file()


def test_launch_sets_the_graph_up_for_a_source_of_snapshots(tmp_path):
    """``latte-ros launch`` on a graph playing a KITTI object split: its frames are unrelated
    snapshots, so the tracker is set to carry nothing between them and the recorder names its
    files after the split's ids, as prelabel does; a drive is a sequence (without poses: scan
    odometry), and a setting the graph file makes is kept."""
    from conftest import shared_path
    from latte_ros.launcher import LAUNCH_DIR, fit_to_source

    def fitted(source: str, tracker: dict | None = None, out: str = "split") -> tuple[dict, str]:
        graph = load_graph(LAUNCH_DIR / "prelabel.yaml", {"player": {"source": source}, "box_tracker": tracker or {},
                                                          "label_recorder": {"out_dir": str(tmp_path / out)}})
        log = io.StringIO()
        graph = fit_to_source(graph, log)
        return next(n.parameters for n in graph.nodes if n.name == "box_tracker"), log.getvalue()

    split = str(shared_path("kitti_object"))
    params, said = fitted(split)
    assert params["independent_frames"] is True and "unrelated snapshots" in said
    store = LabelStore(tmp_path / "split")
    assert store.stem(2) == "007347" and store.stem(0) == "000000"
    params, said = fitted(split, {"independent_frames": False})
    assert params["independent_frames"] is False and said == ""
    assert params["scan_odometry"] is False  # no odometry between snapshots
    params, said = fitted(str(shared_path("kitti_raw_2011_09_26")), out="drive")
    assert "independent_frames" not in params and "unrelated" not in said
    assert params["scan_odometry"] is True and "has no poses" in said  # the drive has no oxts/
    assert LabelStore(tmp_path / "drive").names == {}
    params, _ = fitted("/no/such/folder", out="none")  # the player reports it
    assert "independent_frames" not in params


def test_launch_turns_scan_odometry_on_for_a_sequence_without_poses(tmp_path, small_synthetic):
    """A tracker whose ``scan_odometry`` is ``auto`` (live.yaml's) or unset takes the LiDAR's
    poses from its scans where the player plays a sequence without them: a bag recorded
    without odometry, the kitti_raw drive (no ``oxts/``); not where the source has them (the
    same bag with ``/tf``, the synthetic scene), not between a split's snapshots, never
    against the graph file's own true or false, and not without a player (live)."""
    from latte_ros.datasets.bag_writer import write_bag
    from latte_ros.launcher import LAUNCH_DIR, fit_to_source

    frames = [small_synthetic[i] for i in range(3)]
    with_poses = write_bag(frames, tmp_path / "with_tf")
    without = write_bag([replace(f, extra={k: v for k, v in f.extra.items() if k != "T_world_from_lidar"})
                         for f in frames], tmp_path / "without_tf")

    def fitted(source: str, tracker: dict | None = None, graph_file: str = "live.yaml") -> tuple[object, str]:
        graph = load_graph(LAUNCH_DIR / graph_file, {"player": {"source": source}, "box_tracker": tracker or {}})
        log = io.StringIO()
        graph = fit_to_source(graph, log)
        return next(n.parameters for n in graph.nodes if n.name == "box_tracker").get("scan_odometry"), log.getvalue()

    assert load_graph(LAUNCH_DIR / "live.yaml").nodes[4].parameters["scan_odometry"] == "auto"
    scans, said = fitted(str(without))
    assert scans is True and "has no poses: box_tracker takes the LiDAR's poses from its scans" in said
    assert fitted(str(without), graph_file="prelabel.yaml")[0] is True  # unset is auto
    assert fitted(str(without), {"scan_odometry": False}) == (False, "")
    assert fitted(str(with_poses)) == (False, "")
    assert fitted("synthetic") == (False, "")
    assert fitted(str(tmp_path / "no_such_bag"))[0] is False  # the player reports it
    live = load_graph(LAUNCH_DIR / "live.yaml")
    live.nodes = [n for n in live.nodes if n.name != "player"]  # a sensor's driver publishes
    assert fit_to_source(live, io.StringIO()).nodes[3].parameters["scan_odometry"] is False
