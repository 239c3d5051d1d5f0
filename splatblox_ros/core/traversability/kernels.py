"""Numba kernels of the cost-volume ESDF (``cost_esdf.cost_volume_esdf``): one pass over the
~10^6 sampled points instead of a chain of whole-array masks and compactions.

Every kernel gives bit for bit what the numpy code it replaced gave: the same float32 arithmetic
(numba keeps float32 - float32 in float32 and does not contract without ``fastmath``), numpy's
comparison of a float32 array with a Python float done in float32 (the thresholds come in as
float32), and the points kept in their input order. ``cache=True, nogil=True``, one thread.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def bin_band(xyz, cost, opacity, x0, y0, inv_res, rows, cols, min_opacity, ground_cells, height_min, height_max,
             full_opacity):
    """The points that fall in the grid, are opaque enough, have a finite cost and lie in the height band.

    Args:
        xyz: [M, 3] float32 odom points; cost, opacity: [M] float32.
        x0, y0: float32 grid corner (origin - res / 2); inv_res: float32 1 / resolution.
        rows, cols: grid shape; min_opacity, height_min, height_max: float32 thresholds.
        ground_cells: [rows * cols] float32 ground height per cell (NaN unknown).
        full_opacity: float64.
    Returns:
        (flat [K] int64 cell indices, h [K] float32 heights above ground, wc [K] float64
        ``clip(c) * min(1, clip(o) / full_opacity)``, pc [K] float32 the points' costs), in input order.
    """
    m = xyz.shape[0]
    flat = np.empty(m, np.int64)
    h = np.empty(m, np.float32)
    wc = np.empty(m, np.float64)
    pc = np.empty(m, np.float32)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    k = 0
    for i in range(m):
        cf = (xyz[i, 0] - x0) * inv_res
        rf = (xyz[i, 1] - y0) * inv_res
        if not (cf >= 0 and cf < cols and rf >= 0 and rf < rows):  # NaN compares False
            continue
        o = opacity[i]
        c = cost[i]
        if not (o >= min_opacity) or not np.isfinite(c):
            continue
        f = np.int64(rf) * cols + np.int64(cf)
        hh = xyz[i, 2] - ground_cells[f]
        if not (hh >= height_min and hh <= height_max):  # NaN ground or z drops the point
            continue
        oc = min(max(o, zero), one)
        cc = min(max(c, zero), one)
        w = min(1.0, np.float64(oc) / full_opacity)
        flat[k] = f
        h[k] = hh
        wc[k] = np.float64(cc) * w
        pc[k] = c
        k += 1
    return flat[:k].copy(), h[:k].copy(), wc[:k].copy(), pc[:k].copy()


@njit(cache=True, nogil=True)
def cell_max(flat, wc, n):
    """[n] float32 per-cell maximum of ``float32(wc)`` over the points of each cell; NaN for empty cells."""
    peak = np.full(n, np.nan, np.float32)
    for i in range(flat.shape[0]):
        f = flat[i]
        v = np.float32(wc[i])
        p = peak[f]
        if np.isnan(p):
            p = np.float32(0.0)
        peak[f] = v if v > p else p
    return peak
