"""The offline noise measurement's scoring (benchmarks/gsplat_noise.py): path poses and per-class counts.

The ground truth is a small hand-made world (a rigid column, a pliable column, ground elsewhere)
and the cost grid is offset from it by half the grid, so alignment errors would show.
"""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.benchmarks.gsplat_noise import _path_poses, _score, table
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.sim import FREE, PLIABLE, RIGID


class _World:
    """Ground truth on x in [0, 2) m: x < 0.5 rigid, 0.5 <= x < 1 pliable, else free (cost 0.8 / 0.5 / 0.1)."""

    def _cells(self, resolution, bounds):
        xmin, xmax, ymin, ymax = bounds
        cols = int(np.ceil((xmax - xmin) / resolution))
        rows = int(np.ceil((ymax - ymin) / resolution))
        x = xmin + (np.arange(cols) + 0.5) * resolution
        return np.broadcast_to(x, (rows, cols)), (xmin + resolution / 2, ymin + resolution / 2)

    def traversability_grid(self, resolution, bounds):
        x, origin = self._cells(resolution, bounds)
        data = np.where(x < 0.5, RIGID, np.where(x < 1.0, PLIABLE, FREE)).astype(np.uint8)
        return Grid2D(data, origin, resolution)

    def cost_grid(self, resolution, bounds):
        x, origin = self._cells(resolution, bounds)
        return Grid2D(np.where(x < 0.5, 0.8, np.where(x < 1.0, 0.5, 0.1)).astype(np.float32), origin, resolution)


def test_score_counts_cells_per_true_class_on_the_grids_cells():
    res = 0.1
    cost = np.full((4, 20), np.nan, np.float32)  # x cell centres 0.05 .. 1.95
    cost[:, :5] = 1.0  # rigid cells: 15 of 20 lethal
    cost[0, :5] = 0.5
    cost[:, 5:10] = 0.75  # pliable cells: one lethal
    cost[1, 7] = 0.95
    cost[:, 10:15] = 0.2  # free cells, half unobserved
    grid = Grid2D(cost, (0.05, 0.05), res)
    acc: dict = {}
    _score(grid, _World(), 0.9, acc)
    assert acc["rigid"][:2] == [20, 15] and acc["rigid"][2] == pytest.approx(15 * 0.2 + 5 * 0.3, rel=1e-5)
    assert acc["pliable"][:2] == [20, 1] and acc["pliable"][2] == pytest.approx(19 * 0.25 + 0.45, rel=1e-5)
    assert acc["free"][:2] == [20, 0] and acc["free"][2] == pytest.approx(20 * 0.1, rel=1e-5)
    md = table({("clean", "votes", True): acc})
    assert "| clean | votes | on | 75.0 % | 95.0 % | 100.0 % |" in md


def test_path_poses_follow_the_polyline_at_the_step():
    poses = _path_poses(np.array([[3.0, 0.0], [3.0, 4.0]]), (0.0, 0.0, 1.0), 1.0, 9)
    xy = np.array([p[:2] for p in poses])
    np.testing.assert_allclose(xy[:4], [[0, 0], [1, 0], [2, 0], [3, 0]], atol=1e-9)
    np.testing.assert_allclose(xy[4:7], [[3, 1], [3, 2], [3, 3]], atol=1e-9)
    assert poses[1][2] == pytest.approx(0.0) and poses[5][2] == pytest.approx(np.pi / 2)
    assert np.allclose(xy[7:], [3.0, 4.0], atol=1e-5)  # past the end: the last point
