"""Unknown parameters fail at start-up naming them (issue #20: ``-p inflation_radius:=-1.0`` on the
follower started normally, rclpy ignores undeclared names); every shipped YAML has none."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest
import yaml

from splatblox_ros.core.robot import config_dir, load_robot
from splatblox_ros.nodes.esdf_fusion import EsdfFusionNode
from splatblox_ros.ros.params import ParameterError, check_unknown_parameters, unknown_parameters
from test.ros.reliability_log import record

pytestmark = pytest.mark.ros

NODES = {"segmentation": "SegmentationNode", "lidar_esdf": "LidarEsdfNode", "gsplat_mapper": "GSplatMapperNode",
         "esdf_fusion": "EsdfFusionNode", "mppi_follower": "MppiFollowerNode", "sim": "SimNode"}


def _flat(d: dict, prefix: str = "") -> dict:
    """A params file's nested sections as the dotted names ROS gives them."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


@pytest.mark.parametrize("name", sorted(NODES))
def test_the_shipped_yaml_has_no_unknown_parameter(ros, name):
    params = _flat(yaml.safe_load((config_dir() / f"{name}.yaml").read_text())[name]["ros__parameters"])
    cls = getattr(importlib.import_module(f"splatblox_ros.nodes.{name}"), NODES[name])
    node = ros.make(cls, {**params, "robot": "ghost"})  # the launchers pass robot to every node
    rejected, tolerated = unknown_parameters(node)
    assert rejected == [], rejected
    assert set(tolerated) <= {"robot"}


def test_an_unknown_parameter_is_rejected_naming_it(ros):
    node = ros.make(EsdfFusionNode, {"fusion.windw_size": 3.0, "qos_overrides./fused_esdf.publisher.depth": 2})
    with pytest.raises(ParameterError, match="'fusion.windw_size'") as err:
        check_unknown_parameters(node)
    assert "qos_overrides" not in str(err.value)  # Jazzy's QoS overrides: warned by name, not rejected


def test_the_follower_with_an_unknown_parameter_exits_2_naming_it():
    p = subprocess.run([sys.executable, "-m", "splatblox_ros.nodes.mppi_follower", "--ros-args",
                        "--params-file", str(config_dir() / "mppi_follower.yaml"), "-p", "inflation_radius:=-1.0"],
                       capture_output=True, text=True, timeout=120)
    record("unknown parameter: mppi_follower -p inflation_radius:=-1.0", "start-up fails, exit 2, naming it",
           f"exit {p.returncode}: {p.stderr.strip().splitlines()[-1] if p.stderr.strip() else '(no message)'}",
           p.returncode == 2 and "'inflation_radius'" in p.stderr)
    assert p.returncode == 2, p.stderr[-2000:]
    assert "unknown parameter(s) 'inflation_radius'" in p.stderr and "Traceback" not in p.stderr


def test_the_front_region_is_the_robot_presets_not_a_node_parameter(ros, tmp_path):
    """One setting for the mapper and the fusion: ``front_region`` in the robot preset. The old
    per-node keys are rejected by name, and a preset's front region reaches both nodes' configs."""
    from splatblox_ros.nodes.gsplat_mapper import GSplatMapperNode  # noqa: PLC0415 - imports torch: only this test

    with pytest.raises(ParameterError, match="'fusion.front_depth'"):
        check_unknown_parameters(ros.make(EsdfFusionNode, {"fusion.front_depth": 3.0}))
    with pytest.raises(ParameterError, match="'traversability.front_width'"):
        check_unknown_parameters(ros.make(GSplatMapperNode, {"mapper.backend": "projected", "traversability.front_width": 6.0}))
    text = (config_dir() / "robots" / "ghost.yaml").read_text()
    preset = tmp_path / "ghost_f.yaml"
    preset.write_text(text.replace("front_region: {width: 8.0, depth: 4.0, rear: 1.0}", "front_region: {width: 6.0, depth: 3.0, rear: 0.5}"))
    assert load_robot(str(preset)).front_region.depth == 3.0
    fusion = ros.make(EsdfFusionNode, {"robot": str(preset)})
    mapper = ros.make(GSplatMapperNode, {"mapper.backend": "projected", "robot": str(preset)})
    for region in (fusion.step.cfg.region, mapper.mapper.trav.region):
        assert (region.width, region.depth, region.rear) == (6.0, 3.0, 0.5)
