"""The package builds with colcon as an ament_python package and installs what `ros2 run` needs."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).with_name("colcon")
NODES = ["segmentation", "gsplat_mapper", "lidar_esdf", "esdf_fusion", "mppi_follower", "sim"]


@pytest.mark.slow
def test_colcon_build_installs_executables_config_and_launch(tmp_path):
    if not COLCON.exists():
        pytest.fail(f"colcon is part of the pinned requirements but {COLCON} is missing")
    src = tmp_path / "src" / "splatblox_ros"
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=REPO, capture_output=True,
                           text=True, check=True).stdout.split()
    for f in files:
        if (REPO / f).is_file():
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / f, src / f)
    p = subprocess.run([str(COLCON), "build", "--packages-select", "splatblox_ros"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    inst = tmp_path / "install" / "splatblox_ros"
    for n in NODES:  # where `ros2 run splatblox_ros <node>` looks
        assert (inst / "lib" / "splatblox_ros" / n).is_file(), n
    share = inst / "share" / "splatblox_ros"
    assert (share / "package.xml").is_file() and (share / "launch" / "splatblox.launch.py").is_file()
    assert (share / "config" / "robots" / "ghost.yaml").is_file() and (share / "config" / "fastdds_large_data.xml").is_file()
    assert (inst / "share" / "ament_index" / "resource_index" / "packages" / "splatblox_ros").is_file()
    # the installed package finds its config through the ament index, not the source tree
    site = next((inst / "lib").glob("python3*/site-packages"))
    code = "from splatblox_ros.core.robot import config_dir, load_robot; print(config_dir()); print(load_robot('jackal').name)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                       env={"PYTHONPATH": str(site), "AMENT_PREFIX_PATH": str(inst), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    assert str(share / "config") in r.stdout and "jackal" in r.stdout
