"""Shared fixtures: the real data in ../shared (skipped cleanly when absent), isolated ROS
contexts with their own domain id, small synthetic sequences."""

from __future__ import annotations

import itertools
import os
import random
from pathlib import Path

import pytest

SHARED = Path(os.environ.get("LATTE_SHARED", Path(__file__).resolve().parents[2] / "shared"))
DATA = SHARED / "data"
MODELS = SHARED / "models"

_domain_ids = itertools.count(random.Random(os.getpid()).randrange(1, 150))


def shared_path(*parts: str) -> Path:
    path = DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real data not available: {path} (../shared is absent on this machine)")
    return path


def next_domain_id() -> int:
    """A ROS domain id no other test of this run uses (0..232 are valid)."""
    return 1 + (next(_domain_ids) % 200)


@pytest.fixture
def domain_id() -> int:
    return next_domain_id()


@pytest.fixture
def ros_context(domain_id):
    """An isolated rclpy context on its own domain; shut down after the test."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    yield context
    if context.ok():
        rclpy.shutdown(context=context)


@pytest.fixture(scope="session")
def small_synthetic():
    from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig

    return Synthetic(SyntheticConfig(frames=4, azimuth_steps=900, seed=3))
