"""Nav2's inflation convention: ESDF distance -> costmap cost -> OccupancyGrid value.

Costs (uint8, Nav2's costmap_2d): 254 lethal (d <= 0), 253 inscribed (d <= inscribed radius),
``252 * exp(-k * (d - r))`` out to the inflation radius, 0 beyond it, 255 unknown (NaN distance).
A semantic cost in [0, 1] below lethal adds to the cell (``semantic * 252``, never lowering it).
OccupancyGrid values follow Nav2's publisher table: 254 -> 100, 253 -> 99, 1..252 -> 1..98,
0 -> 0, 255 -> -1.

``costmap_from_esdf`` is the one ESDF slice -> costmap step every published costmap goes through
(the ``lidar_esdf`` and ``esdf_fusion`` nodes, navbench, ``splatblox-frame``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.grid import Grid2D

LETHAL = 254
INSCRIBED = 253
UNKNOWN = 255
FREE = 0


@dataclass(frozen=True)
class InflationConfig:
    """Attributes:
    inflation_radius: [m] distance beyond which cost is 0 (the paper: 0.8 m for every method).
    inscribed_radius: [m] robot inscribed radius (half the footprint's short side).
    cost_scaling_factor: [1/m] exponential decay k (Nav2's default 3.0).
    """

    inflation_radius: float = 0.8
    inscribed_radius: float = 0.27
    cost_scaling_factor: float = 3.0

    def __post_init__(self) -> None:
        check_range("inflation_radius", self.inflation_radius, 0, lo_open=True, unit="m")
        check_range("inscribed_radius", self.inscribed_radius, 0, self.inflation_radius, unit="m",
                    hint="at most inflation_radius")
        check_range("cost_scaling_factor", self.cost_scaling_factor, 0, lo_open=True, unit="1/m")


def costs_from_distance(distance: np.ndarray, cfg: InflationConfig, semantic: np.ndarray | None = None) -> np.ndarray:
    """uint8 costs [rows, cols] from signed distances [rows, cols] (metres, NaN unknown).

    ``semantic`` (optional, [rows, cols] in [0, 1], NaN none) adds ``semantic * 252`` to cells
    below lethal, capped at 252 for cells outside the inscribed radius.
    """
    d = np.asarray(distance, dtype=np.float32)
    unknown = np.isnan(d)
    dd = np.where(unknown, np.inf, d)
    with np.errstate(over="ignore", invalid="ignore"):
        decay = 252.0 * np.exp(-cfg.cost_scaling_factor * (dd - cfg.inscribed_radius))
    cost = np.where(dd > cfg.inflation_radius, 0.0, decay)
    cost = np.where(dd <= cfg.inscribed_radius, INSCRIBED, cost)
    cost = np.where(dd <= 0.0, LETHAL, cost)
    if semantic is not None:
        s = np.nan_to_num(np.clip(semantic, 0.0, 1.0), nan=0.0) * 252.0
        add = (cost < INSCRIBED) & ~unknown
        cost = np.where(add, np.minimum(cost + s, 252.0), cost)
    cost = np.where(unknown, UNKNOWN, cost)
    return np.rint(cost).astype(np.uint8)


def costmap_from_esdf(esdf: Grid2D, cfg: InflationConfig) -> Grid2D:
    """The Nav2 costmap of an ESDF slice: [rows, cols] uint8 costs on the slice's lattice (same
    origin, resolution and slice height); no semantic layer."""
    return Grid2D(costs_from_distance(esdf.data, cfg), esdf.origin, esdf.resolution, esdf.z)


_TABLE = np.zeros(256, dtype=np.int8)
_TABLE[1:253] = (1 + (97 * (np.arange(1, 253) - 1)) // 251).astype(np.int8)
_TABLE[INSCRIBED] = 99
_TABLE[LETHAL] = 100
_TABLE[UNKNOWN] = -1


def occupancy_from_costs(costs: np.ndarray) -> np.ndarray:
    """OccupancyGrid int8 values from Nav2 uint8 costs (Nav2's translation table)."""
    return _TABLE[np.asarray(costs, dtype=np.uint8)]


def costs_from_occupancy(occ: np.ndarray) -> np.ndarray:
    """Approximate inverse of ``occupancy_from_costs`` (for consumers of any OccupancyGrid).

    -1 -> 255 unknown, 100 -> 254 lethal, 99 -> 253 inscribed, 1..98 -> 1..252 (linear), 0 -> 0.
    """
    o = np.asarray(occ, dtype=np.int16)
    c = np.where(o <= 0, 0, 1 + (o - 1) * 251 // 97)
    c = np.where(o >= 99, INSCRIBED, c)
    c = np.where(o >= 100, LETHAL, c)
    c = np.where(o < 0, UNKNOWN, c)
    return c.astype(np.uint8)
