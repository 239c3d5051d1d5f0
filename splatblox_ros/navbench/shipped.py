"""The shipped configuration, read from the nodes' params files (``config/*.yaml``): what the
benchmark's methods run.

Each node's ``ros__parameters`` are mapped onto the core configs the node declares
(``declare_config(node, Cls, prefix)`` in ``splatblox_ros/nodes/*``), with the same field names and
nesting, by the YAML helpers of ``splatblox-frame`` (``datasets.frame.unflatten_params`` / ``override_fields``);
node I/O keys (topics, timeouts, frames) have no core counterpart and are ignored. A key that names
no field of its section is an error naming the file and the key, so a renamed field cannot be
silently dropped. The only things the benchmark sets on top are what a scenario dictates: the
robot preset (footprint, limits, camera, LiDAR) and the sensor rates.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

from splatblox_ros.core.costmap import InflationConfig
from splatblox_ros.core.esdf import GroundConfig, LidarEsdfConfig
from splatblox_ros.core.fusion import FusionConfig
from splatblox_ros.core.mppi import MppiConfig
from splatblox_ros.core.robot import FRONT_REGION_FIELDS
from splatblox_ros.core.robot import config_dir as package_config_dir
from splatblox_ros.core.segmentation.config import SegmentationConfig
from splatblox_ros.core.traversability import TraversabilityConfig
from splatblox_ros.core.traversability.pipeline import MapperConfig
from splatblox_ros.datasets.frame import override_fields, unflatten_params

#: node -> {parameter prefix: section of ShippedConfig}; "" = the node's unprefixed core fields
NODE_SECTIONS: dict[str, dict[str, str]] = {
    "lidar_esdf": {"esdf": "lidar_esdf"},
    "gsplat_mapper": {"mapper": "mapper", "gsplat": "gsplat", "traversability": "traversability", "ground": "ground"},
    "esdf_fusion": {"fusion": "fusion"},
    "mppi_follower": {"": "mppi"},
    "segmentation": {"": "segmentation"},
}
#: node -> its own (non-core) parameters the benchmark uses
NODE_EXTRAS = {"lidar_esdf": ("publish_size", "inflation_radius", "cost_scaling_factor"),
               "esdf_fusion": ("inflation_radius", "cost_scaling_factor")}


def _gsplat_default():
    from splatblox_ros.core.gsplat.config import GSplatConfig  # noqa: PLC0415 - core/gsplat pulls in torch

    return GSplatConfig()


@dataclass(frozen=True)
class ShippedConfig:
    """The core configs of the nodes as config/*.yaml ships them (``gsplat`` is a GSplatConfig).

    Attributes:
        lidar_esdf, lidar_publish_size, lidar_inflation: the ``lidar_esdf`` node's map, the side [m] of
            the robot-centred window it publishes (0: the whole map) and its costmap's inflation.
        mapper, gsplat, traversability, ground: the ``gsplat_mapper`` node's.
        fusion, fusion_inflation: the ``esdf_fusion`` node's.
        mppi: the ``mppi_follower`` node's (``robot`` is the scenario's, not the file's).
        segmentation: the ``segmentation`` node's.
        files: the params files read.
    """

    lidar_esdf: LidarEsdfConfig
    lidar_publish_size: float
    lidar_inflation: tuple[float, float]  # (inflation_radius [m], cost_scaling_factor [1/m])
    mapper: MapperConfig
    gsplat: Any
    traversability: TraversabilityConfig
    ground: GroundConfig
    fusion: FusionConfig
    fusion_inflation: tuple[float, float]
    mppi: MppiConfig
    segmentation: SegmentationConfig
    files: tuple[str, ...] = ()

    def inflation(self, which: str, inscribed_radius: float) -> InflationConfig:
        """The Nav2 inflation of ``which`` ("lidar_esdf" or "esdf_fusion") for a robot's inscribed radius."""
        r, k = self.lidar_inflation if which == "lidar_esdf" else self.fusion_inflation
        return InflationConfig(r, inscribed_radius, k)


def _params(path: Path, node: str) -> dict:
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})") from exc
    body = doc.get(node, {}) if isinstance(doc, dict) else {}
    params = body.get("ros__parameters") if isinstance(body, dict) else None
    if not isinstance(params, dict):
        raise ValueError(f"{path}: no '{node}: ros__parameters:' mapping")
    return params


def _sections(node: str, params: dict, table: dict[str, str]) -> dict[str, dict]:
    """The core fields of one node's params, by section (nested mappings as the configs nest)."""
    out: dict[str, dict] = {}
    for key, val in params.items():
        head, _, rest = str(key).partition(".")
        if head in table and rest:
            out.setdefault(table[head], {}).update(unflatten_params({rest: val}))
        elif "" in table:
            out.setdefault(table[""], {}).update(unflatten_params({key: val}))
    return out


def _fields(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def _core_only(values: dict, cfg) -> dict:
    """The keys of an unprefixed node section that are fields of the core config ``cfg``, nested
    sections included (the follower's own ``global_costmap.publish_rate_hz`` sits beside the core's
    ``global_costmap.*``); what is left are the node's own parameters, which the node itself checks
    (an unknown one fails its start-up: test/ros/test_unknown_params.py)."""
    out = {}
    for k, v in values.items():
        if k not in _fields(type(cfg)):
            continue
        sub = getattr(cfg, k)
        out[k] = _core_only(v, sub) if isinstance(v, dict) and dataclasses.is_dataclass(sub) else v
    return out


@lru_cache(maxsize=8)
def load_shipped(config_dir: str = "") -> ShippedConfig:
    """Read the nodes' params files in ``config_dir`` ("" = the package's config/); cached per folder."""
    root = Path(config_dir) if config_dir else package_config_dir()
    start: dict[str, Any] = {"lidar_esdf": LidarEsdfConfig(), "mapper": MapperConfig(), "gsplat": _gsplat_default(),
                             "traversability": TraversabilityConfig(), "ground": GroundConfig(), "fusion": FusionConfig(),
                             "mppi": MppiConfig(), "segmentation": SegmentationConfig()}
    extras: dict[str, dict] = {}
    files = []
    for node, table in NODE_SECTIONS.items():
        path = root / f"{node}.yaml"
        if not path.is_file():
            raise FileNotFoundError(f"shipped params file not found: {path}")
        files.append(str(path))
        params = _params(path, node)
        extras[node] = {k: params[k] for k in NODE_EXTRAS.get(node, ()) if k in params}
        for section, values in _sections(node, params, table).items():
            cur = start[section]
            if "" in table and table[""] == section:  # unprefixed: node I/O keys are not core fields
                values = _core_only(values, cur)
            front = sorted(set(values) & set(FRONT_REGION_FIELDS)) if section in ("traversability", "fusion") else []
            if front:  # as the node rejects it: the robot preset's front_region sets F for both nodes
                raise ValueError(f"{path}: {section}.{front[0]} is not a parameter: the front region is the robot "
                                 f"preset's front_region (config/robots/)")
            start[section] = override_fields(cur, values, f"{path}: {section}")
    le, fu = extras["lidar_esdf"], extras["esdf_fusion"]
    return ShippedConfig(
        lidar_publish_size=float(le.get("publish_size", 20.0)),
        lidar_inflation=(float(le.get("inflation_radius", 0.8)), float(le.get("cost_scaling_factor", 3.0))),
        fusion_inflation=(float(fu.get("inflation_radius", 0.8)), float(fu.get("cost_scaling_factor", 3.0))),
        files=tuple(files), **start)


__all__ = ["NODE_SECTIONS", "ShippedConfig", "load_shipped"]
