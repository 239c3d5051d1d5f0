"""The lint rule that keeps core/ ROS-free, and the benchmark harness's record format."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from splatblox_ros.benchmarks import DATA_ENV
from splatblox_ros.benchmarks.frame import _data_root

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


def test_benchmarks_without_their_data_are_skipped_with_the_reason_and_do_not_fail(tmp_path):
    """A fresh clone has no ../shared/data: ``make bench`` must list the frame benchmarks as skipped and exit 0."""
    empty = tmp_path / "no_data"
    empty.mkdir()
    out = tmp_path / "b.json"
    p = subprocess.run([sys.executable, "-m", "splatblox_ros.tools.bench", "frame", "--data", str(empty), "--json", str(out)],
                       capture_output=True, text=True, timeout=120, cwd=REPO)
    assert p.returncode == 0, p.stdout + p.stderr
    recs = {r["name"]: r for r in json.loads(out.read_text())}
    assert set(recs) == {"frame.kitti_gsplat", "frame.kitti_projected"}
    for name, r in recs.items():
        assert "median_ms" not in r and "error" not in r
        assert f"no KITTI object data at {empty}" in r["skipped"], r
        assert f"{name}" in p.stdout and f"skipped: no KITTI object data at {empty}" in p.stdout
    assert "0 ran, 2 skipped, 0 failed" in p.stdout
    bad = subprocess.run([sys.executable, "-m", "splatblox_ros.tools.bench", "frame", "--data", str(empty / "nope")],
                         capture_output=True, text=True, timeout=60, cwd=REPO)
    assert bad.returncode == 2 and "not a folder" in bad.stderr


def test_the_data_option_accepts_the_data_root_or_a_kitti_object_folder(kitti_object, monkeypatch):
    for given in (kitti_object.parent, kitti_object):
        monkeypatch.setenv(DATA_ENV, str(given))
        assert _data_root() == kitti_object
