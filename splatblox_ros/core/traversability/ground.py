"""Local ground height: what the cost volume's height band is measured from.

The ground comes through a tiny interface, :class:`GroundModel` (``height_at(xy)``). The mapper
pipeline fills it from the LiDAR ESDF core's slope-tolerant estimator
(``splatblox_ros.core.esdf.ground``: low quantile per coarse cell, slope cone, plane refit), so
both ESDFs measure heights from the same ground; tests can pass a :class:`FlatGround`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from splatblox_ros.core.esdf.ground import bilinear
from splatblox_ros.core.grid import Grid2D


@runtime_checkable
class GroundModel(Protocol):
    """Anything that answers the ground height at planar odom positions."""

    def height_at(self, xy_odom: np.ndarray) -> np.ndarray:
        """Ground height z [m] at ``xy_odom`` ([N, 2] float, odom frame) -> [N] float64, NaN unknown."""
        ...


@dataclass(frozen=True)
class FlatGround:
    """A horizontal ground plane at height ``z`` [m] (odom frame)."""

    z: float = 0.0

    def height_at(self, xy_odom: np.ndarray) -> np.ndarray:
        return np.full(len(np.asarray(xy_odom)), self.z, dtype=np.float64)


@dataclass(frozen=True)
class GridGround:
    """Ground heights on a lattice (``Grid2D``, odom, NaN unknown); NaN-aware bilinear, clamped at the border."""

    heights: Grid2D

    def height_at(self, xy_odom: np.ndarray) -> np.ndarray:
        g = self.heights
        xy = np.asarray(xy_odom, dtype=np.float64).reshape(-1, 2)
        return bilinear(g.data, g.origin, g.resolution, xy).astype(np.float64)
