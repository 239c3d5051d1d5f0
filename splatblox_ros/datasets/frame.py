"""One LiDAR scan + one image through the local-map pipeline, offline, no ROS: the library of
``splatblox-frame`` (``tools/frame.py``, whose docstring describes the stages, frames and outputs).

Also the params-file helpers that map the nodes' YAML (``config/*.yaml``, flat ``section.field``
keys) onto the core configuration dataclasses (``sections_from_node_params``, ``load_pipeline_config``),
which the navigation benchmark uses to run the shipped configuration.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from splatblox_ros.core.costmap import LETHAL, InflationConfig, occupancy_from_costs
from splatblox_ros.core.esdf import GroundConfig, LidarEsdfConfig
from splatblox_ros.core.fusion import FusionConfig, FusionResult, resample
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.pipeline import LocalMapConfig, LocalMapPipeline, scan_in_odom
from splatblox_ros.core.robot import FrontRegionSize, RobotConfig
from splatblox_ros.core.segmentation.config import SegmentationConfig
from splatblox_ros.core.transforms import apply, invert
from splatblox_ros.core.traversability import TraversabilityConfig
from splatblox_ros.core.traversability.pipeline import MapperConfig
from splatblox_ros.core.traversability.volume import ProjectedVolumeConfig
from splatblox_ros.datasets.calib import FrameCalib


class FrameError(ValueError):
    """An input combination that cannot give a meaningful result (said in one line)."""


# ------------------------------------------------------------------------------------------ config
@dataclass(frozen=True)
class FrameConfig:
    """Settings of the offline tool itself (the cores' settings are their own configs).

    Attributes:
        min_in_image: [points] fewer LiDAR points projecting into the image is an error, [1, 1e6].
        point_radius_px: [px] half-size of a projected point's square in ``projection.png``, [0, 10].
        panel_px: [px] side of one panel of ``grids.png``, [64, 4096].
    """

    min_in_image: int = 1
    point_radius_px: int = 1
    panel_px: int = 400

    def __post_init__(self) -> None:
        for name, lo, hi in (("min_in_image", 1, 1e6), ("point_radius_px", 0, 10), ("panel_px", 64, 4096)):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi):
                raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {v!r}")


def _gsplat_config_class():
    from splatblox_ros.core.gsplat.config import GSplatConfig  # noqa: PLC0415 - imports torch: only when a gsplat section is read

    return GSplatConfig


@dataclass(frozen=True)
class PipelineConfig:
    """Every configuration the frame goes through. ``--config FILE.yaml`` overrides any field of any
    section: ``frame``, ``lidar_esdf`` (the lidar_esdf node's ``esdf.*``), ``mapper``, ``gsplat``,
    ``traversability``, ``ground``, ``projected`` (the gsplat_mapper node's), ``fusion``,
    ``inflation``, ``segmentation``; nested sections as nested mappings."""

    frame: FrameConfig = field(default_factory=FrameConfig)
    lidar_esdf: LidarEsdfConfig = field(default_factory=LidarEsdfConfig)
    mapper: MapperConfig = field(default_factory=MapperConfig)
    gsplat: Any = None  # GSplatConfig (built on demand: torch is imported only for the gsplat volume)
    traversability: TraversabilityConfig = field(default_factory=TraversabilityConfig)
    ground: GroundConfig = field(default_factory=GroundConfig)
    projected: ProjectedVolumeConfig = field(default_factory=ProjectedVolumeConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    inflation: InflationConfig | None = None  # None: 0.8 m inflation, the robot's inscribed radius
    segmentation: SegmentationConfig = field(default_factory=lambda: SegmentationConfig(backend="color"))


#: ROS 2 params files of the nodes: node name -> {parameter prefix: section}; "" = unprefixed keys.
NODE_SECTIONS = {
    "lidar_esdf": {"esdf": "lidar_esdf", "inflation_radius": "inflation", "cost_scaling_factor": "inflation"},
    "gsplat_mapper": {"mapper": "mapper", "gsplat": "gsplat", "traversability": "traversability", "ground": "ground",
                      "projected": "projected"},
    "esdf_fusion": {"fusion": "fusion"},
    "segmentation": {"": "segmentation"},
}


def unflatten_params(params: dict) -> dict:
    """``{"a.b": 1, "a.c.d": 2}`` -> ``{"a": {"b": 1, "c": {"d": 2}}}``."""
    out: dict = {}
    for key, val in params.items():
        parts = str(key).split(".")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = val
    return out


def _section_fields(section: str) -> set[str]:
    cls = {"segmentation": SegmentationConfig}[section]
    return {f.name for f in dataclasses.fields(cls)}


def sections_from_node_params(doc: dict) -> dict:
    """Core sections from a ROS 2 params file of the package's nodes (``<node>: {ros__parameters: ...}``).

    Node I/O parameters (topics, robot, timeouts) have no core counterpart and are ignored."""
    sections: dict = {}
    for node, body in doc.items():
        params = body.get("ros__parameters", {}) if isinstance(body, dict) else {}
        table = NODE_SECTIONS.get(str(node).lstrip("/"))
        if table is None:
            continue
        for key, val in params.items():
            head, _, rest = str(key).partition(".")
            if head in table and rest:  # prefixed core field
                sections.setdefault(table[head], {}).update(unflatten_params({rest: val}))
            elif head in table:  # an unprefixed key that names its own section (inflation_radius)
                sections.setdefault(table[head], {})[head] = val
            elif "" in table and head in _section_fields(table[""]):  # unprefixed core fields only
                sections.setdefault(table[""], {}).update(unflatten_params({key: val}))
    return sections


def override_fields(obj: Any, values: dict, where: str) -> Any:
    """``obj`` (a dataclass instance) with the fields in ``values`` replaced (nested dataclasses recursively)."""
    if not isinstance(values, dict):
        raise FrameError(f"{where}: expected a mapping of fields, got {values!r}")
    names = {f.name: f for f in dataclasses.fields(obj)}
    changes = {}
    for key, val in values.items():
        if key not in names:
            raise FrameError(f"{where}: unknown parameter '{key}' (known: {', '.join(sorted(names))})")
        cur = getattr(obj, key)
        if dataclasses.is_dataclass(cur) and isinstance(val, dict):
            changes[key] = override_fields(cur, val, f"{where}.{key}")
        elif isinstance(cur, tuple) and isinstance(val, list):
            changes[key] = tuple(val)
        elif isinstance(cur, float) and isinstance(val, int) and not isinstance(val, bool):
            changes[key] = float(val)
        else:
            changes[key] = val
    try:
        return dataclasses.replace(obj, **changes)
    except (ValueError, TypeError) as exc:
        raise FrameError(f"{where}: {exc}") from exc


def load_pipeline_config(path: str | Path | None = None, front_depth: float | None = None,
                         front_width: float | None = None, needs_gsplat: bool = True,
                         inscribed_radius: float | None = None, front_region: FrontRegionSize | None = None) -> PipelineConfig:
    """The defaults (with the robot preset's ``front_region`` when given, as the nodes take it), then
    the YAML's sections, then the front-region overrides.

    The fusion's front region always follows the traversability one (they must agree). An
    ``inflation`` section starts from ``inscribed_radius`` (the robot's) when it is given."""
    cfg = PipelineConfig()
    if front_region is not None:
        cfg = dataclasses.replace(cfg, traversability=dataclasses.replace(cfg.traversability, **front_region.fields()),
                                  fusion=dataclasses.replace(cfg.fusion, **front_region.fields()))
    sections: dict = {}
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"config file not found: {p}")
        try:
            sections = yaml.safe_load(p.read_text()) or {}
        except yaml.YAMLError as exc:
            raise FrameError(f"{p}: not valid YAML ({exc})") from exc
        if not isinstance(sections, dict):
            raise FrameError(f"{p}: expected a mapping of sections")
        if any(isinstance(v, dict) and "ros__parameters" in v for v in sections.values()):
            sections = sections_from_node_params(sections)
        known = [f.name for f in dataclasses.fields(cfg)]
        for name in sections:
            if name not in known:
                raise FrameError(f"{p}: unknown section '{name}' (known: {', '.join(known)})")
    changes = {}
    for name, values in sections.items():
        cur = getattr(cfg, name)
        if name == "gsplat" and cur is None:
            cur = _gsplat_config_class()()
        elif name == "inflation" and cur is None:
            cur = InflationConfig() if inscribed_radius is None else InflationConfig(inscribed_radius=min(inscribed_radius, 0.8))
        changes[name] = override_fields(cur, values, f"{path}: {name}")
    cfg = dataclasses.replace(cfg, **changes)
    trav = cfg.traversability
    if front_depth is not None or front_width is not None:
        trav = override_fields(trav, {k: v for k, v in (("front_depth", front_depth), ("front_width", front_width)) if v is not None},
                         "--front-depth/--front-width")
    region = {"front_depth": trav.front_depth, "front_width": trav.front_width}
    reach = max(trav.front_depth, cfg.fusion.front_rear, 0.5 * trav.front_width)
    if cfg.fusion.window_size < 2.0 * reach + 2 * cfg.fusion.resolution:  # grown in the same step (FusionConfig checks it)
        region["window_size"] = float(np.ceil((2.0 * reach + 2 * cfg.fusion.resolution) / cfg.fusion.resolution - 1e-9)
                                      * cfg.fusion.resolution)
    fusion = override_fields(cfg.fusion, region, "fusion")
    fusion, lidar_esdf = cover_front_region(fusion, cfg.lidar_esdf)
    gs = cfg.gsplat
    if gs is None and needs_gsplat and cfg.mapper.backend == "gsplat":
        gs = _gsplat_config_class()()
    return dataclasses.replace(cfg, traversability=trav, fusion=fusion, gsplat=gs, lidar_esdf=lidar_esdf)


def local_map_config(cfg: PipelineConfig, robot: RobotConfig) -> LocalMapConfig:
    """The cores' settings of ``cfg`` as one ``LocalMapConfig``: the one ``inflation`` (default 0.8 m
    and the robot's inscribed radius) for both costmaps, and the whole LiDAR map passed on (no
    published window: the map grows to cover the front region instead, ``cover_front_region``)."""
    infl = cfg.inflation or InflationConfig(inscribed_radius=min(robot.inscribed_radius, 0.8))
    return LocalMapConfig(lidar_esdf=cfg.lidar_esdf, lidar_publish_size=0.0, lidar_inflation=infl, mapper=cfg.mapper,
                          gsplat=cfg.gsplat, traversability=cfg.traversability, ground=cfg.ground,
                          projected=cfg.projected, fusion=cfg.fusion, fusion_inflation=infl)


def front_region_reach(fusion: FusionConfig) -> float:
    """[m] the farthest the front region reaches from the robot along x or y (its window must cover it)."""
    return max(fusion.front_depth, fusion.front_rear, 0.5 * fusion.front_width)


def cover_front_region(fusion: FusionConfig, lidar_esdf: LidarEsdfConfig) -> tuple[FusionConfig, LidarEsdfConfig]:
    """The fusion window and the LiDAR ESDF's map grown (never shrunk) to cover the front region.

    Both are robot-centred squares/rectangles: a front region reaching farther than half their side
    would be cut silently (the fused ESDF NaN beyond it). The side grows to twice the region's reach
    plus one cell on each side."""
    need = 2.0 * front_region_reach(fusion)

    def up(size: float, cell: float, step: float) -> float:  # ``size`` or the least multiple of ``step`` that covers
        return size if size >= need + 2 * cell else float(np.ceil((need + 2 * cell) / step - 1e-9) * step)

    fusion = dataclasses.replace(fusion, window_size=up(fusion.window_size, fusion.resolution, fusion.resolution))
    step = max(lidar_esdf.resolution, lidar_esdf.ground.cell_size)  # the map must hold whole ground cells
    lidar_esdf = dataclasses.replace(lidar_esdf, size_x=up(lidar_esdf.size_x, lidar_esdf.resolution, step),
                                     size_y=up(lidar_esdf.size_y, lidar_esdf.resolution, step))
    return fusion, lidar_esdf


# ------------------------------------------------------------------------------------------ inputs
def _imread(path: str | Path, flag: int, what: str, expected: str) -> np.ndarray:
    """``cv2.imread`` with the tool's errors: FileNotFoundError naming ``what``, FrameError if undecodable."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    img = cv2.imread(str(path), flag)
    if img is None:
        raise FrameError(f"{path}: cannot decode as an image ({expected})")
    return img


def read_image(path: str | Path) -> np.ndarray:
    """[H, W, 3] uint8 RGB of a png / jpg."""
    bgr = _imread(path, cv2.IMREAD_COLOR, "image file", "png or jpg expected")
    return np.ascontiguousarray(bgr[:, :, ::-1])


def read_label_image(path: str | Path, size: tuple[int, int]) -> np.ndarray:
    """[H, W] int64 label ids of a one-channel (8 or 16 bit) png; ``size`` = the image's (width, height)."""
    path = Path(path)
    lab = _imread(path, cv2.IMREAD_UNCHANGED, "label image", "a one-channel png of label ids expected")
    if lab.ndim == 3:
        if not (np.all(lab[..., 0] == lab[..., 1]) and np.all(lab[..., 0] == lab[..., 2])):
            raise FrameError(f"{path}: a colour label image; label ids must be a one-channel (grey) png")
        lab = lab[..., 0]
    if (lab.shape[1], lab.shape[0]) != tuple(size):
        raise FrameError(f"{path}: label image is {lab.shape[1]}x{lab.shape[0]}, the image is {size[0]}x{size[1]}")
    return lab.astype(np.int64)


def read_label_costs(path: str | Path) -> dict[int, float]:
    """``{label id: cost in [0, 1]}`` from a YAML mapping (``{3: 0.2, 4: 1.0}``; a ``costs:`` key may wrap it)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"label cost file not found: {path}")
    try:
        d = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise FrameError(f"{path}: not valid YAML ({exc})") from exc
    if isinstance(d, dict) and set(d) == {"costs"}:
        d = d["costs"]
    if not isinstance(d, dict) or not d:
        raise FrameError(f"{path}: expected a mapping of label ids to costs, e.g. {{3: 0.2, 4: 1.0}}")
    out = {}
    for k, v in d.items():
        try:
            ik = int(k)
            fv = float(v)
        except (TypeError, ValueError) as exc:
            raise FrameError(f"{path}: entry {k!r}: {v!r} is not 'integer id: cost'") from exc
        if not (0 <= ik < 2**16):
            raise FrameError(f"{path}: label id {ik} must be in [0, 65535]")
        if not (np.isfinite(fv) and 0.0 <= fv <= 1.0):
            raise FrameError(f"{path}: cost of label {ik} must be in [0, 1], got {v!r}")
        out[ik] = fv
    return out


def label_cost_image(labels: np.ndarray, costs: dict[int, float]) -> np.ndarray:
    """[H, W] float32 cost of each pixel's label (a look-up table); unknown ids are NaN."""
    lut = np.full(max(int(labels.max(initial=0)), max(costs)) + 1, np.nan, dtype=np.float32)
    ids = np.fromiter(costs.keys(), dtype=np.int64)
    lut[ids] = np.fromiter(costs.values(), dtype=np.float32)
    return lut[np.clip(labels, 0, None)]


def segment(rgb: np.ndarray, cfg: SegmentationConfig) -> tuple[np.ndarray, np.ndarray]:
    """([H, W] float32 cost image (NaN unknown), [H, W] float32 confidence in [0, 1]) of a segmentation backend."""
    from splatblox_ros.core.segmentation import make_segmenter  # noqa: PLC0415 - a backend may import torch: only when segmenting

    seg = make_segmenter(cfg).segment(rgb)
    return seg.cost_image.astype(np.float32), seg.score.astype(np.float32)


# ------------------------------------------------------------------------------------------ projection
@dataclass
class Projection:
    """Where each LiDAR point lands in the image.

    Attributes:
        uv: [N, 2] float64 pixel (NaN behind the camera).
        in_image: [N] bool, in front of the camera and inside the image.
        depth: [N] float64 z in the camera optical frame [m].
    """

    uv: np.ndarray
    in_image: np.ndarray
    depth: np.ndarray


def project_points(points_lidar: np.ndarray, calib: FrameCalib, min_in_image: int = 1) -> Projection:
    """Project LiDAR points [N, 3] into the image; FrameError when (almost) none land in it.

    The error says whether the inverse extrinsic would have worked (the usual cause: the file
    holds T_lidar_cam where T_cam_lidar is expected).
    """
    cam = calib.camera
    pc = apply(calib.T_cam_lidar, points_lidar.astype(np.float64))
    uv, valid = cam.project(pc)
    n_in = int(valid.sum())
    if n_in < min_in_image:
        n_front = int((pc[:, 2] > 0.05).sum())
        _, valid_inv = cam.project(apply(invert(calib.T_cam_lidar), points_lidar.astype(np.float64)))
        n_inv = int(valid_inv.sum())
        where = f" ({calib.source})" if calib.source else ""
        if n_front == 0:
            head = f"the calibration{where} puts no LiDAR point in front of the camera ({len(pc)} points)"
        else:
            head = (f"only {n_in} of {len(pc)} LiDAR points project into the {cam.width}x{cam.height} image"
                    f"{where} ({n_front} are in front of the camera)")
        if n_inv > n_in:
            raise FrameError(f"{head}: the extrinsic is almost certainly inverted (with its inverse {n_inv} points "
                             "would land in the image); T_cam_lidar must map LiDAR points into the camera optical frame")
        raise FrameError(f"{head}: check the extrinsic (an inverted T_cam_lidar is the usual cause: it must map "
                         "LiDAR points into the camera optical frame) and that scan, image and calibration belong together")
    return Projection(uv, valid, pc[:, 2])


def sample_costs(cost_image: np.ndarray, proj: Projection) -> np.ndarray:
    """[N] float32 cost of each point's nearest pixel; NaN outside the image or where the cost is unknown."""
    h, w = cost_image.shape
    out = np.full(len(proj.uv), np.nan, dtype=np.float32)
    idx = np.flatnonzero(proj.in_image)
    u = np.clip(np.rint(proj.uv[idx, 0]).astype(np.int64), 0, w - 1)
    v = np.clip(np.rint(proj.uv[idx, 1]).astype(np.int64), 0, h - 1)
    out[idx] = cost_image[v, u]
    return out


# ------------------------------------------------------------------------------------------ pipeline
class _GroundWithFallback:
    """A GroundModel: the mapper's ground estimate, the plane ``lidar_height`` below the LiDAR where
    the estimate is unknown (e.g. the LiDAR's blind ring around the robot)."""

    def __init__(self, estimate, z_fallback: float) -> None:
        self._est = estimate
        self._z = z_fallback

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        z = np.asarray(self._est.height_at(np.asarray(xy, dtype=np.float64).reshape(-1, 2)), dtype=np.float64)
        return np.where(np.isfinite(z), z, self._z)


@dataclass
class FrameResult:
    """What one frame produced (grids in the base frame)."""

    point_costs: np.ndarray  # [N, 5] float32: x, y, z (base), cost, in-image flag
    projection: Projection
    cost_image: np.ndarray  # [H, W] float32
    lidar_esdf: Grid2D
    gsplat_esdf: Grid2D
    gsplat_cost: Grid2D
    fusion: FusionResult
    costmap: Grid2D  # int8 OccupancyGrid values
    costs_nav2: np.ndarray  # [rows, cols] uint8 Nav2 costs
    timings_ms: dict[str, float]
    stats: dict[str, Any]


class _Timer:
    def __init__(self, timings: dict[str, float]) -> None:
        self.timings = timings

    def __call__(self, stage: str):
        timer = self

        class _Stage:
            def __enter__(self):
                self.t0 = time.perf_counter()

            def __exit__(self, *exc):
                timer.timings[stage] = timer.timings.get(stage, 0.0) + (time.perf_counter() - self.t0) * 1e3

        return _Stage()


def ground_fallback_z(calib: FrameCalib) -> float:
    """Ground height in the base frame below the LiDAR (NaN when ``lidar_height`` is unknown)."""
    if calib.lidar_height is None:
        return float("nan")
    return float(apply(calib.T_base_lidar, np.array([[0.0, 0.0, -calib.lidar_height]]))[0, 2])


def run_frame(points_lidar: np.ndarray, cost_image: np.ndarray, calib: FrameCalib, robot: RobotConfig,
              cfg: PipelineConfig, timings: dict[str, float] | None = None,
              confidence_image: np.ndarray | None = None) -> FrameResult:
    """One frame through the mapping pipeline.

    Args:
        points_lidar: [N, 3] float32, LiDAR frame [m] (no-returns already dropped).
        cost_image: [H, W] float32 cost in [0, 1], NaN unknown, at the camera's size.
        calib: camera, ``T_cam_lidar``, ``T_base_lidar``.
        robot: footprint (inscribed radius) and height (the LiDAR obstacle band).
        cfg: the pipeline's configuration.
        timings: stage -> ms, filled in (a new dict when None).
        confidence_image: [H, W] float32 in [0, 1], the segmentation's confidence, which weighs each
            pixel's cost as evidence in the cost volume (as the gsplat_mapper node does); None: 1.
    """
    timings = {} if timings is None else timings
    tick = _Timer(timings)
    cam = calib.camera
    if cost_image.shape != (cam.height, cam.width):
        raise FrameError(f"cost image is {cost_image.shape[1]}x{cost_image.shape[0]}, the camera is {cam.width}x{cam.height}")
    pts = np.ascontiguousarray(points_lidar, dtype=np.float32)
    T_odom_base = np.eye(4)  # one offline frame: odom = the robot base at the frame's time
    T_odom_lidar = calib.T_base_lidar
    T_odom_cam = T_odom_lidar @ invert(calib.T_cam_lidar)

    with tick("project"):
        proj = project_points(pts, calib, cfg.frame.min_in_image)
        cost = sample_costs(cost_image, proj)
        xyz_base = apply(T_odom_lidar, pts.astype(np.float64)).astype(np.float32)
        point_costs = np.column_stack([xyz_base, cost, proj.in_image.astype(np.float32)]).astype(np.float32)

    local_map = LocalMapPipeline(local_map_config(cfg, robot), robot.height)  # each step built in its stage
    with tick("lidar_esdf"):  # the lidar_esdf node's step
        local_map.lidar.integrate(pts, T_odom_lidar, 0)
        lidar_esdf = local_map.lidar.esdf(T_odom_base[:2, 3])

    with tick("cost_volume"):  # what the gsplat_mapper node runs per (scan, cost image) pair
        mapper = local_map.traversability
        points_odom = scan_in_odom(pts, T_odom_lidar)
        ground = None  # the mapper's own estimate
        if calib.lidar_height is not None:  # ... with the known LiDAR height where it has no support
            ground = _GroundWithFallback(mapper.estimate_ground(points_odom, T_odom_base), ground_fallback_z(calib))
        up = mapper.update(points_odom, 0, T_odom_base, cost_image.astype(np.float32), cam, T_odom_cam, ground,
                           confidence_image=confidence_image)
        trav = up.grids
        for stage in ("spawn", "optimise", "to_points", "ground", "grid_esdf"):
            timings[f"gsplat.{stage}"] = up.timings_ms.get(stage, 0.0)

    fused_map = local_map.fusion(lidar_esdf, 0, trav.esdf, 0, T_odom_base)  # the esdf_fusion node's step
    for stage, ms in fused_map.timings_ms.items():  # "fusion", "costmap"
        timings[stage] = timings.get(stage, 0.0) + ms
    fused, costs = fused_map.fusion, fused_map.costmap.data
    costmap = Grid2D(occupancy_from_costs(costs), fused.esdf.origin, fused.esdf.resolution, fused.esdf.z)

    in_f = trav.in_region
    stats = {
        "points": int(len(pts)),
        "points_in_image": int(proj.in_image.sum()),
        "points_with_cost": int(np.isfinite(cost).sum()),
        "image_known_fraction": float(np.isfinite(cost_image).mean()),
        "image_mean_confidence": None if confidence_image is None else float(np.mean(confidence_image)),
        "cost_volume": cfg.mapper.backend,
        "cost_volume_size": int(up.size),
        "optimise_iterations": int(up.iterations),
        "sampled_points": int(len(up.xyz)),
        "lidar_obstacle_cells": int(np.sum(lidar_esdf.data <= 0)),
        "gsplat_known_fraction": float(np.isfinite(trav.esdf.data[in_f]).mean()) if in_f.any() else 0.0,
        "gsplat_lethal_cells": int(np.sum(trav.esdf.data <= 0)),
        "fused_gsplat_used": bool(fused.gsplat_used),
        "fusion_window_m": float(cfg.fusion.window_size),
        "front_region_m": [float(cfg.traversability.front_depth), float(cfg.traversability.front_width)],
        "fused_reason": fused.reason,
        "costmap_lethal_fraction": float(np.mean(costs == LETHAL)),
        "costmap_unknown_fraction": float(np.mean(costmap.data == -1)),
    }
    return FrameResult(point_costs, proj, cost_image, lidar_esdf, trav.esdf, trav.cost, fused, costmap, costs,
                       timings, stats)


# ------------------------------------------------------------------------------------------ outputs
def cost_colors(cost: np.ndarray) -> np.ndarray:
    """[N, 3] uint8 RGB: green (cost 0) through yellow to red (cost 1); light grey for NaN."""
    c = np.clip(np.nan_to_num(cost, nan=0.0), 0.0, 1.0)
    rgb = np.stack([np.minimum(1.0, 2.0 * c), np.minimum(1.0, 2.0 * (1.0 - c)), np.zeros_like(c)], axis=1)
    out = np.rint(rgb * 255).astype(np.uint8)
    out[np.isnan(cost)] = (200, 200, 200)
    return out


def projection_image(rgb: np.ndarray, proj: Projection, cost: np.ndarray, radius: int = 1) -> np.ndarray:
    """[H, W, 3] uint8 RGB: the image with the in-image points drawn as squares coloured by cost (near on top)."""
    out = rgb.copy()
    h, w = out.shape[:2]
    idx = np.flatnonzero(proj.in_image)
    idx = idx[np.argsort(-proj.depth[idx])]  # far first: nearer points overwrite
    u = np.rint(proj.uv[idx, 0]).astype(np.int64)
    v = np.rint(proj.uv[idx, 1]).astype(np.int64)
    col = cost_colors(cost[idx])
    for du in range(-radius, radius + 1):  # a loop over the square's offsets, not over points
        for dv in range(-radius, radius + 1):
            uu, vv = u + du, v + dv
            ok = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
            out[vv[ok], uu[ok]] = col[ok]
    return out


def _to_view(data: np.ndarray) -> np.ndarray:
    """A grid [rows ~ y, cols ~ x] as a top-down view with x (forward) up and y (left) to the left."""
    return np.swapaxes(data, 0, 1)[::-1, ::-1]


def distance_panel(distance: np.ndarray, d_max: float = 3.0) -> np.ndarray:
    """[rows, cols, 3] uint8 RGB view of an ESDF: colour by distance up to ``d_max`` m, black for
    obstacles (d <= 0), dark grey unknown."""
    d = np.asarray(distance, dtype=np.float32)
    lvl = np.rint(np.clip(np.nan_to_num(d, nan=0.0) / d_max, 0.0, 1.0) * 255).astype(np.uint8)
    rgb = cv2.applyColorMap(lvl, cv2.COLORMAP_VIRIDIS)[..., ::-1].copy()
    rgb[d <= 0] = (0, 0, 0)
    rgb[np.isnan(d)] = (60, 60, 60)
    return rgb


def costmap_panel(occ: np.ndarray) -> np.ndarray:
    """[rows, cols, 3] uint8 RGB view of OccupancyGrid values: white free to black lethal, blue-grey unknown."""
    o = np.asarray(occ, dtype=np.int16)
    g = np.rint(255 - np.clip(o, 0, 100) * 2.55).astype(np.uint8)
    rgb = np.repeat(g[..., None], 3, axis=2)
    rgb[o == 100] = (120, 0, 0)
    rgb[o < 0] = (90, 100, 130)
    return rgb


def grids_image(result: FrameResult, cfg: PipelineConfig) -> np.ndarray:
    """[H, W, 3] uint8 RGB: GSplat ESDF, LiDAR ESDF, fused ESDF and costmap side by side, on the
    fused window, x forward up, with the front region outlined and the robot at the centre."""
    win = result.fusion.esdf
    px = cfg.frame.panel_px
    panels = [
        ("GSplat ESDF", distance_panel(resample(result.gsplat_esdf, win))),
        ("LiDAR ESDF", distance_panel(resample(result.lidar_esdf, win))),
        ("fused ESDF", distance_panel(win.data)),
        ("costmap", costmap_panel(result.costmap.data)),
    ]
    # front region corners in the view's pixel coordinates
    reg = cfg.traversability.region
    corners = reg.corners(np.eye(4))  # [4, 2] x, y in the base frame
    col = (corners[:, 0] - win.origin[0]) / win.resolution  # grid column of x
    row = (corners[:, 1] - win.origin[1]) / win.resolution
    # the view: view_row = cols-1-col_index(x), view_col = rows-1-row_index(y)
    sx, sy = px / win.rows, px / win.cols
    poly = np.stack([(win.rows - 1 - row) * sx, (win.cols - 1 - col) * sy], axis=1).round().astype(np.int32)
    robot_x = (win.rows - 1 - (0 - win.origin[1]) / win.resolution) * sx
    robot_y = (win.cols - 1 - (0 - win.origin[0]) / win.resolution) * sy
    tiles = []
    for title, rgb in panels:
        view = cv2.resize(np.ascontiguousarray(_to_view(rgb)), (px, px), interpolation=cv2.INTER_NEAREST)
        view = np.ascontiguousarray(view)
        cv2.polylines(view, [poly.reshape(-1, 1, 2)], True, (255, 255, 255), 1)
        tri = np.array([[robot_x, robot_y - 8], [robot_x - 5, robot_y + 5], [robot_x + 5, robot_y + 5]], np.int32)
        cv2.fillPoly(view, [tri.reshape(-1, 1, 2)], (255, 60, 200))
        bar = np.full((24, px, 3), 255, np.uint8)
        cv2.putText(bar, title, (6, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(np.concatenate([bar, view], axis=0))
        tiles.append(np.full((px + 24, 4, 3), 255, np.uint8))
    return np.concatenate(tiles[:-1], axis=1)


def _save_grid(path: Path, grid: Grid2D, key: str = "distance") -> None:
    np.savez(path, **{key: grid.data}, origin=np.asarray(grid.origin, np.float64),
                        resolution=np.float64(grid.resolution), z=np.float64(grid.z), frame="base")


def write_outputs(out_dir: str | Path, result: FrameResult, rgb: np.ndarray, cfg: PipelineConfig) -> Path:
    """Write every output file (see the module docstring) into ``out_dir`` (created)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "point_costs.npy", result.point_costs)
    np.save(out / "point_uv.npy", result.projection.uv.astype(np.float32))
    _save_grid(out / "gsplat_esdf.npz", result.gsplat_esdf)
    _save_grid(out / "lidar_esdf.npz", result.lidar_esdf)
    _save_grid(out / "fused_esdf.npz", result.fusion.esdf)
    _save_grid(out / "costmap.npz", result.costmap, key="data")
    proj = projection_image(rgb, result.projection, result.point_costs[:, 3], cfg.frame.point_radius_px)
    cv2.imwrite(str(out / "projection.png"), proj[:, :, ::-1])
    cv2.imwrite(str(out / "grids.png"), grids_image(result, cfg)[:, :, ::-1])
    (out / "summary.json").write_text(json.dumps({"stats": result.stats, "timings_ms": result.timings_ms}, indent=2))
    return out


def summary_line(result: FrameResult, out_dir: str | Path, total_s: float) -> str:
    s = result.stats
    hint = ""
    if s["gsplat_known_fraction"] < 0.1:
        hint = " (the camera sees little of the front region: try a larger --front-depth)"
    return (
        f"splatblox-frame: {s['points']} points ({s['points_in_image']} in image, {s['points_with_cost']} with cost); "
        f"LiDAR ESDF {s['lidar_obstacle_cells']} obstacle cells; {s['cost_volume']} volume {s['cost_volume_size']} "
        f"({s['optimise_iterations']} iterations), GSplat ESDF {100 * s['gsplat_known_fraction']:.0f}% of the front "
        f"region known{hint}, {s['gsplat_lethal_cells']} lethal cells; costmap {100 * s['costmap_lethal_fraction']:.1f}% "
        f"lethal, {100 * s['costmap_unknown_fraction']:.0f}% unknown; fused window {s['fusion_window_m']:g} m "
        f"(front region {s['front_region_m'][0]:g} m deep, {s['front_region_m'][1]:g} m wide); {total_s:.2f} s -> {out_dir}"
    )
