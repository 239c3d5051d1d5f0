"""The local map, one object: LiDAR ESDF + front-region traversability ESDF -> fused ESDF -> Nav2 costmap.

The graph runs the steps in three processes that talk over DDS; navbench's methods and
``splatblox-frame`` run them in one. All of them call the steps below, built from one
``LocalMapConfig``, so what they compute cannot differ:

1. ``LidarStep`` (the ``lidar_esdf`` node): integrate a scan into the rolling LiDAR ESDF
   (``core.esdf.LidarEsdfMapper``); the ESDF passed on is the robot-centred window of side
   ``lidar_publish_size`` (0: the whole map), its costmap (``lidar_esdf/costmap``) has
   ``lidar_inflation``.
2. the traversability step (the ``gsplat_mapper`` node): ``make_traversability_mapper`` builds the
   cost volume and ``core.traversability.pipeline.TraversabilityMapper``; ``scan_in_odom`` is the
   scan as that node hands it over (float32 points transformed in float32).
3. ``FusionStep`` (the ``esdf_fusion`` node): ``core.fusion.fuse`` at the LiDAR ESDF's stamp, then
   the fused ESDF's costmap (``/fused_costmap``) with ``fusion_inflation`` and no semantic layer:
   the semantic cost reaches the costmap only through the GSplat distance (capped at
   ``(1 - c) d_max``), as the graph publishes it.

``LocalMapPipeline`` holds all three for in-process users (navbench, ``splatblox-frame``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.costmap import InflationConfig, costmap_from_esdf
from splatblox_ros.core.esdf import GroundConfig, LidarEsdfConfig, LidarEsdfMapper
from splatblox_ros.core.fusion import FusionConfig, FusionResult, fuse
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.transforms import apply
from splatblox_ros.core.traversability import TraversabilityConfig
from splatblox_ros.core.traversability.pipeline import MapperConfig, TraversabilityMapper
from splatblox_ros.core.traversability.volume import ProjectedVolumeConfig, make_cost_volume


@dataclass(frozen=True)
class LocalMapConfig:
    """Every setting of the local map, by the node that declares it.

    Attributes:
        lidar_esdf, lidar_publish_size, lidar_inflation: the ``lidar_esdf`` node's ``esdf.*``, its
            ``publish_size`` [m] ([0, 1000], 0: the whole map) and its costmap's inflation.
        mapper, gsplat, traversability, ground, projected: the ``gsplat_mapper`` node's sections
            (``gsplat`` a GSplatConfig, None: its defaults; torch is imported only for that volume).
        fusion, fusion_inflation: the ``esdf_fusion`` node's ``fusion.*`` and its costmap's inflation.
    """

    lidar_esdf: LidarEsdfConfig = field(default_factory=LidarEsdfConfig)
    lidar_publish_size: float = 20.0
    lidar_inflation: InflationConfig = field(default_factory=InflationConfig)
    mapper: MapperConfig = field(default_factory=MapperConfig)
    gsplat: Any = None
    traversability: TraversabilityConfig = field(default_factory=TraversabilityConfig)
    ground: GroundConfig = field(default_factory=GroundConfig)
    projected: ProjectedVolumeConfig = field(default_factory=ProjectedVolumeConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    fusion_inflation: InflationConfig = field(default_factory=InflationConfig)

    def __post_init__(self) -> None:
        check_range("lidar_publish_size", self.lidar_publish_size, 0.0, 1000.0, unit="m")


def scan_in_odom(points_lidar: np.ndarray, T_odom_lidar: np.ndarray) -> np.ndarray:
    """[N, 3] float32 scan in odom, as the ``gsplat_mapper`` node gives it to the mapper (the
    float32 points transformed in float32)."""
    return apply(T_odom_lidar, np.asarray(points_lidar, dtype=np.float32)).astype(np.float32)


class LidarStep:
    """The ``lidar_esdf`` node's computation: the rolling LiDAR ESDF, its published window and costmap."""

    def __init__(self, cfg: LidarEsdfConfig, robot_height: float, publish_size: float = 20.0,
                 inflation: InflationConfig | None = None) -> None:
        check_range("publish_size", publish_size, 0.0, 1000.0, unit="m")
        self.mapper = LidarEsdfMapper(cfg, robot_height=robot_height)
        self.publish_size = float(publish_size)
        self.inflation = inflation or InflationConfig()

    def integrate(self, points_lidar: np.ndarray, T_odom_lidar: np.ndarray, stamp_ns: int, *args, **kwargs):
        """``LidarEsdfMapper.integrate`` (same arguments: deskew times and knots optional)."""
        return self.mapper.integrate(points_lidar, T_odom_lidar, stamp_ns, *args, **kwargs)

    def esdf(self, centre_xy) -> Grid2D:
        """The ESDF the node publishes: the window of side ``publish_size`` centred on the robot's
        (x, y) in odom (the whole map when ``publish_size`` is 0)."""
        esdf = self.mapper.esdf()
        if self.publish_size > 0:
            esdf = esdf.crop(centre_xy, self.publish_size, self.publish_size)
        return esdf

    def costmap(self, esdf: Grid2D) -> Grid2D:
        """``lidar_esdf/costmap``: uint8 Nav2 costs of ``esdf``."""
        return costmap_from_esdf(esdf, self.inflation)


def make_traversability_mapper(cfg: LocalMapConfig) -> TraversabilityMapper:
    """The ``gsplat_mapper`` node's mapper: the cost volume of ``cfg.mapper.backend`` + the front-region ESDF."""
    volume = make_cost_volume(cfg.mapper.backend, cfg.gsplat, cfg.projected)
    return TraversabilityMapper(volume, cfg.mapper, cfg.traversability, cfg.ground)


@dataclass
class FusedMap:
    """What the ``esdf_fusion`` node publishes, and how it was made."""

    fusion: FusionResult  # .esdf: /fused_esdf ([rows, cols] float32 m, NaN unknown, odom)
    costmap: Grid2D  # /fused_costmap: [rows, cols] uint8 Nav2 costs on the fused ESDF's lattice
    timings_ms: dict[str, float]  # "fusion", "costmap"


class FusionStep:
    """The ``esdf_fusion`` node's computation: GSplat ESDF in F + LiDAR ESDF elsewhere -> fused ESDF + costmap."""

    def __init__(self, cfg: FusionConfig, inflation: InflationConfig) -> None:
        self.cfg = cfg
        self.inflation = inflation

    def __call__(self, lidar: Grid2D, lidar_stamp_ns: int, gsplat: Grid2D | None, gsplat_stamp_ns: int | None,
                 T_odom_base: np.ndarray) -> FusedMap:
        """Fuse at the LiDAR ESDF's stamp with the robot at ``T_odom_base`` (4x4, the pose at that stamp)."""
        t0 = time.perf_counter()
        res = fuse(lidar, lidar_stamp_ns, gsplat, gsplat_stamp_ns, T_odom_base, self.cfg)
        t1 = time.perf_counter()
        costmap = costmap_from_esdf(res.esdf, self.inflation)
        t2 = time.perf_counter()
        return FusedMap(res, costmap, {"fusion": (t1 - t0) * 1e3, "costmap": (t2 - t1) * 1e3})


class LocalMapPipeline:
    """The three steps with one ``LocalMapConfig`` (the in-process users: navbench, ``splatblox-frame``).

    Each step is built on first use: a LiDAR-only user never builds the cost volume (nor imports
    torch), and ``splatblox-frame`` times each build with its stage.
    """

    def __init__(self, cfg: LocalMapConfig, robot_height: float) -> None:
        self.cfg = cfg
        self.robot_height = float(robot_height)

    @cached_property
    def lidar(self) -> LidarStep:
        """Step 1, the ``lidar_esdf`` node's."""
        c = self.cfg
        return LidarStep(c.lidar_esdf, self.robot_height, c.lidar_publish_size, c.lidar_inflation)

    @cached_property
    def traversability(self) -> TraversabilityMapper:
        """Step 2, the ``gsplat_mapper`` node's."""
        return make_traversability_mapper(self.cfg)

    @cached_property
    def fusion(self) -> FusionStep:
        """Step 3, the ``esdf_fusion`` node's."""
        return FusionStep(self.cfg.fusion, self.cfg.fusion_inflation)


__all__ = ["FusedMap", "FusionStep", "LidarStep", "LocalMapConfig", "LocalMapPipeline", "make_traversability_mapper",
           "scan_in_odom"]
