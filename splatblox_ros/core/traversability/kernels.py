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
def band_points(xyz, cost, opacity, x0, y0, inv_res, rows, cols, min_opacity, ground_cells, height_min, height_max,
                full_opacity, threshold, min_height, split_low, raised_height, pliable_min_cost, lethal_cost):
    """The counted points' per-cell maximum weighted cost, and the pliable ones among them, in one pass.

    A point counts if it falls in the grid, its opacity reaches ``min_opacity``, its cost is finite
    and its height above ``ground_cells`` lies in [``height_min``, ``height_max``]. With
    ``split_low`` (the ``lethal_min_height`` rule), the lethal ones (weighted cost >= ``threshold``)
    at most ``min_height`` high are kept apart, per cell, for the caller to add where a raised
    lethal point is near (such a point is never pliable: its cost is at least ``threshold``).

    Args:
        xyz: [M, 3] float32 odom points; cost, opacity: [M] float32.
        x0, y0: float32 grid corner (origin - res / 2); inv_res: float32 1 / resolution.
        rows, cols: grid shape; ground_cells: [rows * cols] float32 ground height per cell (NaN unknown).
        min_opacity, height_min, height_max, min_height, raised_height, pliable_min_cost, lethal_cost: float32.
        full_opacity, threshold: float64.
    Returns:
        n_used: how many points count (the low lethal ones apart);
        flat [K] int64 cells, h [K] float32 heights above ground, pc [K] float32 costs of the
        counted points whose cost lies in [``pliable_min_cost``, ``lethal_cost``), in input order;
        peak [rows * cols] float32 per-cell maximum of float32(weighted cost), NaN for cells without points;
        pliable [rows * cols] bool cells with a point higher than ``raised_height`` whose cost
        reaches ``pliable_min_cost``;
        raised [rows * cols] bool cells with a lethal point higher than ``min_height`` (with ``split_low``);
        n_low, peak_low, pliable_low: the same per cell for the low lethal points alone.
    """
    m = xyz.shape[0]
    n = rows * cols
    flat = np.empty(m, np.int64)
    h = np.empty(m, np.float32)
    pc = np.empty(m, np.float32)
    peak = np.full(n, np.nan, np.float32)
    pliable = np.zeros(n, np.bool_)
    raised = np.zeros(n, np.bool_)
    n_low = np.zeros(n, np.int64)
    peak_low = np.full(n, np.nan, np.float32)
    pliable_low = np.zeros(n, np.bool_)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    k = 0
    n_used = 0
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
        # numpy's promotion: float64 clip(c, 0, 1) * min(1, clip(o, 0, 1) / full_opacity)
        wc = np.float64(min(max(c, zero), one)) * min(1.0, np.float64(min(max(o, zero), one)) / full_opacity)
        v = np.float32(wc)
        if split_low and wc >= threshold:
            if hh <= min_height:
                n_low[f] += 1
                p = peak_low[f]
                if np.isnan(p):
                    p = zero
                peak_low[f] = v if v > p else p
                if hh > raised_height and c >= pliable_min_cost:
                    pliable_low[f] = True
                continue
            raised[f] = True
        n_used += 1
        if c >= pliable_min_cost and c < lethal_cost:  # pliable vegetation: what fill_vegetation_interior reads
            flat[k] = f
            h[k] = hh
            pc[k] = c
            k += 1
        p = peak[f]
        if np.isnan(p):
            p = zero
        peak[f] = v if v > p else p
        if hh > raised_height and c >= pliable_min_cost:
            pliable[f] = True
    return n_used, flat[:k], h[:k], pc[:k], peak, pliable, raised, n_low, peak_low, pliable_low


@njit(cache=True, nogil=True)
def scan_heights(scan, x0, y0, inv_res, rows, cols, ground_cells):
    """(cells [K] int64, h [K] float32) of the scan returns ([N, 3] float32) inside the grid, in input
    order: flat cell index and height above ``ground_cells`` (NaN where the ground is unknown)."""
    m = scan.shape[0]
    cells = np.empty(m, np.int64)
    h = np.empty(m, np.float32)
    k = 0
    for i in range(m):
        cf = (scan[i, 0] - x0) * inv_res
        rf = (scan[i, 1] - y0) * inv_res
        if not (cf >= 0 and cf < cols and rf >= 0 and rf < rows):  # NaN compares False
            continue
        f = np.int64(rf) * cols + np.int64(cf)
        cells[k] = f
        h[k] = scan[i, 2] - ground_cells[f]
        k += 1
    return cells[:k], h[:k]
