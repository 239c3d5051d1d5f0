"""Fast lookups of a Nav2 uint8 costmap for rollout points, including the robot's footprint.

Built once per costmap update: the cost map with unknown cells replaced by a configured cost and a
one-cell ring of that cost around it (points off the map clip onto the ring), plus, per yaw bin,
the maximum cost under the footprint (a grey dilation with the rotated footprint), so a footprint
check per rollout point is one gather.

The dilations are computed from the kernels' row runs: a kernel row is one or a few runs of
consecutive cells, so the maximum under the footprint is the maximum, over the kernel's runs, of a
horizontal running maximum of the run's length (shared by every bin, built by doubling), shifted
to the run's place. That gives exactly ``cv2.dilate``'s result with ~17 whole-image maxima per bin
instead of one pass per kernel cell (~200).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from splatblox_ros.core.costmap import INSCRIBED, LETHAL, UNKNOWN
from splatblox_ros.core.grid import Grid2D


def points_in_convex_polygon(pts: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Whether points [N, 2] lie inside (or on) the convex polygon [M, 2] (either winding)."""
    a = polygon
    b = np.roll(polygon, -1, axis=0)
    edge = b - a  # [M, 2]
    rel = pts[:, None, :] - a[None]  # [N, M, 2]
    cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]  # [N, M]
    eps = 1e-9
    return np.all(cross >= -eps, axis=1) | np.all(cross <= eps, axis=1)


def footprint_kernel(polygon: np.ndarray, resolution: float, yaws: np.ndarray) -> np.ndarray:
    """uint8 kernel [k, k] (k odd, centre = robot cell): cells whose centre is inside the footprint
    polygon [M, 2] (base_link, metres) rotated by any of ``yaws`` [rad]."""
    r = float(np.max(np.hypot(polygon[:, 0], polygon[:, 1])))
    h = int(np.ceil(r / resolution)) + 1
    off = np.arange(-h, h + 1) * resolution
    dx, dy = np.meshgrid(off, off)  # kernel[row ~ y, col ~ x]
    pts = np.stack([dx.ravel(), dy.ravel()], axis=1)
    inside = np.zeros(len(pts), bool)
    for yaw in np.atleast_1d(yaws):  # a handful of orientations
        c, s = np.cos(yaw), np.sin(yaw)
        rot = polygon @ np.array([[c, s], [-s, c]])  # rotate the polygon by +yaw
        inside |= points_in_convex_polygon(pts, rot)
    return inside.reshape(dx.shape).astype(np.uint8)


@lru_cache(maxsize=8)
def _bin_kernels(polygon_key: tuple, resolution: float, bins: int, span: float) -> tuple[np.ndarray, ...]:
    """Kernels of every yaw bin (cached: they depend on footprint, resolution and bins only)."""
    polygon = np.array(polygon_key, np.float64).reshape(-1, 2)
    half = 0.5 * span
    return tuple(
        footprint_kernel(polygon, resolution, np.array([k * span - half, k * span, k * span + half])) for k in range(bins)
    )


@lru_cache(maxsize=8)
def _bin_runs(polygon_key: tuple, resolution: float, bins: int, span: float) -> tuple[tuple[tuple[int, int, int], ...], ...]:
    """Per yaw bin, the kernel's runs ``(row, first col, length)`` (cached with the kernels)."""
    out = []
    for kern in _bin_kernels(polygon_key, resolution, bins, span):
        runs = []
        for ky in range(kern.shape[0]):
            nz = np.flatnonzero(kern[ky])
            if len(nz) == 0:
                continue
            cut = np.flatnonzero(np.diff(nz) > 1)
            for a, b in zip(np.r_[nz[0], nz[cut + 1]], np.r_[nz[cut], nz[-1]]):
                runs.append((ky, int(a), int(b - a + 1)))
        out.append(tuple(runs))
    return tuple(out)


def _running_max(img: np.ndarray, lengths) -> dict[int, np.ndarray]:
    """Horizontal running maxima of ``img`` [R, C] uint8: ``{L: [R, C - L + 1]}`` with
    ``out[L][r, c] = max(img[r, c : c + L])`` for each of ``lengths`` (powers of two by doubling,
    the rest as the maximum of two overlapping power-of-two windows)."""
    lengths = sorted(set(lengths))
    table = {1: img}
    p = 1
    while 2 * p <= lengths[-1]:
        prev = table[p]
        table[2 * p] = cv2.max(prev[:, :-p], prev[:, p:])
        p *= 2
    for n in lengths:
        if n not in table:
            q = 1 << (n.bit_length() - 1)
            hq = table[q]
            table[n] = cv2.max(hq[:, : hq.shape[1] - (n - q)], hq[:, n - q :])
    return table


class CostmapView:
    """Precomputed lookups of a costmap for rollouts.

    Args:
        grid: Grid2D of uint8 Nav2 costs [rows, cols] (254 lethal, 253 inscribed, 255 unknown),
            in the frame the rollouts live in (``odom``).
        footprint: [M, 2] convex footprint polygon in base_link [m] (symmetric under a half turn
            for a rectangle centred on base_link; bins cover [0, pi) then).
        unknown_cost: the cost [0, 254] that replaces 255 and that off-map points get.
        yaw_bins: footprint orientations precomputed (0 = centre cost only).
    """

    def __init__(self, grid: Grid2D, footprint: np.ndarray, unknown_cost: int, yaw_bins: int = 16) -> None:
        if grid.data.dtype != np.uint8:
            raise ValueError(f"costmap must hold uint8 Nav2 costs, got {grid.data.dtype}")
        self.grid = grid
        self.resolution = float(grid.resolution)
        self.rows, self.cols = grid.shape
        self.unknown_cost = int(unknown_cost)
        eff = np.where(grid.data == UNKNOWN, np.uint8(self.unknown_cost), grid.data).astype(np.uint8)
        self.centre = np.pad(eff, 1, constant_values=self.unknown_cost)  # [rows+2, cols+2]
        self._centre_flat = self.centre.ravel()
        self._inv_res = np.float32(1.0 / self.resolution)
        self._ox = np.float32(grid.origin[0] - 1.5 * self.resolution)  # padded col p <-> floor((x - ox) / res)
        self._oy = np.float32(grid.origin[1] - 1.5 * self.resolution)
        self.footprint = np.asarray(footprint, np.float64)
        self.yaw_bins = int(yaw_bins)
        self._fp_flat = None
        if self.yaw_bins > 0:
            sym = self._half_turn_symmetric(self.footprint)
            self._yaw_span = (np.pi if sym else 2 * np.pi) / self.yaw_bins
            key = (tuple(self.footprint.ravel()), self.resolution, self.yaw_bins, self._yaw_span)
            m = _bin_kernels(*key)[0].shape[0] // 2
            bin_runs = _bin_runs(*key)
            # padded by the kernel's half-width beyond the unknown ring: every window lies inside
            big = np.pad(eff, m + 1, constant_values=self.unknown_cost)
            hmax = _running_max(big, [n for runs in bin_runs for _, _, n in runs])
            R, C = self.rows + 2, self.cols + 2
            self.footprint_max = np.empty((self.yaw_bins, R, C), np.uint8)  # [K, rows+2, cols+2] uint8
            for k, runs in enumerate(bin_runs):  # a few orientations, each a max over its kernel's runs
                acc = self.footprint_max[k]
                if not runs:  # an empty kernel (a footprint smaller than a cell, off its centre): OpenCV's own rule
                    dil = cv2.dilate(big, _bin_kernels(*key)[k], borderType=cv2.BORDER_CONSTANT, borderValue=self.unknown_cost)
                    np.copyto(acc, dil[m : m + R, m : m + C])
                    continue
                wins = [hmax[n][ky : ky + R, a : a + C] for ky, a, n in runs]
                if len(wins) == 1:
                    np.copyto(acc, wins[0])
                else:
                    cv2.max(wins[0], wins[1], dst=acc)
                    for win in wins[2:]:
                        cv2.max(acc, win, dst=acc)
            self._fp_flat = self.footprint_max.ravel()
            self._plane = (self.rows + 2) * (self.cols + 2)

    @staticmethod
    def _half_turn_symmetric(poly: np.ndarray) -> bool:
        neg = -poly
        d = np.linalg.norm(poly[:, None, :] - neg[None, :, :], axis=2)
        return bool(np.all(d.min(axis=1) < 1e-9))

    def lowest_footprint_cost(self) -> np.ndarray:
        """[rows, cols] uint8: per cell, the lowest over the yaw bins of the maximum cost under the
        footprint (what the robot touches there in its best orientation). Needs yaw bins."""
        if self._fp_flat is None:
            raise ValueError("lowest_footprint_cost needs footprint yaw bins (yaw_bins > 0)")
        return self.footprint_max.min(axis=0)[1:-1, 1:-1]

    def flat_index(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Flat indices into the padded maps for points (x, y) [any shape, m]; off-map points land
        on the unknown ring."""
        col = (x - self._ox) * self._inv_res
        row = (y - self._oy) * self._inv_res
        np.clip(col, 0, self.cols + 1, out=col)
        np.clip(row, 0, self.rows + 1, out=row)
        return row.astype(np.int32) * np.int32(self.cols + 2) + col.astype(np.int32)

    def centre_cost(self, flat: np.ndarray) -> np.ndarray:
        """uint8 cost at the points' cells (unknown replaced)."""
        return self._centre_flat.take(flat)

    def yaw_bin(self, yaw: np.ndarray) -> np.ndarray:
        """Footprint bin [int32] of headings ``yaw`` [rad]."""
        k = np.floor(yaw * np.float32(1.0 / self._yaw_span) + np.float32(0.5)).astype(np.int32)
        return k - (k // self.yaw_bins) * self.yaw_bins  # k % bins (numpy's integer remainder is ~7x slower)

    def footprint_cost(self, flat: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """uint8 maximum cost under the footprint at the points' cells and headings (centre cost if
        no bins were built)."""
        if self._fp_flat is None:
            return self.centre_cost(flat)
        idx = self.yaw_bin(yaw) * np.int32(self._plane) + flat
        return self._fp_flat.take(idx)

    def pose_cost(self, x, y, yaw) -> tuple[np.ndarray, np.ndarray]:
        """(centre cost, footprint cost) at poses (arrays or scalars)."""
        xa = np.atleast_1d(np.asarray(x, np.float32)).copy()
        ya = np.atleast_1d(np.asarray(y, np.float32)).copy()
        flat = self.flat_index(xa, ya)
        return self.centre_cost(flat), self.footprint_cost(flat, np.atleast_1d(np.asarray(yaw, np.float32)))

    def footprint_cells(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of the grid cells whose centre lies inside the footprint polygon at one
        pose (the exact footprint; the collision check's yaw-bin kernels cover a little more)."""
        c, s = np.cos(yaw), np.sin(yaw)
        poly = self.footprint @ np.array([[c, s], [-s, c]]) + np.array([x, y])
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        ox, oy = self.grid.origin
        c0, c1 = int(np.ceil((lo[0] - ox) / self.resolution)), int(np.floor((hi[0] - ox) / self.resolution))
        r0, r1 = int(np.ceil((lo[1] - oy) / self.resolution)), int(np.floor((hi[1] - oy) / self.resolution))
        c0, r0 = max(c0, 0), max(r0, 0)
        c1, r1 = min(c1, self.cols - 1), min(r1, self.rows - 1)
        if c1 < c0 or r1 < r0:
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        rr, cc = np.meshgrid(np.arange(r0, r1 + 1), np.arange(c0, c1 + 1), indexing="ij")
        rr, cc = rr.ravel(), cc.ravel()
        pts = np.stack([ox + cc * self.resolution, oy + rr * self.resolution], axis=1)
        inside = points_in_convex_polygon(pts, poly)
        return rr[inside], cc[inside]

    def cleared_under(self, x: float, y: float, yaw: float) -> tuple[CostmapView, int]:
        """Nav2's footprint clearing, where the robot stands in collision by this map: the view with
        the lethal and inscribed cells whose centre lies inside the footprint at (x, y, yaw) lowered
        to the highest free cost (252), and how many cells that changed. The robot occupies those
        cells, so they hold no obstacle at the map's resolution; left as they are, every rollout
        from the pose "collides" (its first points overlap them) and the controller can only stop.
        Cells the collision check's yaw-bin kernel covers beyond the exact footprint stay as they
        are (a wall the robot grazes is not pushed back). ``self`` and 0 where the pose is not in
        collision."""
        if not self.in_collision(x, y, yaw)[0]:
            return self, 0
        rr, cc = self.footprint_cells(x, y, yaw)
        data = self.grid.data
        hit = (data[rr, cc] >= INSCRIBED) & (data[rr, cc] != UNKNOWN)
        if not hit.any():
            return self, 0
        cleared = data.copy()
        cleared[rr[hit], cc[hit]] = INSCRIBED - 1
        grid = Grid2D(cleared, self.grid.origin, self.grid.resolution, self.grid.z)
        return CostmapView(grid, self.footprint, self.unknown_cost, self.yaw_bins), int(hit.sum())

    def in_collision(self, x, y, yaw, use_footprint: bool = True) -> np.ndarray:
        """Collision at poses: centre inscribed or lethal, or (``use_footprint``) a lethal cell under
        the footprint."""
        c, f = self.pose_cost(x, y, yaw)
        hit = c >= INSCRIBED
        if use_footprint:
            hit |= f >= LETHAL
        return hit
