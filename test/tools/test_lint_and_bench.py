"""The lint rule that keeps core/ ROS-free, and the benchmark harness's record format."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
RUFF = Path(sys.executable).with_name("ruff")


@pytest.mark.parametrize(
    "code",
    ["from rclpy.node import Node\n", "import sensor_msgs.msg\n", "from splatblox_ros.convert import pointcloud\n"],
)
def test_ros_imports_in_core_fail_the_lint(code):
    p = subprocess.run(
        [str(RUFF), "check", "--stdin-filename", "splatblox_ros/core/newfile.py", "-"],
        input=code,
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert p.returncode != 0 and "TID251" in p.stdout


def test_the_same_import_outside_core_is_allowed():
    p = subprocess.run(
        [str(RUFF), "check", "--select", "TID251", "--stdin-filename", "splatblox_ros/nodes/newfile.py", "-"],
        input="from rclpy.node import Node\n\nNode\n",
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert p.returncode == 0, p.stdout


def test_bench_harness_writes_records(tmp_path):
    out = tmp_path / "b.json"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "splatblox_ros.tools.bench",
            "convert.os1_cloud_to_numpy",
            "--repeats",
            "3",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert p.returncode == 0, p.stderr
    (rec,) = json.loads(out.read_text())
    assert set(rec) >= {"name", "median_ms", "reference", "reference_ms", "ratio", "target_ms", "machine"}
    assert rec["median_ms"] > 0 and rec["reference_ms"] > 0
    assert rec["ratio"] == pytest.approx(rec["median_ms"] / rec["reference_ms"], rel=0.01)
    assert set(rec["machine"]) >= {"cores", "cpu", "torch_threads"}
    bad = subprocess.run(
        [sys.executable, "-m", "splatblox_ros.tools.bench", "no_such_bench"], capture_output=True, text=True, cwd=REPO
    )
    assert bad.returncode == 2 and "unknown benchmark" in bad.stderr
