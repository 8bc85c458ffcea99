"""``latte-ros``: the command line of latte_ros (play, prelabel, demo, evaluate, export, import, launch)."""

from __future__ import annotations

import argparse
import math
import sys


def _split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        return argv[:i], argv[i:]
    return argv, []


def _play(options: argparse.Namespace, ros_args: list[str]) -> int:
    from latte_ros.nodes import player

    params = [f"source:={options.source}", f"mode:={options.mode}", f"rate:={float(options.rate)}",
              f"loop:={'true' if options.loop else 'false'}", f"max_frames:={options.max_frames}"]
    argv = ["latte-ros-play", "--ros-args"] + [x for p in params for x in ("-p", p)] + ros_args[1:]
    return player.main(argv)


def _demo(options: argparse.Namespace, ros_args: list[str]) -> int:
    from latte_ros.demo import run_demo

    return run_demo(frames=options.frames, seed=options.seed, out=options.out)


def _evaluate(options: argparse.Namespace, ros_args: list[str]) -> int:
    from latte_ros.evaluation_cli import run_evaluate

    return run_evaluate(options)


def _sensor_xyz(text: str) -> tuple[float, float, float] | None:
    if text.strip().lower() == "none":
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: three numbers X,Y,Z in metres, or 'none'")
    return values  # type: ignore[return-value]


def _prelabel(options: argparse.Namespace, ros_args: list[str]) -> int:
    from latte_ros.prelabel import main_prelabel

    return main_prelabel(options)


def _export(options: argparse.Namespace, ros_args: list[str]) -> int:
    from latte_ros.datasets import DatasetError
    from latte_ros.export_sustech import ExportError, export_run

    try:
        result = export_run(options.out, options.to, options.scene, options.force, options.every, options.scene_frames)
    except (ExportError, DatasetError, ValueError) as error:
        print(f"latte-ros export: {error}", file=sys.stderr)
        return 2
    scenes = result.scenes[0] if len(result.scenes) == 1 else f"{len(result.scenes)} scenes"
    print(f"exported {result.frames} frames, {result.boxes} boxes to {options.to} ({scenes})")
    if result.without_image:
        print(f"  {len(result.without_image)} frames have no image (first {result.without_image[0]})")
    if result.other_calibration:
        print(f"  {len(result.other_calibration)} frames have another camera calibration than their scene's "
              f"(first {result.other_calibration[0]}): their images will not line up in SUSTechPOINTS")
    for frame, why in sorted(result.skipped.items()):
        print(f"  frame {frame} not exported: {why}", file=sys.stderr)
    return 0


def _import(options: argparse.Namespace, ros_args: list[str]) -> int:
    from latte_ros.export_sustech import default_scene
    from latte_ros.import_sustech import CorrectionsError, import_sustechpoints
    from latte_ros.recording import LabelStore

    store = LabelStore(options.out)
    if not store.done:
        print(f"latte-ros import: {options.out} holds no labelled frame (not a prelabel output?)", file=sys.stderr)
        return 2
    try:
        result = import_sustechpoints(store, options.source, options.scene or default_scene(store),
                                      spread=not options.no_spread)
    except CorrectionsError as error:
        print(f"latte-ros import: {error}", file=sys.stderr)
        return 2
    share = result.kept / result.boxes_before if result.boxes_before else 1.0
    print(f"imported {result.frames} frames: of {result.boxes_before} pre-labelled boxes {result.kept} kept as they "
          f"were ({share:.1%}), {result.changed} corrected ({result.reclassed} of them re-classed), "
          f"{result.deleted} deleted; {result.added} drawn by hand")
    if result.tilted:
        print(f"  {result.tilted} boxes had pitch or roll: kept upright (yaw only)")
    if result.spread is not None:
        spread = result.spread
        print(f"  carried to the {len(result.missing)} frames between: {spread.deleted} boxes deleted, "
              f"{spread.reclassed} re-classed, {spread.resized} resized, {spread.turned} turned about, "
              f"{spread.interpolated} interpolated between boxes you drew")
    elif result.missing:
        print(f"  {len(result.missing)} frames have no label file there and stay as they were "
              f"(first {result.missing[0]})", file=sys.stderr)
    return 0


def _launch(options: argparse.Namespace, ros_args: list[str]) -> int:
    from latte_ros.launcher import run_graph

    return run_graph(options.graph)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="latte-ros", description="LiDAR pre-labelling for ROS 2 (LATTE).")
    sub = parser.add_subparsers(dest="command", required=True)
    play = sub.add_parser("play", help="publish a bag, KITTI folder or the synthetic scene on the latte topics")
    play.add_argument("source", nargs="?", default="synthetic")
    play.add_argument("--mode", choices=("rate", "lockstep"), default="rate")
    play.add_argument("--rate", type=float, default=1.0, help="real-time factor in rate mode")
    play.add_argument("--loop", action="store_true")
    play.add_argument("--max-frames", type=int, default=-1)
    play.set_defaults(run=_play)
    demo = sub.add_parser("demo", help="the first minute: synthetic scene through the node graph, evaluated")
    demo.add_argument("--frames", type=int, default=30)
    demo.add_argument("--seed", type=int, default=7)
    demo.add_argument("--out", default="latte_demo", help="output folder (replaced on every demo run)")
    demo.set_defaults(run=_demo)
    evaluate = sub.add_parser("evaluate", help="simulated-annotator evaluation against ground truth")
    evaluate.add_argument("data", help="KITTI folder, bag with ground truth, or 'synthetic'")
    evaluate.add_argument("--mode", choices=("oneclick", "tracking", "fusion", "table"), default="oneclick")
    evaluate.add_argument("--model", help="fusion: an ONNX image model (see README: YOLOX, YOLOv8, Mask R-CNN, "
                                          "semantic); 'synthetic' for the shipped synthetic-scene segmenter")
    evaluate.add_argument("--model-format", default="auto", help="fusion: override the recognised model format")
    evaluate.add_argument("--tiles", type=int, default=-1,
                          help="fusion: square tiles across wide images (default: 4 for detectors, 0 for semantic)")
    evaluate.add_argument("--labels", default="", help="fusion: the model's class names, one per line")
    evaluate.add_argument("--json", help="write the metrics here")
    evaluate.add_argument("--frames", type=int, default=-1, help="at most this many frames (per sequence)")
    evaluate.add_argument("--sequence", action="append",
                          help="KITTI tracking sequence(s) to use (default: every sequence in the folder)")
    evaluate.add_argument("--noise", type=float, default=0.0,
                          help="tracking: std (m) of noise added to the fed boxes' centres")
    evaluate.add_argument("--ego-speed", type=float, default=0.0,
                          help="synthetic: the ego vehicle drives at this speed (m/s) instead of standing")
    evaluate.add_argument("--ego-yaw-rate", type=float, default=0.0,
                          help="synthetic: ... and turns at this rate (deg/s, counter-clockwise)")
    evaluate.add_argument("--class-given", action="store_true",
                          help="oneclick: the annotator chose each object's class before clicking (GT's)")
    evaluate.add_argument("--sensor-frame", action="store_true",
                          help="ignore the LiDAR's poses (OXTS, /tf odometry): track in the sensor frame")
    evaluate.set_defaults(run=_evaluate)
    prelabel = sub.add_parser("prelabel", help="pre-label a bag or KITTI folder through the node graph (lockstep)")
    prelabel.add_argument("source", help="a bag (.bag, .mcap, ROS 2 folder), a KITTI folder, or 'synthetic'")
    prelabel.add_argument("--out", required=True, help="output folder; a rerun resumes there")
    prelabel.add_argument("--config", help="graph YAML (default launch_scripts/prelabel.yaml)")
    prelabel.add_argument("--model", help="ONNX image model for fusion ('synthetic': the shipped one); none: off")
    prelabel.add_argument("--max-frames", type=int, default=-1)
    prelabel.add_argument("--points-topic", default="", help="a bag's PointCloud2 topic (default: the one whose "
                                                             "messages hold the most points)")
    prelabel.add_argument("--image-topic", default="", help="a bag's camera Image topic")
    prelabel.add_argument("--camera-info-topic", default="", help="a bag's CameraInfo topic")
    prelabel.add_argument("--odom-topic", default="", help="a bag's nav_msgs/Odometry topic to take the LiDAR's poses "
                                                           "from (default: /tf, else the Odometry topic that connects "
                                                           "to the cloud's frame)")
    prelabel.add_argument("--world-frame", default="", help="a bag's odometry frame in /tf (default: odom, map or "
                                                            "world, whichever is there)")
    prelabel.add_argument("--rectify", default="", choices=("", "auto", "yes", "no"),
                          help="rectify a bag's camera images to CameraInfo's P (default auto: raw topics of a "
                               "distorted camera)")
    prelabel.add_argument("--sensor-xyz", type=_sensor_xyz, default=(0.0, 0.0, 0.0), metavar="X,Y,Z",
                          help="where the LiDAR is in the cloud's frame, m (default 0,0,0: a cloud in the LiDAR's "
                               "own frame); 'none' for a cloud merged from several LiDARs")
    prelabel.add_argument("--scan-odometry", default="auto", choices=("auto", "on", "off"),
                          help="the LiDAR's poses from its own scans (KISS-ICP), so that tracks live in a world frame "
                               "(default auto: when the source has no poses, as a bag without odometry in /tf)")
    prelabel.add_argument("--per-frame", action="store_true",
                          help="keep each frame's boxes as the tracker made them (no track consensus of class and size, "
                               "no tracks carried back before their first frame)")
    prelabel.add_argument("--verbose", action="store_true", help="show every node's INFO lines")
    prelabel.set_defaults(run=_prelabel)
    export = sub.add_parser("export", help="a prelabel output as SUSTechPOINTS scenes, to correct the labels there")
    export.add_argument("out", help="the --out folder of latte-ros prelabel")
    export.add_argument("--to", required=True, help="SUSTechPOINTS' data folder (one scene folder is made in it)")
    export.add_argument("--scene", default="", help="the scene's name (default: the source's name)")
    export.add_argument("--force", action="store_true", help="overwrite label files already in the scene")
    export.add_argument("--every", type=int, default=1, help="every N-th frame (5: 2 a second of a 10 Hz LiDAR)")
    export.add_argument("--scene-frames", type=int, default=0,
                        help="split into scenes of this many frames, SCENE_000, SCENE_001, ... (0: one scene)")
    export.set_defaults(run=_export)
    imports = sub.add_parser("import", help="labels corrected in SUSTechPOINTS back into a prelabel output")
    imports.add_argument("out", help="the --out folder of latte-ros prelabel")
    imports.add_argument("--from", dest="source", required=True, help="SUSTechPOINTS' data folder (export's --to)")
    imports.add_argument("--scene", default="", help="the scene's name, as exported (default: the source's name)")
    imports.add_argument("--no-spread", action="store_true",
                         help="leave the frames export left out (--every) as they were")
    imports.set_defaults(run=_import)
    launch = sub.add_parser("launch", help="start a node graph from a YAML file (see launch_scripts/)")
    launch.add_argument("graph")
    launch.set_defaults(run=_launch)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    own, ros_args = _split_ros_args(argv)
    options = build_parser().parse_args(own)
    return int(options.run(options, ros_args) or 0)


if __name__ == "__main__":
    sys.exit(main())
