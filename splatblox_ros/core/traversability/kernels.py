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
def raised_lethal_cells(xyz, cost, opacity, x0, y0, inv_res, rows, cols, min_opacity, ground_cells, height_min,
                        height_max, full_opacity, threshold, min_height):
    """Pass 1 of the ``lethal_min_height`` rule over the points that count (see :func:`band_points`;
    the point test is written out in both kernels: a shared helper returning a tuple ran 6x slower).

    Args:
        threshold: float64 lethal weighted cost; min_height: float32 [m] above ground.
    Returns:
        ([rows * cols] bool cells holding a lethal point higher than ``min_height``, whether any
        lethal point lies at most ``min_height`` high).
    """
    raised = np.zeros(rows * cols, np.bool_)
    any_low = False
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for i in range(xyz.shape[0]):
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
        if wc >= threshold:
            if hh <= min_height:
                any_low = True
            else:
                raised[f] = True
    return raised, any_low


@njit(cache=True, nogil=True)
def band_points(xyz, cost, opacity, x0, y0, inv_res, rows, cols, min_opacity, ground_cells, height_min, height_max,
                full_opacity, threshold, min_height, drop_low, near, raised_height, pliable_min_cost, lethal_cost):
    """The counted points' per-cell maximum weighted cost, and the pliable ones among them, in one pass.

    A point counts if it falls in the grid, its opacity reaches ``min_opacity``, its cost is finite
    and its height above ``ground_cells`` lies in [``height_min``, ``height_max``]; with
    ``drop_low``, a lethal one (weighted cost >= ``threshold``) at most ``min_height`` high counts
    only where ``near`` (its cell is near a raised lethal point).

    Args:
        xyz: [M, 3] float32 odom points; cost, opacity: [M] float32.
        x0, y0: float32 grid corner (origin - res / 2); inv_res: float32 1 / resolution.
        rows, cols: grid shape; ground_cells: [rows * cols] float32 ground height per cell (NaN unknown).
        min_opacity, height_min, height_max, min_height, raised_height, pliable_min_cost, lethal_cost: float32.
        full_opacity, threshold: float64.
        near: [rows * cols] bool.
    Returns:
        (how many points count; flat [K] int64 cells, h [K] float32 heights above ground, pc [K]
        float32 costs of the counted points whose cost lies in [``pliable_min_cost``,
        ``lethal_cost``), in input order; [rows * cols] float32 per-cell maximum of float32(weighted
        cost), NaN for cells without points; [rows * cols] bool cells with a counted point higher
        than ``raised_height`` whose cost reaches ``pliable_min_cost``).
    """
    m = xyz.shape[0]
    n = rows * cols
    flat = np.empty(m, np.int64)
    h = np.empty(m, np.float32)
    pc = np.empty(m, np.float32)
    peak = np.full(n, np.nan, np.float32)
    pliable = np.zeros(n, np.bool_)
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
        if drop_low and wc >= threshold and hh <= min_height and not near[f]:
            continue
        n_used += 1
        if c >= pliable_min_cost and c < lethal_cost:  # pliable vegetation: what fill_vegetation_interior reads
            flat[k] = f
            h[k] = hh
            pc[k] = c
            k += 1
        v = np.float32(wc)
        p = peak[f]
        if np.isnan(p):
            p = np.float32(0.0)
        peak[f] = v if v > p else p
        if hh > raised_height and c >= pliable_min_cost:
            pliable[f] = True
    return n_used, flat[:k], h[:k], pc[:k], peak, pliable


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
