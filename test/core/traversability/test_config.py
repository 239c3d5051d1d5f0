"""config/gsplat_mapper.yaml mirrors the node's config dataclasses."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from splatblox_ros.core.esdf.ground import GroundConfig
from splatblox_ros.core.gsplat.config import GSplatConfig
from splatblox_ros.core.robot import FRONT_REGION_FIELDS
from splatblox_ros.core.sync import SyncConfig
from splatblox_ros.core.traversability import TraversabilityConfig
from splatblox_ros.core.traversability.pipeline import MapperConfig
from splatblox_ros.core.traversability.volume import ProjectedVolumeConfig

YAML = Path(__file__).resolve().parents[3] / "config" / "gsplat_mapper.yaml"
# Our own configs must be complete in the YAML; other areas' (gsplat, ground) may list a subset.
REQUIRED = {"mapper": MapperConfig, "traversability": TraversabilityConfig, "projected": ProjectedVolumeConfig,
            "sync": SyncConfig}
OPTIONAL = {"gsplat": GSplatConfig, "ground": GroundConfig}
TF_PARAMS = {"odometry_topic", "odometry_pose_frame", "tf_window_s", "tf_tolerance_s", "odometry_timeout_s"}
GRAPH_PARAMS = {"robot"}  # ros.params.RobotParams


@pytest.fixture(scope="module")
def params():
    doc = yaml.safe_load(YAML.read_text())
    assert list(doc) == ["gsplat_mapper"]
    return doc["gsplat_mapper"]["ros__parameters"]


def test_every_key_is_a_config_field_and_valid(params):
    pytest.importorskip("rclpy")
    from splatblox_ros.nodes.gsplat_mapper import MapperIoConfig  # noqa: PLC0415 - the node module (rclpy, torch) only for this test

    groups: dict[str, dict] = {}
    top = {}
    for key, value in params.items():
        if "." in key:
            prefix, name = key.split(".", 1)
            groups.setdefault(prefix, {})[name] = value
        else:
            top[key] = value
    io_fields = {f.name for f in dataclasses.fields(MapperIoConfig)}
    assert set(top) <= io_fields | TF_PARAMS | GRAPH_PARAMS, set(top) - io_fields - TF_PARAMS - GRAPH_PARAMS
    assert io_fields <= set(top), io_fields - set(top)
    MapperIoConfig(**{k: v for k, v in top.items() if k in io_fields})
    for prefix, cls in {**REQUIRED, **OPTIONAL}.items():
        fields = {f.name for f in dataclasses.fields(cls)} - set(FRONT_REGION_FIELDS)  # the robot preset's
        given = groups.pop(prefix, {})
        assert set(given) <= fields, f"{prefix}: unknown {set(given) - fields}"
        if prefix in REQUIRED:
            assert fields <= set(given), f"{prefix}: missing {fields - set(given)}"
        cls(**given)  # the YAML values pass the config's validation
    assert not groups, f"unknown parameter groups {list(groups)}"


def test_every_line_with_a_parameter_has_a_comment():
    for line in YAML.read_text().splitlines():
        s = line.strip()
        if not s or s.startswith("#") or s.endswith(":") or s.startswith("odometry_topic"):
            continue
        assert "#" in s, f"no comment on: {line}"
