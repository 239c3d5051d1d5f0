"""Start-up and input errors of issue #20 that named nothing or were accepted: ``gsplat.device:=cuda``
without CUDA, a CLIPSeg ``model_path`` that looks like a hub id (no download), a goal inside a
rigid obstacle given before a costmap covered it."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry

from splatblox_ros.convert.geometry import odometry_from_transform, pose_stamped
from splatblox_ros.convert.occupancy import costmap_to_occupancy
from splatblox_ros.convert.time import make_header
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.segmentation.clipseg import resolve_model_path
from splatblox_ros.core.transforms import pose2d
from splatblox_ros.nodes.mppi_follower import GOAL_SUB_QOS, MppiFollowerNode
from splatblox_ros.ros.params import ParameterError, check_device
from splatblox_ros.ros.qos import MAP_QOS, ODOMETRY_QOS
from test.ros.reliability_log import record

no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA: the error cannot happen")


@no_cuda
def test_cuda_without_cuda_names_the_parameter():
    with pytest.raises(ParameterError, match="parameter 'gsplat.device' is 'cuda' but CUDA is not available"):
        check_device("gsplat.device", "cuda")
    check_device("gsplat.device", "cpu")


@no_cuda
@pytest.mark.ros
def test_the_mapper_with_cuda_without_cuda_exits_2_naming_it():
    p = subprocess.run([sys.executable, "-m", "splatblox_ros.nodes.gsplat_mapper", "--ros-args", "-p", "gsplat.device:=cuda"],
                       capture_output=True, text=True, timeout=180)
    last = p.stderr.strip().splitlines()[-1] if p.stderr.strip() else "(no message)"
    record("gsplat_mapper -p gsplat.device:=cuda on a machine without CUDA", "exit 2 naming gsplat.device",
           f"exit {p.returncode}: {last}", p.returncode == 2 and "gsplat.device" in p.stderr)
    assert p.returncode == 2 and "parameter 'gsplat.device'" in p.stderr and "Traceback" not in p.stderr, p.stderr[-2000:]


def test_a_hub_id_that_is_no_local_folder_is_a_clear_error_not_a_download(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # "someone/clipseg" is no folder here
    import transformers  # noqa: PLC0415 - transformers only for this test

    def no_download(*a, **k):
        raise AssertionError("from_pretrained called: it would try the hub")

    monkeypatch.setattr(transformers.CLIPSegForImageSegmentation, "from_pretrained", no_download)
    with pytest.raises(FileNotFoundError, match="'someone/clipseg' is not a local folder") as err:
        resolve_model_path("someone/clipseg")
    record("CLIPSeg clipseg.model_path:=someone/clipseg (no such folder)", "a clear local-folder error, no download",
           str(err.value)[:90] + "...", True)
    (tmp_path / "someone" / "clipseg").mkdir(parents=True)
    (tmp_path / "someone" / "clipseg" / "config.json").write_text("{}")
    assert resolve_model_path("someone/clipseg") == "someone/clipseg"  # a real relative folder is fine


@pytest.mark.ros
def test_a_goal_inside_an_obstacle_given_before_the_costmap_is_rejected_when_it_arrives(ros):
    node = ros.make(MppiFollowerNode, {"robot": "ghost", "batch_size": 64})
    pub_odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
    pub_map = ros.publisher(OccupancyGrid, "/fused_costmap", MAP_QOS)
    pub_goal = ros.publisher(PoseStamped, "/goal_pose", GOAL_SUB_QOS)
    assert ros.wait_for_subscribers(pub_odom) and ros.wait_for_subscribers(pub_map) and ros.wait_for_subscribers(pub_goal)
    now = ros.probe.get_clock().now().nanoseconds
    pub_odom.publish(odometry_from_transform(pose2d(0, 0, 0), make_header("odom", now), "base_link"))
    pub_goal.publish(pose_stamped(pose2d(2.7, 0.0, 0.0), make_header("odom", now)))  # no costmap yet: accepted
    assert ros.wait_for(lambda: node._ctrl.state == "following", 5.0)
    grid = Grid2D.centred((0.0, 0.0), 10.0, 10.0, 0.05, fill=0, dtype=np.uint8)
    grid.data[:, 150:160] = 254  # a rigid wall at x = 2.5..3.0: the goal is inside it
    pub_map.publish(costmap_to_occupancy(grid, make_header("odom", now)))
    ok = ros.wait_for(lambda: node._ctrl.state == "idle", 5.0)
    record("goal inside a rigid obstacle, sent before the first costmap", "rejected when a costmap covers it; zero command",
           f"follower state '{node._ctrl.state.value}', goal_rejected drops {node._diag.drops.get('goal_rejected', 0)}", ok)
    assert ok and node._diag.drops.get("goal_rejected") == 1
    # a free goal given before the costmap stays
    pub_goal.publish(pose_stamped(pose2d(1.0, 1.0, 0.0), make_header("odom", now)))
    assert ros.wait_for(lambda: node._ctrl.state == "following", 5.0)
    pub_map.publish(costmap_to_occupancy(grid, make_header("odom", now + 1)))
    ros.wait_for(lambda: False, timeout=0.5)
    assert node._ctrl.state == "following"
