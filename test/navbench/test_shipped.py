"""The benchmark runs the shipped configuration: config/*.yaml, read by navbench.shipped, reaches the methods."""

from __future__ import annotations

import shutil
from dataclasses import replace

import pytest
import yaml

from splatblox_ros.core.robot import config_dir, load_robot
from splatblox_ros.navbench.config import BenchConfig, MethodConfig
from splatblox_ros.navbench.methods import make_method
from splatblox_ros.navbench.shipped import NODE_SECTIONS, load_shipped


def _params(node: str) -> dict:
    return yaml.safe_load((config_dir() / f"{node}.yaml").read_text())[node]["ros__parameters"]


def _get(obj, dotted: str):
    """The core field at ``dotted``, or None where it names none (a node's own key in a core section)."""
    for part in dotted.split("."):
        if not hasattr(obj, part):
            return None
        obj = getattr(obj, part)
    return obj


def test_every_core_key_of_the_shipped_files_is_what_the_loader_returns():
    sh = load_shipped()
    checked = 0
    for node, table in NODE_SECTIONS.items():
        for key, val in _params(node).items():
            head, _, rest = key.partition(".")
            if head in table and rest:
                got = _get(getattr(sh, table[head]), rest)
            elif "" in table and hasattr(getattr(sh, table[""]), head):
                got = _get(getattr(sh, table[""]), key)
            else:
                continue  # node I/O keys (topics, timeouts) have no core field
            if isinstance(val, dict):
                continue  # nested mappings are checked key by key below their own names
            if got is None and (node, key) == ("mppi_follower", "global_costmap.publish_rate_hz"):
                continue  # the follower node's own knob beside the core's global_costmap.*
            assert (list(got) if isinstance(got, tuple) else got) == val, (node, key, got, val)
            checked += 1
    assert checked > 150  # the mapper, fusion, follower, LiDAR ESDF and segmentation sections all read
    assert sh.lidar_publish_size == _params("lidar_esdf")["publish_size"]


def test_a_changed_params_file_reaches_the_methods(tmp_path):
    """A copy of config/ with other values: the methods' cores run them (nothing benchmark-only on top)."""
    for f in config_dir().glob("*.yaml"):
        shutil.copy(f, tmp_path / f.name)
    shutil.copytree(config_dir() / "robots", tmp_path / "robots")
    p = tmp_path / "gsplat_mapper.yaml"
    p.write_text(p.read_text().replace("traversability.lethal_min_size: 0.0", "traversability.lethal_min_size: 0.07")
                 .replace("gsplat.max_iterations: 10", "gsplat.max_iterations: 3"))
    p = tmp_path / "mppi_follower.yaml"
    p.write_text(p.read_text().replace("batch_size: 2000", "batch_size: 321"))
    p = tmp_path / "lidar_esdf.yaml"
    p.write_text(p.read_text().replace("esdf.min_obstacle_height: 0.15", "esdf.min_obstacle_height: 0.25"))
    cfg = BenchConfig(method=MethodConfig(config_dir=str(tmp_path)))
    robot = load_robot("ghost")
    ours = make_method("ours_all", robot, cfg)
    assert ours.mapper.trav.lethal_min_size == 0.07
    assert ours.gsplat_cfg.max_iterations == 3 and ours.ctrl.cfg.batch_size == 321
    assert ours.esdf_mapper.cfg.min_obstacle_height == 0.25
    assert make_method("lidar_esdf", robot, cfg).ctrl.cfg.batch_size == 321
    # the shipped package values by default, and the scenario's robot, not the file's
    shipped = load_shipped()
    default = make_method("ours_all", robot, BenchConfig())
    assert default.ctrl.cfg == replace(shipped.mppi, robot="ghost")
    assert default.fusion_cfg == shipped.fusion and default.gsplat_cfg.max_iterations == shipped.gsplat.max_iterations
    off = make_method("ours_all", robot, replace(cfg, method=replace(cfg.method, optimisation=False)))
    assert off.gsplat_cfg.max_iterations == 0  # the ablation row


def test_an_unknown_key_in_a_params_file_names_the_file_and_the_key(tmp_path):
    for f in config_dir().glob("*.yaml"):
        shutil.copy(f, tmp_path / f.name)
    p = tmp_path / "esdf_fusion.yaml"
    p.write_text(p.read_text().replace("fusion.window_size:", "fusion.window_sise:"))
    with pytest.raises(ValueError, match=r"esdf_fusion.yaml.*window_sise"):
        load_shipped(str(tmp_path))
