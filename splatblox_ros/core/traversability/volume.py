"""Cost-volume backends behind one small interface.

The mapper pipeline needs four things from a traversability cost volume: integrate a LiDAR scan
with a cost image, optimise within a time budget, sample points with cost and opacity, and
(optionally) render the cost image of a view. Two backends:

- ``gsplat``: the Gaussian splat map (``splatblox_ros.core.gsplat``), the paper's method.
- ``projected``: no splats: the LiDAR points that project into the cost image, each with the cost
  of its pixel and opacity 1, kept in a rolling voxel map (one point per voxel, the newest). It is
  the "semantics painted on LiDAR" baseline, and a light backend for tests of the plumbing.

:func:`make_cost_volume` is the factory the node calls.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.checks import check_choice, check_range
from splatblox_ros.core.transforms import apply, invert

BACKENDS = ("gsplat", "projected")


class CostVolume(Protocol):
    """What the traversability pipeline needs from a cost volume (odom frame throughout)."""

    def integrate(self, points_odom: np.ndarray, stamp_ns: int, cost_image: np.ndarray, camera: CameraModel,
                  T_odom_cam: np.ndarray, weight_image: np.ndarray | None = None) -> None:
        """Add a scan ([N, 3] float32, odom) seen with a cost image ([H, W] float32 in [0, 1], NaN unknown)
        and optionally each pixel's weight ([H, W] float32 in [0, 1], the segmentation's confidence;
        None: 1 everywhere): how much that pixel's cost counts as evidence."""
        ...

    def optimise(self, budget_s: float | None = None) -> int:
        """Refine the volume for at most ``budget_s`` seconds (None: the backend's default); returns the iterations run."""
        ...

    def sample_points(self, sample_fraction: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(xyz [M, 3] float32 odom, cost [M] float32, opacity [M] float32)."""
        ...

    def render_cost(self, camera: CameraModel, T_odom_cam: np.ndarray) -> np.ndarray | None:
        """The cost image [h, w] float32 of a view (NaN where nothing renders), or None if unsupported."""
        ...

    def positions(self) -> np.ndarray:
        """[M, 3] float32 odom positions of the active primitives where the LiDAR measured them (a
        Gaussian's spawn position, a kept point), whatever their cost: the mapper's geometric memory."""
        ...

    @property
    def size(self) -> int:
        """Active primitives (Gaussians, or points for the projected backend)."""
        ...


def sample_cost_image(cost_image: np.ndarray, camera: CameraModel, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cost of the pixel each point projects to (nearest pixel).

    Args:
        cost_image: [H, W] float32 cost in [0, 1], NaN unknown; H, W equal the camera's size.
        camera: the camera model at the image's resolution.
        points_cam: [N, 3] float, camera optical frame [m].
    Returns:
        cost [N] float32 (NaN where not seen) and seen [N] bool (in front, inside, finite cost).
    """
    uv, valid = camera.project(points_cam)
    cost = np.full(len(points_cam), np.nan, dtype=np.float32)
    if valid.any():
        u = np.clip(np.rint(uv[valid, 0]).astype(np.int64), 0, camera.width - 1)
        v = np.clip(np.rint(uv[valid, 1]).astype(np.int64), 0, camera.height - 1)
        cost[valid] = cost_image[v, u]
    seen = valid & np.isfinite(cost)
    return cost, seen


def occluded_in_view(points_cam: np.ndarray, camera: CameraModel, cell_deg: float = 1.5, margin: float = 0.5,
                     margin_rel: float = 0.5) -> np.ndarray:
    """Scan points that the camera cannot see because other scan points lie in front of them.

    The LiDAR sits above or beside the camera, so it sees over things the camera cannot (tall grass
    in front of a low camera, a trunk hiding what is behind it); painting such a point with its
    pixel's cost gives it the occluder's cost. Per coarse image cell of ``cell_deg`` degrees
    (about the LiDAR's beam spacing), the nearest scan depth is the visible surface; a point deeper
    than it by more than ``max(margin, margin_rel * depth)`` is occluded. The relative margin keeps
    ground seen at a grazing angle (whose depth grows across a cell) from hiding itself.

    Args:
        points_cam: [N, 3] float, camera optical frame [m].
        camera: camera model.
        cell_deg: coarse cell size [deg] (converted to pixels with the focal length).
        margin, margin_rel: depth tolerance [m] and its share of the visible depth [1].
    Returns:
        [N] bool, True for in-view points behind the visible surface.
    """
    pc = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    uv, valid = camera.project(pc)
    out = np.zeros(len(pc), dtype=bool)
    idx = np.flatnonzero(valid)
    if len(idx) == 0:
        return out
    cell_px = max(1.0, np.radians(cell_deg) * camera.fx)
    cols = int(np.ceil(camera.width / cell_px))
    rows = int(np.ceil(camera.height / cell_px))
    cu = np.clip(np.floor((uv[idx, 0] + 0.5) / cell_px).astype(np.int64), 0, cols - 1)
    cv = np.clip(np.floor((uv[idx, 1] + 0.5) / cell_px).astype(np.int64), 0, rows - 1)
    key = cv * cols + cu
    depth = pc[idx, 2]
    zmin = np.full(rows * cols, np.inf)
    np.minimum.at(zmin, key, depth)
    front = zmin[key]
    out[idx] = depth > front + np.maximum(margin, margin_rel * front)
    return out


@dataclass(frozen=True)
class ProjectedVolumeConfig:
    """Settings of the ``projected`` backend.

    Attributes:
        voxel_size: one point kept per voxel [m], [0.01, 1].
        max_points: most points kept; the oldest go first, [1000, 10_000_000].
    """

    voxel_size: float = 0.05
    max_points: int = 400_000

    def __post_init__(self) -> None:
        check_range("voxel_size", self.voxel_size, 0.01, 1, unit="m")
        check_range("max_points", self.max_points, 1000, 10_000_000, integer=True)


class ProjectedVolume:
    """LiDAR points painted with the cost image: a rolling voxel map (see the module docstring)."""

    def __init__(self, cfg: ProjectedVolumeConfig = ProjectedVolumeConfig()) -> None:
        self.cfg = cfg
        self._xyz = np.zeros((0, 3), dtype=np.float32)
        self._cost = np.zeros(0, dtype=np.float32)
        self._stamp = np.zeros(0, dtype=np.int64)

    @property
    def size(self) -> int:
        return len(self._xyz)

    def integrate(self, points_odom: np.ndarray, stamp_ns: int, cost_image: np.ndarray, camera: CameraModel,
                  T_odom_cam: np.ndarray, weight_image: np.ndarray | None = None) -> None:
        """One point per voxel, the newest: a weight cannot blend with older evidence here, so a pixel of
        weight 0 gives no evidence and any other weight full evidence."""
        pts = np.asarray(points_odom, dtype=np.float32).reshape(-1, 3)
        if weight_image is not None:
            cost_image = np.where(np.asarray(weight_image) > 0, cost_image, np.float32(np.nan)).astype(np.float32)
        cost, seen = sample_cost_image(cost_image, camera, apply(invert(T_odom_cam), pts))
        xyz = np.concatenate([self._xyz, pts[seen]])
        c = np.concatenate([self._cost, cost[seen]])
        st = np.concatenate([self._stamp, np.full(int(seen.sum()), stamp_ns, dtype=np.int64)])
        # One point per voxel, the newest: unique on the reversed arrays keeps the last occurrence.
        keys = np.floor(xyz / self.cfg.voxel_size).astype(np.int64)
        _, first_rev = np.unique(keys[::-1], axis=0, return_index=True)
        keep = np.sort(len(xyz) - 1 - first_rev)
        if len(keep) > self.cfg.max_points:
            keep = keep[np.argsort(st[keep], kind="stable")[-self.cfg.max_points:]]
            keep.sort()
        self._xyz, self._cost, self._stamp = xyz[keep], c[keep], st[keep]

    def optimise(self, budget_s: float | None = None) -> int:
        return 0

    def sample_points(self, sample_fraction: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._xyz.copy(), self._cost.copy(), np.ones(len(self._cost), dtype=np.float32)

    def positions(self) -> np.ndarray:
        return self._xyz  # the store itself, not a copy: callers only read it

    def render_cost(self, camera: CameraModel, T_odom_cam: np.ndarray) -> np.ndarray | None:
        """Nearest-point z-buffer splat of the stored points (one pixel each)."""
        img = np.full((camera.height, camera.width), np.nan, dtype=np.float32)
        if not len(self._xyz):
            return img
        pc = apply(invert(T_odom_cam), self._xyz)
        uv, valid = camera.project(pc)
        if not valid.any():
            return img
        u = np.clip(np.rint(uv[valid, 0]).astype(np.int64), 0, camera.width - 1)
        v = np.clip(np.rint(uv[valid, 1]).astype(np.int64), 0, camera.height - 1)
        z = pc[valid, 2]
        order = np.argsort(-z)  # far first, so nearer points overwrite
        img[v[order], u[order]] = self._cost[valid][order]
        return img


def make_cost_volume(backend: str, gsplat_cfg=None, projected_cfg: ProjectedVolumeConfig | None = None) -> CostVolume:
    """Build a cost volume by name (``BACKENDS``)."""
    check_choice("backend", backend, BACKENDS)
    if backend == "projected":
        return ProjectedVolume(projected_cfg or ProjectedVolumeConfig())
    from splatblox_ros.core.traversability.gsplat_volume import GSplatVolume  # noqa: PLC0415 - torch only when asked for

    return GSplatVolume(gsplat_cfg)
