"""config/mppi_follower.yaml mirrors MppiConfig: every field present with its default, no stray keys."""

from __future__ import annotations

import dataclasses

import yaml

from splatblox_ros.core.mppi import MppiConfig
from splatblox_ros.core.robot import config_dir

NODE_ONLY = {"odometry_topic", "odometry_pose_frame", "tf_window_s", "tf_tolerance_s", "odometry_timeout_s",
             "controller_frequency", "use_twist_stamped", "visualize_rollouts",  # + the node's FollowerNodeConfig
             "global_costmap.publish_rate_hz"}  # and its GlobalCostmapIoConfig


def _flat(cfg, prefix=""):
    out = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(v):
            out.update(_flat(v, name + "."))
        else:
            out[name] = list(v) if isinstance(v, tuple) else v
    return out


def test_yaml_mirrors_config_defaults():
    params = yaml.safe_load((config_dir() / "mppi_follower.yaml").read_text())["mppi_follower"]["ros__parameters"]
    expected = _flat(MppiConfig())
    assert set(params) - NODE_ONLY == set(expected)
    for k, v in expected.items():
        if k == "robot":  # the graph's preset, the same in every node's YAML (test/ros/test_yaml_presets.py)
            continue
        assert params[k] == v, k
