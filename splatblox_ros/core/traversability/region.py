"""The robot's front region F: the rectangle where the camera-derived ESDF is trusted.

F is fixed in the robot frame (``base_link``, x forward, y left) and so rotates with the robot's
heading in ``odom``: ``x in [-rear, depth]`` (``rear`` = 0 is the paper's region, starting at the
base origin; a positive ``rear`` also covers the robot's own footprint, which the persistent
Gaussian map still describes after the cells left the camera's view), ``y in [-width / 2, width / 2]``.
Only the planar part of the pose counts (its position and yaw); roll and pitch are ignored, as the
region lives on the ground plane. The GSplat mapper builds its grid over F and the ESDF fusion
node uses the same object to decide where the GSplat ESDF takes priority.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.transforms import yaw_of


def _planar(T_odom_base: np.ndarray) -> tuple[float, float, float]:
    """(x, y, yaw) of a 4x4 pose; raises ValueError on a malformed matrix."""
    T = np.asarray(T_odom_base, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"T_odom_base must be a finite 4x4 matrix, got shape {T.shape}")
    return float(T[0, 3]), float(T[1, 3]), float(yaw_of(T))


@dataclass(frozen=True)
class FrontRegion:
    """Rectangle in the robot frame: ``x in [-rear, depth]``, ``y in [-width/2, width/2]``.

    Attributes:
        width: lateral extent [m], (0, 100]; the paper's 8 m.
        depth: extent ahead of the base origin [m], (0, 100]; the paper found 2 m the minimum.
        rear: extent behind the base origin [m], [0, 10]; 0 is the paper's region.
    """

    width: float = 8.0
    depth: float = 4.0
    rear: float = 0.0

    def __post_init__(self) -> None:
        check_range("width", self.width, 0, 100, lo_open=True, unit="m")
        check_range("depth", self.depth, 0, 100, lo_open=True, unit="m")
        check_range("rear", self.rear, 0, 10, unit="m")

    def to_base(self, xy_odom: np.ndarray, T_odom_base: np.ndarray) -> np.ndarray:
        """Planar robot-frame coordinates of odom points.

        Args:
            xy_odom: [N, 2] (or [..., 2]) float, odom frame [m].
            T_odom_base: 4x4 pose of the robot in odom.
        Returns:
            [..., 2] float64, robot frame (x forward, y left) [m].
        """
        x0, y0, yaw = _planar(T_odom_base)
        xy = np.asarray(xy_odom, dtype=np.float64)
        dx = xy[..., 0] - x0
        dy = xy[..., 1] - y0
        c, s = np.cos(yaw), np.sin(yaw)
        return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)

    def contains(self, xy_odom: np.ndarray, T_odom_base: np.ndarray) -> np.ndarray:
        """Which odom points lie inside F (boundary included).

        Args:
            xy_odom: [N, 2] (or [..., 2]) float, odom frame [m].
            T_odom_base: 4x4 pose of the robot in odom.
        Returns:
            [N] (or [...]) bool.
        """
        b = self.to_base(xy_odom, T_odom_base)
        half = 0.5 * self.width
        return (b[..., 0] >= -self.rear) & (b[..., 0] <= self.depth) & (np.abs(b[..., 1]) <= half)

    def corners(self, T_odom_base: np.ndarray) -> np.ndarray:
        """[4, 2] float64 corners of F in odom, counter-clockwise from the rear right."""
        x0, y0, yaw = _planar(T_odom_base)
        h = 0.5 * self.width
        local = np.array([[-self.rear, -h], [self.depth, -h], [self.depth, h], [-self.rear, h]])
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s], [s, c]])
        return local @ R.T + np.array([x0, y0])

    def bounding_grid(self, T_odom_base: np.ndarray, resolution: float, margin: float = 0.0, fill=np.nan,
                      dtype=np.float32) -> Grid2D:
        """An axis-aligned odom grid that covers F plus ``margin`` metres, on the global cell lattice.

        Cell centres sit at ``(k + 0.5) * resolution`` for integer k, so grids built at different poses
        (and the LiDAR ESDF's grid at the same resolution) share one lattice and need no resampling.

        Returns:
            Grid2D filled with ``fill``: rows ~ +y, cols ~ +x, odom frame.
        """
        check_range("resolution", resolution, 0, lo_open=True, unit="m")
        c = self.corners(T_odom_base)
        lo = c.min(axis=0) - margin
        hi = c.max(axis=0) + margin
        k_lo = np.floor(lo / resolution).astype(np.int64)
        k_hi = np.floor(hi / resolution).astype(np.int64)
        cols, rows = (k_hi - k_lo + 1).tolist()
        origin = ((k_lo[0] + 0.5) * resolution, (k_lo[1] + 0.5) * resolution)
        return Grid2D(np.full((rows, cols), fill, dtype=dtype), origin, resolution)

    def grid_mask(self, grid: Grid2D, T_odom_base: np.ndarray) -> np.ndarray:
        """[rows, cols] bool: which cell centres of an odom grid lie inside F.

        Only the cells within two cells of F's bounding box are tested (every cell beyond is
        outside F; F is often a small part of the grid); their centres are the grid's own
        (``xs()``/``ys()`` sliced), so each gets exactly the value a whole-grid test gives it."""
        c = self.corners(T_odom_base)
        res = grid.resolution
        lo = np.floor((c.min(axis=0) - np.asarray(grid.origin)) / res).astype(np.int64) - 2
        hi = np.ceil((c.max(axis=0) - np.asarray(grid.origin)) / res).astype(np.int64) + 3
        c0, r0 = np.maximum(lo, 0).tolist()
        c1, r1 = np.minimum(hi, [grid.cols, grid.rows]).tolist()
        mask = np.zeros(grid.shape, bool)
        if c1 > c0 and r1 > r0:
            X, Y = np.meshgrid(grid.xs()[c0:c1], grid.ys()[r0:r1])
            mask[r0:r1, c0:c1] = self.contains(np.stack([X, Y], axis=-1), T_odom_base)
        return mask
