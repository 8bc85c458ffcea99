"""A node process loads only the libraries its work needs: each of scipy (~50 MiB resident)
and cv2 (~25 MiB) is paid per process, and the graph runs six."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("scipy", "cv2", "filterpy", "onnxruntime")


def _loaded_after_import(module: str) -> list[str]:
    code = (f"import json, sys; import {module}; "
            f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    return json.loads(result.stdout.splitlines()[-1])


@pytest.mark.parametrize("node", ["label_recorder", "ground_segmentation", "player"])
def test_nodes_that_fit_nothing_load_no_fitting_or_image_library(node):
    """The recorder writes label files and a bag; before, it loaded scipy and filterpy (through
    the run's consensus and backfill, which prelabel runs in its own process) and cv2 (through
    the compressed-image codec), 136 MiB after imports against 53. The player loads cv2 only
    when its source has images to read, the ground node never."""
    assert _loaded_after_import(f"latte_ros.nodes.{node}") == []


def test_the_library_is_still_loaded_where_it_is_used():
    """The test above would pass for a module that imports nothing: the tracker fits boxes
    (scipy) in Kalman filters (filterpy)."""
    assert {"scipy", "filterpy"} <= set(_loaded_after_import("latte_ros.nodes.box_tracker"))
