"""``latte-ros evaluate DATA --mode oneclick [--json OUT]``."""

from __future__ import annotations

import argparse
import json
import sys

from latte_ros.datasets import DatasetError, open_dataset
from latte_ros.evaluation import evaluate_oneclick, format_table
from latte_ros.io_util import write_text_atomic


def run_evaluate(options: argparse.Namespace) -> int:
    try:
        dataset = open_dataset(options.data)
    except (DatasetError, FileNotFoundError) as error:
        print(f"latte-ros evaluate: {error}", file=sys.stderr)
        return 2
    if not getattr(dataset, "has_gt", False):
        print(f"latte-ros evaluate: {dataset.name} has no ground truth to evaluate against", file=sys.stderr)
        return 2
    report = evaluate_oneclick(dataset, max_frames=options.frames)
    print(format_table(report))
    if options.json:
        write_text_atomic(options.json, json.dumps(report, indent=2) + "\n")
        print(f"wrote {options.json}")
    return 0
