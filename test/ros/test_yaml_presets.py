"""Every node's shipped YAML names the same robot preset (issue #20: the follower's said jackal while
the rest said ghost, so ``ros2 run ... --params-file`` gave a Jackal follower on a Ghost graph)."""

from __future__ import annotations

import yaml

from splatblox_ros.core.robot import config_dir


def _params() -> dict[str, dict]:
    out = {}
    for p in sorted(config_dir().glob("*.yaml")):
        doc = yaml.safe_load(p.read_text())
        if isinstance(doc, dict) and len(doc) == 1:
            (node, body), = doc.items()
            if isinstance(body, dict) and "ros__parameters" in body:
                out[node] = body["ros__parameters"]
    return out


def test_every_node_yaml_names_the_same_robot_preset():
    params = _params()
    assert {"segmentation", "lidar_esdf", "gsplat_mapper", "esdf_fusion", "mppi_follower", "sim"} <= set(params)
    robots = {node: p.get("robot") for node, p in params.items() if node != "segmentation" or "robot" in p}
    assert len(set(robots.values())) == 1, robots


def test_the_odometry_settings_agree_across_nodes():
    params = _params()
    for key in ("odometry_topic", "odometry_timeout_s", "tf_tolerance_s"):
        seen = {node: p[key] for node, p in params.items() if key in p}
        assert len(set(seen.values())) <= 1, (key, seen)
