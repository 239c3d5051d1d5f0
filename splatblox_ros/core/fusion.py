"""ESDF fusion (the paper's Eq. for d_fused): GSplat ESDF inside the front region F, LiDAR ESDF elsewhere.

Both inputs are ``Grid2D`` distance slices in ``odom``, on any resolution; they are resampled (nearest
cell) into a robot-centred output window. Where F's GSplat distance is unknown (NaN) or the GSplat
ESDF is older than ``max_gsplat_age``, the LiDAR ESDF is used there instead (and reported).

Distances are recomputed on the fused obstacle set rather than copied cell by cell: a cell just
outside F must see a rigid obstacle that only the GSplat ESDF knows, and a cell inside F must still
see a LiDAR obstacle just outside F. So: obstacles = GSplat obstacles (d <= 0) in F + LiDAR obstacles
elsewhere; fused distance = signed EDT of that set, capped in F by the GSplat distance (which carries
the semantic bound (1 - c) * d_max). Unknown where the source chosen for a cell is unknown.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.esdf.distance import signed_distance
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.traversability.region import FrontRegion


@dataclass(frozen=True)
class FusionConfig:
    """Attributes:
    window_size: side of the square robot-centred output window [m], (1, 200].
    resolution: output cell size [m], (0.01, 1].
    front_width, front_depth, front_rear: the front region F in the robot frame [m] (same as the
        mapper's; ``front_rear`` > 0 extends F behind base_link over the robot's footprint: the
        default 1 m covers the Ghost's footprint plus its inscribed radius, so LiDAR obstacles of the
        foliage the robot is pushing through stay out of its footprint check).
    max_gsplat_age: a GSplat ESDF older than this (relative to the LiDAR ESDF it is fused with)
        is ignored and the LiDAR ESDF used everywhere [s], (0, 60].
    max_gsplat_lead: a GSplat ESDF stamped more than this *after* the LiDAR ESDF is ignored too [s],
        [0, 60]: both are stamped with their scan, so a GSplat ESDF from the future is one from
        before a clock jump (a looped bag, a restarted simulator), never a newer map.
    """

    window_size: float = 20.0
    resolution: float = 0.05
    front_width: float = 8.0
    front_depth: float = 4.0
    front_rear: float = 1.0
    max_gsplat_age: float = 1.5
    max_gsplat_lead: float = 0.5

    def __post_init__(self) -> None:
        check_range("window_size", self.window_size, 1.0, 200.0, lo_open=True, unit="m")
        check_range("resolution", self.resolution, 0.01, 1.0, lo_open=True, unit="m")
        check_range("max_gsplat_age", self.max_gsplat_age, 0.0, 60.0, lo_open=True, unit="s")
        check_range("max_gsplat_lead", self.max_gsplat_lead, 0.0, 60.0, unit="s")
        FrontRegion(self.front_width, self.front_depth, self.front_rear)  # validates width, depth and rear
        reach = max(self.front_depth, self.front_rear, 0.5 * self.front_width)
        if self.window_size < 2.0 * reach:  # the robot-centred window would cut F silently (NaN beyond it)
            raise ValueError(f"window_size must cover the front region: {self.window_size} m < 2 x {reach} m "
                             f"(front_depth {self.front_depth} m, front_width {self.front_width} m, "
                             f"front_rear {self.front_rear} m)")

    @property
    def region(self) -> FrontRegion:
        return FrontRegion(self.front_width, self.front_depth, self.front_rear)


@dataclass
class FusionResult:
    """The fused ESDF and what went into it."""

    esdf: Grid2D  # [rows, cols] float32 signed distance [m], NaN unknown, odom
    front_mask: np.ndarray  # [rows, cols] bool: cells in F
    from_gsplat: np.ndarray  # [rows, cols] bool: cells whose obstacle state came from the GSplat ESDF
    gsplat_used: bool
    reason: str = ""  # why the GSplat ESDF was not used (or partly not)
    stats: dict = field(default_factory=dict)


def resample(src: Grid2D, dst: Grid2D) -> np.ndarray:
    """``src`` values at ``dst``'s cell centres (nearest cell; NaN outside ``src``)."""
    if src.resolution == dst.resolution:
        # same lattice family: an integer shift (exact, no per-cell search)
        dc = int(round((dst.origin[0] - src.origin[0]) / src.resolution))
        dr = int(round((dst.origin[1] - src.origin[1]) / src.resolution))
        if abs(dst.origin[0] - (src.origin[0] + dc * src.resolution)) < 1e-3 * src.resolution and abs(
            dst.origin[1] - (src.origin[1] + dr * src.resolution)
        ) < 1e-3 * src.resolution:
            out = np.full(dst.shape, np.nan, dtype=np.float32)
            r0, c0 = max(0, -dr), max(0, -dc)
            r1, c1 = min(dst.rows, src.rows - dr), min(dst.cols, src.cols - dc)
            if r1 > r0 and c1 > c0:
                out[r0:r1, c0:c1] = src.data[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
            return out
    X, Y = dst.cell_centres()
    return src.sample(np.stack([X.ravel(), Y.ravel()], axis=1)).reshape(dst.shape).astype(np.float32)


def gsplat_stale_reason(lidar_stamp_ns: int, have_gsplat: bool, gsplat_stamp_ns: int | None, cfg: FusionConfig) -> str:
    """Why a GSplat ESDF stamped ``gsplat_stamp_ns`` must not be fused with the LiDAR ESDF at
    ``lidar_stamp_ns`` ("" when it may): missing, older than ``max_gsplat_age`` or newer by more than
    ``max_gsplat_lead`` (from before a clock jump)."""
    if not have_gsplat:
        return "no GSplat ESDF received"
    if gsplat_stamp_ns is None:
        return ""
    age_ns = lidar_stamp_ns - gsplat_stamp_ns
    if age_ns > cfg.max_gsplat_age * 1e9:
        return f"GSplat ESDF is {age_ns / 1e9:.2f} s old (max_gsplat_age {cfg.max_gsplat_age} s)"
    if -age_ns > cfg.max_gsplat_lead * 1e9:
        return (f"GSplat ESDF is {-age_ns / 1e9:.2f} s newer than the LiDAR ESDF (max_gsplat_lead "
                f"{cfg.max_gsplat_lead} s): from before a clock jump, stale")
    return ""


def fuse(
    lidar: Grid2D,
    lidar_stamp_ns: int,
    gsplat: Grid2D | None,
    gsplat_stamp_ns: int | None,
    T_odom_base: np.ndarray,
    cfg: FusionConfig,
) -> FusionResult:
    """Fuse at the LiDAR ESDF's stamp with the robot at ``T_odom_base`` (the pose at that stamp)."""
    out = Grid2D.centred(T_odom_base[:2, 3], cfg.window_size, cfg.window_size, cfg.resolution, z=lidar.z)
    d_lidar = resample(lidar, out)
    front = cfg.region.grid_mask(out, T_odom_base)
    reason = gsplat_stale_reason(lidar_stamp_ns, gsplat is not None, gsplat_stamp_ns, cfg)
    if reason:
        d_gs = np.full(out.shape, np.nan, np.float32)
    else:
        d_gs = resample(gsplat, out)
    use_gs = front & np.isfinite(d_gs)
    chosen = np.where(use_gs, d_gs, d_lidar)
    known = ~np.isnan(chosen)
    obstacles = known & (chosen <= 0.0)
    fused = np.full(out.shape, np.nan, np.float32)
    rows, cols = np.flatnonzero(known.any(axis=1)), np.flatnonzero(known.any(axis=0))
    if len(rows):
        # The EDT runs on the known cells' bounding box plus one ring: every obstacle is known, so
        # the distances of the known cells are those of the whole window (and the unknown are NaN).
        r0, r1 = max(rows[0] - 1, 0), min(rows[-1] + 2, out.rows)
        c0, c1 = max(cols[0] - 1, 0), min(cols[-1] + 2, out.cols)
        d = signed_distance(obstacles[r0:r1, c0:c1], cfg.resolution)
        g = use_gs[r0:r1, c0:c1]
        fused[r0:r1, c0:c1] = np.where(g, np.minimum(d, d_gs[r0:r1, c0:c1]), d)
    fused[~known] = np.nan
    n_front = int(front.sum())
    cover = float(use_gs.sum()) / n_front if n_front else 0.0
    if not reason and cover < 0.5:
        reason = f"GSplat ESDF covers only {100 * cover:.0f}% of the front region; LiDAR used for the rest"
    return FusionResult(
        Grid2D(fused, out.origin, out.resolution, out.z),
        front,
        use_gs,
        gsplat_used=bool(use_gs.any()),
        reason=reason,
        stats={"front_cells": n_front, "front_gsplat_fraction": cover},
    )
