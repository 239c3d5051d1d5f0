"""config/lidar_esdf.yaml mirrors LidarEsdfConfig one to one, with the same defaults, and the node takes it."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from splatblox_ros.core.esdf import LidarEsdfConfig
from splatblox_ros.core.robot import config_dir


def _flat(cls, prefix: str) -> dict:
    out = {}
    for f in dataclasses.fields(cls):
        v = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(v):
            out.update(_flat(type(v), f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = v
    return out


def _params() -> dict:
    doc = yaml.safe_load((config_dir() / "lidar_esdf.yaml").read_text())
    return doc["lidar_esdf"]["ros__parameters"]


def test_yaml_mirrors_the_config_fields_and_defaults() -> None:
    p = _params()
    expected = _flat(LidarEsdfConfig, "esdf.")
    got = {k: v for k, v in p.items() if k.startswith("esdf.")}
    assert set(got) == set(expected)
    for k, v in expected.items():
        assert got[k] == pytest.approx(v), k
    text = (config_dir() / "lidar_esdf.yaml").read_text()
    for k in p:  # one comment per parameter
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(f"{k}:"))
        assert "#" in line, f"{k} has no comment"


@pytest.mark.ros
def test_node_starts_with_the_yaml(ros) -> None:
    from splatblox_ros.nodes.lidar_esdf import LidarEsdfNode  # noqa: PLC0415 - the node (rclpy) only in this test; the rest needs no ROS

    node = ros.make(LidarEsdfNode, _params())
    assert node.step.mapper.cfg.max_obstacle_height == pytest.approx(0.65 + 0.5)  # ghost height + margin
    assert node.step.mapper.shape == (800, 800)
