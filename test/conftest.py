"""Shared test fixtures: isolated DDS domain per test process, paths to ../shared/data."""

from __future__ import annotations

import os
import random
from pathlib import Path

import pytest

from splatblox_ros.ros.dds import dds_env

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SPLATBLOX_SHARED_DATA", REPO.parent / "shared" / "data"))

# Every test process gets its own DDS domain and localhost-only discovery, so parallel workers,
# parallel CI jobs and a developer's running graph cannot hear each other. The pytest-xdist controller
# draws a random base once (its environment is inherited by the workers); each worker gwN then takes
# base + N. Set before any rclpy context is created (rclpy reads these at init). Fast DDS domain ids
# must stay below 233 for its port arithmetic.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
os.environ.setdefault("SPLATBLOX_TEST_DOMAIN_BASE", str(random.SystemRandom().randint(1, 200)))
_worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
_index = int(_worker[2:]) if _worker.startswith("gw") and _worker[2:].isdigit() else 0
os.environ["ROS_DOMAIN_ID"] = str((int(os.environ["SPLATBLOX_TEST_DOMAIN_BASE"]) + _index - 1) % 230 + 1)
# The large-data Fast DDS profile, as splatblox-launch gives its children (ros/dds.py): without it
# best-effort LiDAR clouds between processes are mostly lost.
os.environ.update(dds_env())


def shared_data(*parts: str) -> Path:
    """A path under ../shared/data, or skip the test with the reason when it is absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real data not available: {p} is missing (clone with ../shared/data to run this test)")
    return p


@pytest.fixture
def kitti_object():
    return shared_data("kitti_object")


@pytest.fixture
def semantickitti_seq00():
    return shared_data("semantickitti_seq00", "sequences", "00")


@pytest.fixture
def ros():
    """A :class:`test.rosutil.RosHarness`: real rclpy on loopback DDS, closed after the test."""
    from test.rosutil import RosHarness  # noqa: PLC0415 - rclpy only for the ROS tests

    h = RosHarness()
    try:
        yield h
    finally:
        h.close()
