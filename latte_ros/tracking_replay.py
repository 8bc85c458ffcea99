"""Steps that can be redone: a person's box that comes after its frame was tracked.

Live, a person clicks on a frame they are looking at, or on one of the frames before it
(click_to_box keeps the last 20 and answers against the one clicked). By the time the box
comes, the tracker may have stepped that frame, and the ones after it. A tracker cannot step
back in time, and a click dropped there is the person's work lost: the frame's labels keep
the machine's box, and the frames after it never learn of the click.

``ReplayTracker`` remembers the last ``depth`` steps: each one's inputs (boxes, non-ground
cloud, pose) and the tracker's state before it. A box for a remembered frame joins that
frame's step, as it would have, had it come in time (a person's boxes are associated before
the machine's: ``BoxTracker._associate_and_update``); that step and every step after it are
redone from the state before it. The caller publishes the redone steps' boxes, and the
label recorder writes those frames again.

Only a person's boxes (source not in ``MACHINE_SOURCES``) are taken late: a machine's box
with an earlier stamp is a source that started over (a bag played again), and the tracker
resets on it (``TrackerConfig.loop_reset_s``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from latte_ros.labels import LabelRecord
from latte_ros.tracking import MACHINE_SOURCES, BoxTracker, TrackerState, TrackerStep
from latte_ros.tracking_refit import RefitConfig, step_with_refits


class LateError(ValueError):
    """A late box that cannot be taken: its frame is older than the remembered steps."""


@dataclass(frozen=True)
class StepInputs:
    """What one step took: its stamp (ns), boxes (sensor frame), non-ground cloud (sensor
    frame; None: no re-fits) and the LiDAR's pose (None: the sensor frame)."""

    stamp_ns: int
    measured: list[LabelRecord]
    nonground_xyz: np.ndarray | None = None
    T_world_from_sensor: np.ndarray | None = None

    def compact(self) -> StepInputs:
        """These inputs with the cloud held in float32 where that loses nothing (a cloud read
        from a PointCloud2 or a KITTI scan is float32 widened): the history holds 20 clouds,
        33 MiB of kitti_raw's in float64, 16.5 in float32."""
        cloud = self.nonground_xyz
        if cloud is None or cloud.dtype != np.float64:
            return self
        narrow = cloud.astype(np.float32)
        return replace(self, nonground_xyz=narrow) if np.array_equal(narrow, cloud) else self

    def widened(self) -> StepInputs:
        """These inputs with a compacted cloud in float64 again, as the step first took it."""
        cloud = self.nonground_xyz
        return self if cloud is None or cloud.dtype != np.float32 else replace(
            self, nonground_xyz=cloud.astype(np.float64))


@dataclass(frozen=True)
class _Remembered:
    inputs: StepInputs
    before: TrackerState


class ReplayTracker:
    """``step_with_refits`` on ``tracker``, remembering the last ``depth`` steps so that a
    person's box for one of their frames (``late``) can still join its step."""

    def __init__(self, tracker: BoxTracker, depth: int = 20, near_m: float = 2.0,
                 refit: RefitConfig = RefitConfig()) -> None:
        if depth < 0:
            raise ValueError(f"replay depth must be 0 or more steps, got {depth}")
        self.tracker = tracker
        self.depth = depth
        self.near_m = near_m
        self.refit = refit
        self.history: deque[_Remembered] = deque(maxlen=depth or None)

    def step(self, inputs: StepInputs) -> TrackerStep:
        """One step, remembered. A step with an earlier stamp than the tracker's is the
        tracker's to answer: it ignores it (not remembered) or, for a source that started
        over, resets (the steps before are forgotten)."""
        if self.depth:
            resets = self.tracker.starts_over(inputs.stamp_ns)
            if resets:
                self.history.clear()
            if resets or self.tracker.stamp_ns is None or inputs.stamp_ns >= self.tracker.stamp_ns:
                self.history.append(_Remembered(inputs.compact(), self.tracker.snapshot()))
        return self._run(inputs)

    def is_late(self, stamp_ns: int, measured: list[LabelRecord]) -> bool:
        """Whether these boxes are a person's, for a frame the tracker has stepped already
        (or passed: a frame whose own step never came)."""
        return (self.tracker.stamp_ns is not None and stamp_ns <= self.tracker.stamp_ns and bool(measured)
                and all(r.source not in MACHINE_SOURCES for r in measured))

    def late(self, stamp_ns: int, measured: list[LabelRecord], nonground_xyz: np.ndarray | None = None,
             T_world_from_sensor: np.ndarray | None = None) -> list[TrackerStep]:
        """Take a person's boxes for an earlier frame into its step and redo the steps from
        there on; the redone steps, oldest first. A frame the tracker passed without a step of
        its own gets one, with ``nonground_xyz`` and ``T_world_from_sensor`` (its cloud and
        pose). Raises LateError when the frame is older than the remembered steps."""
        first = next((k for k, r in enumerate(self.history) if r.inputs.stamp_ns >= stamp_ns), None)
        if first is None or (first == 0 and self.history[0].inputs.stamp_ns != stamp_ns):
            oldest = f"{self.history[0].inputs.stamp_ns}" if self.history else "none"
            raise LateError(f"stamp {stamp_ns} is older than the last {len(self.history)} tracked frames "
                            f"(the oldest: {oldest}; replay_depth {self.depth})")
        redone = list(self.history)[first:]
        if redone[0].inputs.stamp_ns == stamp_ns:
            own = redone[0].inputs
            redone[0] = replace(redone[0], inputs=replace(own, measured=own.measured + list(measured)))
        else:  # its frame's own step never came (its proposals were lost): it gets one now
            redone.insert(0, _Remembered(StepInputs(stamp_ns, list(measured), nonground_xyz,
                                                    T_world_from_sensor).compact(), redone[0].before))
        for _ in range(len(self.history) - first):
            self.history.pop()
        self.tracker.restore(redone[0].before)
        results = []
        for remembered in redone:
            self.history.append(_Remembered(remembered.inputs, self.tracker.snapshot()))
            results.append(self._run(remembered.inputs.widened()))
        return results

    def _run(self, inputs: StepInputs) -> TrackerStep:
        return step_with_refits(self.tracker, inputs.stamp_ns, inputs.measured, inputs.nonground_xyz, self.near_m,
                                self.refit, inputs.T_world_from_sensor)
