"""Start a node graph from one YAML file: one process per node (there is no ``ros2 launch`` in
a pip install).

The YAML::

    dds_profile: fastdds_large_clouds.xml   # relative to the YAML; "" for Fast DDS defaults
    environment: {ROS_DOMAIN_ID: "7"}       # optional
    nodes:
      - name: player
        executable: latte-ros-player        # a console script of the venv, or a path
        parameters: {source: synthetic, mode: lockstep}
        remappings: {/latte/points: /velodyne_points}
        ends_run: true                      # its clean exit ends the run (the player is done)

Every node's output is forwarded line by line as ``[name] ...``. Ctrl-C, or the clean exit
of an ``ends_run`` node, stops the others (SIGINT, then SIGTERM after ``stop_timeout_s``);
any other node exiting ends the run with a non-zero code naming it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, TextIO

import yaml

LAUNCH_DIR = Path(__file__).resolve().parents[1] / "launch_scripts"


class GraphError(ValueError):
    """A graph file that cannot be run."""


@dataclass
class NodeSpec:
    name: str
    executable: str
    parameters: dict = field(default_factory=dict)
    remappings: dict = field(default_factory=dict)
    ends_run: bool = False
    arguments: list = field(default_factory=list)


@dataclass
class Graph:
    nodes: list[NodeSpec]
    environment: dict[str, str] = field(default_factory=dict)
    dds_profile: Path | None = None


def load_graph(path: str | Path, overrides: dict[str, dict] | None = None) -> Graph:
    """A graph from YAML; ``overrides``: node name -> parameters merged over the file's."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise GraphError(f"{path}: {error}") from error
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), list) or not data["nodes"]:
        raise GraphError(f"{path}: expected a mapping with a non-empty 'nodes' list")
    nodes = []
    for entry in data["nodes"]:
        if not isinstance(entry, dict) or "name" not in entry or "executable" not in entry:
            raise GraphError(f"{path}: every node needs a name and an executable, got {entry!r}")
        params = dict(entry.get("parameters") or {})
        params.update((overrides or {}).get(entry["name"], {}))
        nodes.append(NodeSpec(str(entry["name"]), str(entry["executable"]), params,
                              dict(entry.get("remappings") or {}), bool(entry.get("ends_run", False)),
                              list(entry.get("arguments") or [])))
    names = [n.name for n in nodes]
    if len(set(names)) != len(names):
        raise GraphError(f"{path}: node names must be unique, got {names}")
    profile = data.get("dds_profile", "")
    return Graph(nodes, {str(k): str(v) for k, v in (data.get("environment") or {}).items()},
                 (path.parent / profile).resolve() if profile else None)


def _parameter_text(value) -> str:
    """A value as ``-p name:=value`` wants it (YAML): strings that would read as something else
    (empty, "0042", "true") are quoted."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_parameter_text(v) if not isinstance(v, str) else f"'{v}'" for v in value) + "]"
    if isinstance(value, str):
        try:
            reads_as_text = isinstance(yaml.safe_load(value), str)
        except yaml.YAMLError:
            reads_as_text = False
        return value if reads_as_text else "'" + value.replace("'", "''") + "'"
    return str(value)


def command_line(spec: NodeSpec, bin_dir: Path) -> list[str]:
    executable = spec.executable if "/" in spec.executable else str(bin_dir / spec.executable)
    args = [executable, *map(str, spec.arguments), "--ros-args", "-r", f"__node:={spec.name}"]
    for key, value in spec.parameters.items():
        args += ["-p", f"{key}:={_parameter_text(value)}"]
    for source, target in spec.remappings.items():
        args += ["-r", f"{source}:={target}"]
    return args


class GraphRun:
    """The running processes of a graph."""

    def __init__(self, graph: Graph, out: TextIO | None = None, env: dict[str, str] | None = None,
                 stop_timeout_s: float = 10.0, log_filter: Callable[[str, str], bool] | None = None) -> None:
        self.graph, self.out, self.stop_timeout_s = graph, out or sys.stdout, stop_timeout_s
        self.log_filter = log_filter or (lambda name, line: True)
        self.env = dict(os.environ if env is None else env)
        self.env.update(graph.environment)
        self.env.setdefault("PYTHONUNBUFFERED", "1")
        if graph.dds_profile is not None and "FASTRTPS_DEFAULT_PROFILES_FILE" not in (env or os.environ):
            if not graph.dds_profile.is_file():
                raise GraphError(f"DDS profile not found: {graph.dds_profile}")
            self.env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(graph.dds_profile)
            self.env.setdefault("RMW_FASTRTPS_USE_QOS_FROM_XML", "0")
        self.processes: dict[str, subprocess.Popen] = {}
        self.threads: list[threading.Thread] = []
        self.lock = threading.Lock()

    def start(self) -> None:
        bin_dir = Path(sys.executable).parent
        for spec in self.graph.nodes:
            try:
                process = subprocess.Popen(command_line(spec, bin_dir), env=self.env, stdout=subprocess.PIPE,
                                           stderr=subprocess.STDOUT, text=True, bufsize=1)
            except OSError as error:
                self.stop()
                raise GraphError(f"cannot start node {spec.name} ({spec.executable}): {error}") from error
            self.processes[spec.name] = process
            thread = threading.Thread(target=self._forward, args=(spec.name, process), daemon=True)
            thread.start()
            self.threads.append(thread)

    def _forward(self, name: str, process: subprocess.Popen) -> None:
        for line in process.stdout:
            line = line.rstrip("\n")
            if self.log_filter(name, line):
                with self.lock:
                    print(f"[{name}] {line}", file=self.out, flush=True)

    def wait(self, poll_s: float = 0.1, on_poll: Callable[[], None] | None = None) -> int:
        """Block until the run ends; returns 0 when an ``ends_run`` node finished cleanly."""
        enders = {n.name for n in self.graph.nodes if n.ends_run}
        try:
            while True:
                for name, process in self.processes.items():
                    code = process.poll()
                    if code is None:
                        continue
                    if name in enders and code == 0:
                        self.stop()
                        return 0
                    self._say(f"node {name} exited with code {code}: stopping the graph")
                    self.stop()
                    return code or 1
                if on_poll:
                    on_poll()
                time.sleep(poll_s)
        except KeyboardInterrupt:
            self._say("interrupted: stopping the graph")
            self.stop()
            return 130

    def stop(self) -> None:
        running = {name: p for name, p in self.processes.items() if p.poll() is None}
        for process in running.values():
            process.send_signal(signal.SIGINT)  # nodes close their files on SIGINT
        deadline = time.monotonic() + self.stop_timeout_s
        for name, process in running.items():
            try:
                process.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                # said, because a node cut short may leave a file unfinished (a bag without its index)
                self._say(f"node {name} did not stop within {self.stop_timeout_s:g} s of SIGINT: terminating it")
                process.terminate()
                try:
                    process.wait(timeout=3)
                except subprocess.TimeoutExpired:
                    self._say(f"node {name} did not stop on SIGTERM: killing it")
                    process.kill()
        for thread in self.threads:
            thread.join(timeout=2)

    def _say(self, text: str) -> None:
        with self.lock:
            print(f"[launch] {text}", file=self.out, flush=True)


def _nodes_of(graph: Graph, executable: str) -> list[NodeSpec]:
    return [n for n in graph.nodes if Path(n.executable).name == executable]


def fit_to_source(graph: Graph, out: TextIO | None = None) -> Graph:
    """The graph set up for its player's source as ``latte-ros prelabel`` sets it up. A
    sequence without poses (a bag without odometry, a KITTI drive without ``oxts/``) gets
    them from its scans: each tracker whose ``scan_odometry`` is ``auto`` or unset runs scan
    odometry (to learn that, a bag is opened here as the player opens it). A KITTI object
    split's frames are unrelated snapshots, so each tracker not told otherwise carries nothing
    between them (``independent_frames``), and each recorder names its label files after the
    split's ids (``label_2/007347.txt`` for ``velodyne/007347.bin``)."""
    from latte_ros.datasets import DatasetError, dataset_type, open_dataset
    from latte_ros.recording import DEFAULT_OUT_DIR, LabelStore

    out = out or sys.stdout
    players = [n for n in _nodes_of(graph, "latte-ros-player") if n.parameters.get("source")]
    source = str(players[0].parameters["source"]) if len({str(n.parameters["source"]) for n in players}) == 1 else ""
    try:
        # told from the path: a snapshot split is opened here, a sequence only to learn if it has poses
        sequential = bool(source) and dataset_type(source).sequential
        dataset = open_dataset(source) if source and not sequential else None
    except (DatasetError, OSError, ValueError):
        source, sequential, dataset = "", False, None  # the player names what is wrong with its source
    _set_scan_odometry(graph, source if sequential else "", players[0].parameters if players else {}, out)
    if dataset is None:
        return graph
    trackers = [n for n in _nodes_of(graph, "latte-ros-box-tracker") if "independent_frames" not in n.parameters]
    for node in trackers:
        node.parameters["independent_frames"] = True
    if trackers:
        print(f"[launch] the frames of {source} are unrelated snapshots: {', '.join(n.name for n in trackers)} "
              f"carries nothing between them (independent_frames)", file=out, flush=True)
    names = getattr(dataset, "frame_names", None)
    for node in _nodes_of(graph, "latte-ros-label-recorder") if names else ():
        LabelStore(Path(str(node.parameters.get("out_dir", DEFAULT_OUT_DIR)))).name_frames(names)
    return graph


def _set_scan_odometry(graph: Graph, sequence: str, player_parameters: dict, out: TextIO) -> None:
    """Each tracker's ``scan_odometry`` left ``auto`` (or unset) made true where the player
    plays ``sequence`` (a sequence, else "") and its frames do not know the LiDAR's pose, else
    false: live, the poses come from ``odom_topic``."""
    trackers = [n for n in _nodes_of(graph, "latte-ros-box-tracker")
                if str(n.parameters.get("scan_odometry", "auto")).lower() == "auto"]
    if not trackers:
        return
    scans = False
    if sequence:
        from latte_ros.datasets import DatasetError, bag_options_of_player
        from latte_ros.source_info import describe_source, use_scan_odometry

        try:
            info = describe_source(sequence, 0, bag_options_of_player(player_parameters))
            scans = use_scan_odometry("auto", info)
        except (DatasetError, OSError, ValueError):
            pass  # the player names what is wrong with its source
    for node in trackers:
        node.parameters["scan_odometry"] = scans
    if scans:
        print(f"[launch] {sequence} has no poses: {', '.join(n.name for n in trackers)} takes the LiDAR's poses "
              f"from its scans (scan_odometry, KISS-ICP)", file=out, flush=True)


def run_graph(path: str | Path, overrides: dict[str, dict] | None = None) -> int:
    """``latte-ros launch GRAPH.yaml``: start, forward logs, stop, return the run's exit code."""
    try:
        run = GraphRun(fit_to_source(load_graph(path, overrides)))
        run.start()
    except GraphError as error:
        print(f"latte-ros launch: {error}", file=sys.stderr)
        return 2
    return run.wait()
