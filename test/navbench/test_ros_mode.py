"""``splatblox-navbench --ros``: the node graph (separate processes) against the sim node over DDS.

S1 seed 0 with "ours, all Gaussian points": segmentation, LiDAR ESDF, GSplat mapper, fusion and the
MPPI follower drive the simulated Ghost through the overgrown passage to the goal, as the
in-process trial of the same seed does; the judge reads only what the sim publishes.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from splatblox_ros.core.robot import load_robot
from splatblox_ros.navbench.config import BenchConfig
from splatblox_ros.navbench.ros_mode import graph_for, robot_argument, sim_params
from splatblox_ros.tools.navbench import main


def test_each_method_maps_to_its_node_graph_with_the_shipped_settings():
    cfg = BenchConfig()
    assert [g.node for g in graph_for("lidar_esdf", cfg)] == ["lidar_esdf", "mppi_follower"]
    ours = {g.node: g for g in graph_for("ours_means", cfg)}
    assert list(ours) == ["segmentation", "lidar_esdf", "gsplat_mapper", "esdf_fusion", "mppi_follower"]
    # the shipped YAML only: the method's own sample fraction, nothing else
    assert ours["gsplat_mapper"].params == ("mapper.sample_fraction:=0.0",)
    assert all(not g.params for g in graph_for("ours_all", cfg))
    assert not ours["mppi_follower"].remaps
    abl = {g.node: g for g in graph_for("ours_all", replace(cfg, method=replace(cfg.method, front_depth=2.0, optimisation=False)))}
    assert set(abl["gsplat_mapper"].params) == {"gsplat.max_iterations:=0"}
    assert abl["esdf_fusion"].params == ()
    sim = sim_params("S2", 1003, cfg)
    assert "seed:=1003" in sim and f"odometry.scale_std:={cfg.odometry.scale_std}" in sim
    assert graph_for("lidar_esdf", cfg)[-1].remaps == ("fused_costmap:=/lidar_esdf/costmap",)
    with pytest.raises(ValueError, match="DWA has no node"):
        graph_for("dwa", cfg)
    assert main(["--ros", "--methods", "dwa"]) == 2


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.serial
def test_the_node_graph_reaches_the_s1_goal_like_the_in_process_trial(tmp_path):
    rc = main(["--ros", "--scenarios", "S1", "--methods", "ours_all", "--seeds", "0", "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    records = json.loads((tmp_path / "ros_results.json").read_text())["records"]
    local, ros = (next(r for r in records if r["mode"] == m) for m in ("in_process", "ros"))
    logs = "\n".join(p.read_text()[-800:] for p in (tmp_path / "logs").rglob("*.log"))
    assert ros["outcome"] == "reached", f"{ros}\n{logs}"
    assert local["outcome"] == "reached", local
    # same rules, same scene: the two runs take about the same time and path (the ROS graph runs the
    # camera at 640 x 480 and the nodes on the wall clock, so not exactly)
    assert abs(ros["time_s"] - local["time_s"]) < 0.35 * local["time_s"], (local, ros)
    assert abs(ros["path_length"] - local["path_length"]) < 0.25 * local["path_length"], (local, ros)
    assert "Outcomes agree in 1 of 1" in (tmp_path / "ros_report.md").read_text()


def test_the_front_depth_ablation_runs_a_copy_of_the_robot_preset(tmp_path):
    cfg = BenchConfig()
    assert robot_argument(cfg, tmp_path) == "ghost" and not list(tmp_path.iterdir())
    path = robot_argument(replace(cfg, method=replace(cfg.method, front_depth=2.0)), tmp_path)
    ablated, shipped = load_robot(path), load_robot("ghost")
    assert ablated.front_region == replace(shipped.front_region, depth=2.0)
    assert ablated.name == shipped.name and ablated.footprint_polygon().tolist() == shipped.footprint_polygon().tolist()
    assert np.array_equal(ablated.T_base_camera, shipped.T_base_camera) and ablated.limits == shipped.limits
