"""The LiDAR ESDF path's speed-ups give the outputs of the code they replaced.

Each ``_ref_*`` function below is the implementation as it was before its speed-up, kept here as
the reference (the gsplat pattern: a slow twin the tests compare against). The inputs are real
simulator scans (S1: bushes and a tree on mulch; S2: trees and bushes on rocky ground; OS1-32,
1024 columns, seed 1000, the robot moving 0.5 m per scan so the window re-centres), the arguments
the mapper passes on them, and random lattices and clouds. Outputs are compared with
``np.array_equal`` (NaN == NaN, same dtype): every speed-up is bit-identical. Most are so by
construction (same float operations in the same order); the sparse inside search of
``signed_distance`` relies on the ``edt`` package giving each cell the smallest of its free
neighbours' per-offset distances, which these tests check rather than assume.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import fields

import edt
import numpy as np
import pytest
from scipy import ndimage

from splatblox_ros.core.esdf import LidarEsdfConfig, knot_times
from splatblox_ros.core.esdf import distance as D
from splatblox_ros.core.esdf import ground as G
from splatblox_ros.core.esdf import mapper as M
from splatblox_ros.core.robot import load_robot
from splatblox_ros.sim import make_scenario
from splatblox_ros.sim.lidar import LidarConfig

_BIG = np.float32(1e6)


# ---------------------------------------------------------------- references (the code before)
def _ref_slope_cone(z: np.ndarray, step: float, max_iter: int | None = None) -> np.ndarray:
    g = np.where(np.isfinite(z), z, _BIG).astype(np.float32)
    d = np.array([[math.sqrt(2), 1, math.sqrt(2)], [1, 0, 1], [math.sqrt(2), 1, math.sqrt(2)]], dtype=np.float32)
    structure = -step * d
    n = max_iter if max_iter is not None else z.shape[0] + z.shape[1]
    for _ in range(n):
        nxt = ndimage.grey_erosion(g, structure=structure, mode="nearest")
        if np.array_equal(nxt, g):
            break
        g = nxt
    g[g >= _BIG * 0.5] = np.nan
    return g


def _ref_bilinear(values: np.ndarray, origin: tuple[float, float], spacing: float, xy: np.ndarray) -> np.ndarray:
    rows, cols = values.shape
    xy = np.asarray(xy, dtype=np.float64)
    # within half a cell outside the outer centres the field is extrapolated linearly (when all
    # four corners are known); farther out it clamps to the border cells
    fx = np.clip((xy[:, 0] - origin[0]) / spacing, -0.5, cols - 0.5)
    fy = np.clip((xy[:, 1] - origin[1]) / spacing, -0.5, rows - 0.5)
    c0 = np.clip(np.floor(fx).astype(np.int64), 0, max(cols - 2, 0))
    r0 = np.clip(np.floor(fy).astype(np.int64), 0, max(rows - 2, 0))
    c1 = np.minimum(c0 + 1, cols - 1)
    r1 = np.minimum(r0 + 1, rows - 1)
    ax_lin = (fx - c0).astype(np.float32) if cols > 1 else np.zeros(len(xy), np.float32)
    ay_lin = (fy - r0).astype(np.float32) if rows > 1 else np.zeros(len(xy), np.float32)
    corners = [values[r0, c0], values[r0, c1], values[r1, c0], values[r1, c1]]
    valid = [np.isfinite(v) for v in corners]
    all_ok = valid[0] & valid[1] & valid[2] & valid[3]
    ax = np.where(all_ok, ax_lin, np.clip(ax_lin, 0.0, 1.0))
    ay = np.where(all_ok, ay_lin, np.clip(ay_lin, 0.0, 1.0))
    weights = [(1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay]
    acc = np.zeros(len(xy), dtype=np.float32)
    wsum = np.zeros(len(xy), dtype=np.float32)
    for v, ok, w in zip(corners, valid, weights):  # the four corners
        w = np.where(ok, w, 0.0).astype(np.float32)
        acc += w * np.where(ok, v, 0.0)
        wsum += w
    with np.errstate(invalid="ignore", divide="ignore"):
        out = acc / wsum
    out[~(wsum > 1e-6)] = np.nan
    return out.astype(np.float32)


def _ref_neighbour_low(
    z_low: np.ndarray, weight: np.ndarray, radius_cells: float, tol: float
) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = z_low.shape
    offs = G._window_offsets(radius_cells)
    q = np.full(z_low.shape, np.nan)
    if not offs:
        return np.zeros(z_low.shape, dtype=bool), q
    r = max(max(abs(dr), abs(dc)) for dr, dc, _ in offs)
    valid = np.isfinite(z_low) & (weight > 0)
    zp = np.pad(np.where(valid, z_low, np.inf), r, constant_values=np.inf)
    wp = np.pad(np.where(valid, weight, 0.0), r, constant_values=0.0)
    w_low = np.zeros(z_low.shape)
    w_all = np.zeros(z_low.shape)
    k = np.zeros(z_low.shape, dtype=np.int32)
    with np.errstate(invalid="ignore"):
        for dr, dc, _ in offs:  # a loop over the window's offsets, not over cells
            zn = zp[r + dr : r + dr + rows, r + dc : r + dc + cols]
            wn = wp[r + dr : r + dr + rows, r + dc : r + dc + cols]
            w_all += wn
            w_low += np.where(zn <= z_low + tol, wn, 0.0)
            k += wn > 0
        judged = np.isfinite(z_low) & (k >= G._MIN_NEIGHBOURS)
        below = judged & (w_low < G._NEIGHBOUR_QUANTILE * w_all)
    ri, ci = np.nonzero(below)
    if len(ri):
        z_n = np.stack([zp[ri + r + dr, ci + r + dc] for dr, dc, _ in offs], axis=-1)  # [M, K]
        w_n = np.stack([wp[ri + r + dr, ci + r + dc] for dr, dc, _ in offs], axis=-1)
        order = np.argsort(z_n, axis=-1)  # empty neighbours (inf, weight 0) last
        cum = np.cumsum(np.take_along_axis(w_n, order, axis=-1), axis=-1)
        idx = np.argmax(cum >= G._NEIGHBOUR_QUANTILE * cum[:, -1:], axis=-1)
        q[ri, ci] = np.take_along_axis(np.take_along_axis(z_n, order, axis=-1), idx[:, None], axis=-1)[:, 0]
    return judged, q


def _ref_supported_low(
    flat: np.ndarray, z: np.ndarray, shape: tuple[int, int], cfg: G.GroundConfig
) -> tuple[np.ndarray, np.ndarray]:
    ncell = shape[0] * shape[1]
    n_out = np.zeros(ncell, dtype=np.int32)
    if len(flat) == 0:
        return np.full(shape, np.nan, dtype=np.float32), n_out.reshape(shape)
    order = np.lexsort((z, flat))
    fs, zs = flat[order], z[order].astype(np.float64)
    first = np.flatnonzero(np.r_[True, fs[1:] != fs[:-1]])
    cells = fs[first]
    count = np.diff(np.r_[first, len(fs)])
    # one sorted key over (cell, height): the low band's end is one searchsorted per cell
    z0 = float(zs.min())
    step = cfg.max_slope * cfg.cell_size  # height change across one cell on the steepest ground
    span = float(zs.max()) - z0 + cfg.ground_tolerance + step + 1.0  # no query reaches the next cell's keys
    key = fs.astype(np.float64) * span + (zs - z0)
    off = np.zeros(len(cells), dtype=np.int64)  # returns set aside at the bottom of each cell
    far = None
    for rnd in range(G._MAX_STRIP_ROUNDS + 1):  # a few rounds over all cells at once
        left = count - off
        ok = left >= cfg.min_points
        pick = first + off + np.floor(cfg.low_quantile * np.maximum(left - 1, 0)).astype(np.int64)
        zl = np.where(ok, zs[np.minimum(pick, len(zs) - 1)], np.nan)
        z_low = np.full(ncell, np.nan)
        z_low[cells] = zl
        if cfg.min_support <= 1:
            break
        hi = np.searchsorted(key, cells * span + (np.nan_to_num(zl) - z0) + cfg.ground_tolerance, side="right")
        band = np.where(ok, hi - (first + off), 0)
        band_grid = np.zeros(ncell)
        band_grid[cells] = np.minimum(band, cfg.min_support)  # votes: a weak cell counts less, a dense one no more
        judged, ref = _ref_neighbour_low(
            z_low.reshape(shape), band_grid.reshape(shape), cfg.support_radius / cfg.cell_size, cfg.ground_tolerance
        )
        judged, ref = judged.reshape(-1)[cells], ref.reshape(-1)[cells]
        below = np.isfinite(ref)  # more than ground_tolerance below the neighbours' lower quartile
        # the cell's own returns at its neighbours' ground level speak against its low band
        r_c = np.nan_to_num(ref) - z0
        at_ref = np.searchsorted(key, cells * span + r_c + cfg.ground_tolerance + step, side="right")
        at_ref -= np.searchsorted(key, cells * span + r_c - cfg.ground_tolerance, side="left")
        weak = ok & ((band < cfg.min_support) | (below & (band < at_ref)))
        bad = weak & below
        if far is None:
            # cells with too few neighbours to judge (between far scan rings) are judged against a
            # local plane through the judged cells around them that passed, out to fill_radius
            passed = np.zeros(ncell, dtype=bool)
            passed[cells] = ok & judged & ~bad
            far = _ref_fill_ground(z_low.reshape(shape), passed.reshape(shape), cfg.fill_radius / cfg.cell_size).reshape(-1)
        with np.errstate(invalid="ignore"):
            bad |= weak & ~judged & (zl < far[cells] - cfg.ground_tolerance)
        if not bad.any():
            break
        if rnd == G._MAX_STRIP_ROUNDS:
            z_low[cells[bad]] = np.nan  # still an outlier: no ground value in this cell
            break
        off = off + np.where(bad, band, 0)
    n_out[cells] = off
    return z_low.astype(np.float32).reshape(shape), n_out.reshape(shape)


def _ref_column_min(pts: np.ndarray, size: float) -> np.ndarray:
    if len(pts) == 0:
        return np.zeros(0, dtype=np.float32)
    ij = np.floor(pts[:, :2] / size).astype(np.int64)
    key = (ij[:, 0] << 32) ^ (ij[:, 1] & 0xFFFFFFFF)
    _, inv = np.unique(key, return_inverse=True)
    zmin = np.full(inv.max() + 1, np.inf, dtype=np.float32)
    np.minimum.at(zmin, inv, pts[:, 2])
    return zmin[inv]


def _ref_plane_fit(
    flat: np.ndarray, xy: np.ndarray, z: np.ndarray, shape: tuple[int, int], origin: tuple[float, float], cfg: G.GroundConfig
) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = shape
    ncell = rows * cols
    c = cfg.cell_size
    count = np.bincount(flat, minlength=ncell).reshape(shape)
    out = np.full(shape, np.nan, dtype=np.float32)
    if len(flat) == 0:
        return out, count.astype(np.int32)
    # coordinates relative to the lattice origin, in metres
    x = xy[:, 0].astype(np.float64) - origin[0]
    y = xy[:, 1].astype(np.float64) - origin[1]
    zz = z.astype(np.float64)

    def mom(w=None):
        m = np.bincount(flat, weights=w, minlength=ncell).reshape(shape).astype(np.float64)
        return ndimage.uniform_filter(m, size=3, mode="constant", cval=0.0) * 9.0

    n, sx, sy, sz = mom(), mom(x), mom(y), mom(zz)
    sxx, syy, sxy, sxz, syz = mom(x * x), mom(y * y), mom(x * y), mom(x * zz), mom(y * zz)
    zmin = np.full(ncell, np.inf)
    zmax = np.full(ncell, -np.inf)
    np.minimum.at(zmin, flat, zz)
    np.maximum.at(zmax, flat, zz)
    zmin = ndimage.minimum_filter(zmin.reshape(shape), size=3, mode="nearest")
    zmax = ndimage.maximum_filter(zmax.reshape(shape), size=3, mode="nearest")

    own = count >= max(cfg.min_points, 1)
    if not own.any():
        return out, count.astype(np.int32)
    r_i, c_i = np.nonzero(own)
    cx, cy = c_i * c, r_i * c  # cell centres relative to the origin
    N, Sx, Sy, Sz = n[own], sx[own], sy[own], sz[own]
    # moments about the cell centre
    mx, my = Sx - cx * N, Sy - cy * N
    mxx = sxx[own] - 2 * cx * Sx + cx * cx * N
    myy = syy[own] - 2 * cy * Sy + cy * cy * N
    mxy = sxy[own] - cx * Sy - cy * Sx + cx * cy * N
    mxz, myz = sxz[own] - cx * Sz, syz[own] - cy * Sz
    lam = cfg.ridge * N * c * c / 12.0 + 1e-9
    A = np.stack([np.stack([N, mx, my], -1), np.stack([mx, mxx + lam, mxy], -1), np.stack([my, mxy, myy + lam], -1)], -2)
    b = np.stack([Sz, mxz, myz], -1)
    sol = np.linalg.solve(A, b[..., None])[..., 0]
    h, gx, gy = sol[:, 0], sol[:, 1], sol[:, 2]
    steep = np.hypot(gx, gy) > cfg.max_slope
    h = np.where(steep, Sz / N, h)  # a fit steeper than ground can be is not ground: the mean height instead
    slack = cfg.max_slope * c
    h = np.clip(h, zmin[own] - slack, zmax[own] + slack)
    out[own] = h.astype(np.float32)
    return out, count.astype(np.int32)


def _ref_estimate_ground_coarse(
    points: np.ndarray,
    origin: tuple[float, float],
    shape: tuple[int, int],
    cfg: G.GroundConfig,
    prior: np.ndarray | None = None,
) -> G.GroundEstimate:
    c = cfg.cell_size
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    flat, inside = G._cell_index(pts[:, :2], origin, c, shape)
    flat, pts = flat[inside], pts[inside]
    z = pts[:, 2]
    step = cfg.max_slope * c

    # Stages 1-2: low quantile per cell, below-ground outliers set aside.
    z_low, n_outliers = _ref_supported_low(flat, z, shape, cfg)
    # Stage 3: slope cone (prior cells take part as bounds).
    cone_in = z_low if prior is None else np.where(np.isfinite(z_low), z_low, prior)
    if prior is not None:
        cone_in = np.fmin(cone_in, np.where(np.isfinite(prior), prior + cfg.ground_tolerance, np.nan))
    bound = _ref_slope_cone(cone_in, step)
    seen = np.isfinite(z_low) & (z_low <= bound + cfg.ground_tolerance)
    g0 = np.where(seen, np.fmin(z_low, bound), np.nan).astype(np.float32)

    # Stage 4: inlier band around the surface, plane refit, twice with a tightening band.
    vertical_ok = (z - _ref_column_min(pts, cfg.column_size)) <= cfg.ground_tolerance
    est = g0
    n_ground = np.zeros(shape, dtype=np.int32)
    for above in (cfg.ground_tolerance + step * 0.5, cfg.ground_tolerance):
        g_pts = _ref_bilinear(est, origin, c, pts[:, :2])
        dz = z - g_pts
        inl = vertical_ok & np.isfinite(dz) & (dz >= -cfg.ground_tolerance - step * 0.5) & (dz <= above)
        h, n_ground = _ref_plane_fit(flat[inl], pts[inl, :2], z[inl], shape, origin, cfg)
        # keep only cells whose own stage-3 value was a ground observation
        est = np.where(np.isfinite(g0), np.where(np.isfinite(h), h, g0), np.nan).astype(np.float32)

    supported = np.isfinite(est)
    if prior is not None:
        use_prior = ~supported & np.isfinite(prior)
        est = np.where(use_prior, prior, est).astype(np.float32)
        supported = supported | use_prior
    height = _ref_fill_ground(est, supported, cfg.fill_radius / c)
    return G.GroundEstimate(
        height.astype(np.float32), supported, n_ground, (float(origin[0]), float(origin[1])), c, n_outliers
    )


def _ref_fill_ground(values: np.ndarray, valid: np.ndarray, radius_cells: float, min_cells: int = 1) -> np.ndarray:
    near = G._fill_nearest(values, valid, radius_cells)
    if valid.all() or not valid.any():
        return near
    r = max(1, int(math.ceil(radius_cells)))
    size = 2 * r + 1
    rows, cols = values.shape
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float64)
    w = valid.astype(np.float64)
    h = np.where(valid, values, 0.0).astype(np.float64)

    def box(a):
        return ndimage.uniform_filter(a, size=size, mode="constant", cval=0.0) * (size * size)

    sw, sx, sy = box(w), box(w * xx), box(w * yy)
    sxx, syy, sxy = box(w * xx * xx), box(w * yy * yy), box(w * xx * yy)
    sh, sxh, syh = box(w * h), box(w * xx * h), box(w * yy * h)
    # moments about each cell's own position (dx = x_n - x_c)
    mx = sx - xx * sw
    my = sy - yy * sw
    mxx = sxx - 2 * xx * sx + xx * xx * sw
    myy = syy - 2 * yy * sy + yy * yy * sw
    mxy = sxy - xx * sy - yy * sx + xx * yy * sw
    mxh = sxh - xx * sh
    myh = syh - yy * sh
    lam = 0.05 * np.maximum(sw, 1.0)  # ridge on the slope terms [cells^2 per supported cell]
    A = np.stack(
        [np.stack([sw, mx, my], -1), np.stack([mx, mxx + lam, mxy], -1), np.stack([my, mxy, myy + lam], -1)], -2
    )
    b = np.stack([sh, mxh, myh], -1)
    todo = ~valid & np.isfinite(near) & (sw >= min_cells)
    out = near.copy()
    if todo.any():
        A_t, b_t = A[todo], b[todo]
        det_ok = np.abs(np.linalg.det(A_t)) > 1e-9
        sol = np.zeros_like(b_t)
        sol[det_ok] = np.linalg.solve(A_t[det_ok], b_t[det_ok][..., None])[..., 0]
        fill = np.where(det_ok, sol[:, 0], out[todo])
        out[todo] = fill.astype(np.float32)
    return out


def _ref_signed_distance(occupied: np.ndarray, resolution: float, observed: np.ndarray | None = None, threads: int = 1) -> np.ndarray:
    occ = np.ascontiguousarray(occupied, dtype=bool)
    rows, cols = occ.shape
    out = np.empty(occ.shape, dtype=np.float32)
    if not occ.any():
        out[:] = np.inf
    else:
        out[:] = edt.edt(~occ, anisotropy=(resolution, resolution), black_border=False, parallel=threads)
        r_any = np.flatnonzero(occ.any(axis=1))
        c_any = np.flatnonzero(occ.any(axis=0))
        r0, r1 = r_any[0], r_any[-1] + 1
        c0, c1 = c_any[0], c_any[-1] + 1
        if r0 == 0 and c0 == 0 and r1 == rows and c1 == cols and occ.all():
            out[:] = -np.inf
        else:
            pr0, pr1 = max(r0 - 1, 0), min(r1 + 1, rows)
            pc0, pc1 = max(c0 - 1, 0), min(c1 + 1, cols)
            sub_occ = np.ascontiguousarray(occ[pr0:pr1, pc0:pc1])
            d = edt.edt(sub_occ, anisotropy=(resolution, resolution), black_border=False, parallel=threads)
            inside = d[r0 - pr0 : r0 - pr0 + (r1 - r0), c0 - pc0 : c0 - pc0 + (c1 - c0)]
            sub = out[r0:r1, c0:c1]
            m = occ[r0:r1, c0:c1]
            sub[m] = -inside[m]
    if observed is not None:
        out[~np.asarray(observed, dtype=bool)] = np.nan
    return out


def _ref_kth_smallest_per_bin(bins: np.ndarray, values: np.ndarray, nbins: int, k: int) -> np.ndarray:
    out = np.full(nbins, np.inf, dtype=np.float32)
    if len(bins) == 0:
        return out
    if k == 1:
        np.minimum.at(out, bins, values.astype(np.float32))
        return out
    order = np.lexsort((values, bins))
    sb, sv = bins[order], values[order]
    first = np.searchsorted(sb, np.arange(nbins), side="left")
    count = np.searchsorted(sb, np.arange(nbins), side="right") - first
    ok = count >= k
    out[ok] = sv[first[ok] + k - 1]
    return out


class _RefMapper(M.LidarEsdfMapper):
    """The mapper with the code before the speed-ups (the module functions are swapped in by ``_reference``)."""

    def _update_occupancy(
        self, p_odom: np.ndarray, h: np.ndarray, known: np.ndarray, obstacle: np.ndarray, h_sensor: float,
        stats: M.IntegrationStats,
    ) -> None:
        """The pre-speed-up occupancy update (np.add.at difference array, np.unique hits)."""
        cfg, res = self.cfg, self._res
        rows, cols = self._rows, self._cols
        top = cfg.max_obstacle_height
        # sensor cell and its centre (the polar table's origin)
        sc = int(math.floor(self._sensor_xyz[0] / res)) - self._ix0
        sr = int(math.floor(self._sensor_xyz[1] / res)) - self._iy0
        ox, oy = (self._ix0 + sc + 0.5) * res, (self._iy0 + sr + 0.5) * res

        # hits: obstacle points' cells
        col = np.floor(p_odom[:, 0] / res).astype(np.int64) - self._ix0
        row = np.floor(p_odom[:, 1] / res).astype(np.int64) - self._iy0
        hit_flat = np.unique(row[obstacle] * cols + col[obstacle])

        # Each beam clears, in 2D, the part of its path where it runs below the band's top
        # (height linear along the beam from the sensor's to the point's height above ground):
        # a beam passing over a car at 1.3 m does not clear the car. Intervals are accumulated
        # per (sector, range bin) with a difference array.
        nb, nrng = cfg.azimuth_bins, self._n_range
        dx = p_odom[known, 0] - ox
        dy = p_odom[known, 1] - oy
        r2 = np.hypot(dx, dy)
        hp = h[known]
        b = self._azimuth_bin(dx, dy)
        hs = np.float32(h_sensor)
        with np.errstate(divide="ignore", invalid="ignore"):
            if hs <= top:
                u_a = np.zeros_like(hp)
                u_b = np.where(hp <= top, 1.0, (top - hs) / (hp - hs))
            else:
                u_a = np.where(hp < top, (hs - top) / (hs - hp), 1.0)
                u_b = np.where(hp < top, 1.0, 0.0)
        # a beam ending on an obstacle stops short of it; one ending on the ground clears its own cell
        ob = obstacle[known]
        end = np.where(u_b >= 1.0, np.where(ob, r2 - cfg.clear_margin, r2 + 0.5 * res), u_b * r2)
        ia = np.clip(np.ceil(u_a * r2 / res), 0, nrng).astype(np.int64)
        ib = np.clip(np.floor(end / res), 0, nrng).astype(np.int64)
        ok = ib > ia
        diff = np.zeros((nb, nrng + 2), dtype=np.int32)
        np.add.at(diff, (b[ok], ia[ok]), 1)
        np.add.at(diff, (b[ok], ib[ok]), -1)
        cleared = np.cumsum(diff, axis=1)[:, : nrng + 1] > 0
        # no clearing behind the nearest obstacle of a sector (nor of its neighbours)
        near = _ref_kth_smallest_per_bin(b[ob], r2[ob], nb, cfg.clear_block_points)
        e = cfg.clear_erode_bins
        if e > 0:
            near = np.stack([np.roll(near, s) for s in range(-e, e + 1)]).min(axis=0)  # 2e+1 shifted copies
        cap = np.floor(np.maximum(near - cfg.clear_margin, 0.0) / res)
        cleared &= np.arange(nrng + 1)[None, :] < cap[:, None]
        cleared[:, nrng] = False

        miss = np.zeros((rows, cols), dtype=bool)
        if 0 <= sr < rows and 0 <= sc < cols and cleared.any():
            table = self._polar_table()
            view = table[rows - 1 - sr : 2 * rows - 1 - sr, cols - 1 - sc : 2 * cols - 1 - sc]
            # only the box the clearing can reach
            reach = int(np.flatnonzero(cleared.any(axis=0)).max()) + 1
            r_lo, r_hi = max(sr - reach, 0), min(sr + reach + 1, rows)
            c_lo, c_hi = max(sc - reach, 0), min(sc + reach + 1, cols)
            miss[r_lo:r_hi, c_lo:c_hi] = cleared.reshape(-1)[view[r_lo:r_hi, c_lo:c_hi]]

        lo = self._logodds
        np.add(lo, cfg.log_odds_miss, out=lo, where=miss)
        lo_flat = lo.reshape(-1)
        miss_flat = miss.reshape(-1)
        # a cell hit this scan is not also missed
        lo_flat[hit_flat] += cfg.log_odds_hit - cfg.log_odds_miss * miss_flat[hit_flat]
        np.clip(lo, cfg.log_odds_min, cfg.log_odds_max, out=lo)
        self._observed |= miss
        self._observed.reshape(-1)[hit_flat] = True
        stats.n_hit_cells = int(len(hit_flat))
        stats.n_cleared_cells = int(miss.sum())


# ---------------------------------------------------------------- inputs
def _sim_scans(name: str, n: int) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """``n`` OS1 scans ([N, 3] float32 finite returns, lidar frame), their poses and stamps."""
    robot = load_robot("ghost")
    sc = make_scenario(name, 1000, robot, lidar=LidarConfig.from_robot(robot.lidar, rate_hz=10.0))
    w = sc.world
    x0, y0, _ = sc.start
    yaw = float(np.arctan2(sc.goal[1] - y0, sc.goal[0] - x0))
    out = []
    for k in range(n):
        x, y = x0 + 0.5 * k * np.cos(yaw), y0 + 0.5 * k * np.sin(yaw)
        T = w.ground_pose(x, y, yaw + 0.05 * np.sin(k)) @ robot.T_base_lidar
        stamp = 100_000_000_000 + k * 100_000_000
        s = w.lidar_scan(T, stamp)
        pts = np.stack([s["x"], s["y"], s["z"]], axis=-1).reshape(-1, 3)
        keep = np.isfinite(pts).all(axis=1) & (np.abs(pts).sum(axis=1) > 0)
        out.append((np.ascontiguousarray(pts[keep], dtype=np.float32), T, stamp))
    return out


@pytest.fixture(scope="module")
def scans() -> dict[str, list[tuple[np.ndarray, np.ndarray, int]]]:
    return {name: _sim_scans(name, 7) for name in ("S1", "S2")}


@pytest.fixture(scope="module")
def ground_calls(scans) -> list[tuple[np.ndarray, tuple[float, float], tuple[int, int], G.GroundConfig, np.ndarray]]:
    """The arguments ``LidarEsdfMapper.integrate`` passes to ``estimate_ground_coarse`` on the scans."""
    calls = []
    real = M.estimate_ground_coarse

    def spy(points, origin, shape, cfg, prior):
        calls.append((points.copy(), origin, shape, cfg, prior.copy()))
        return real(points, origin, shape, cfg, prior)

    robot = load_robot("ghost")
    mp = pytest.MonkeyPatch()
    mp.setattr(M, "estimate_ground_coarse", spy)
    try:
        for seq in scans.values():
            m = M.LidarEsdfMapper(LidarEsdfConfig(), robot_height=robot.height)
            for pts, T, stamp in seq:
                m.integrate(pts, T, stamp)
    finally:
        mp.undo()
    return calls


def _equal(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


# ---------------------------------------------------------------- ground
def test_slope_cone_matches_iterated_grey_erosion(ground_calls) -> None:
    cfg = ground_calls[0][3]
    step = cfg.max_slope * cfg.cell_size
    # the cone inputs of the mapper's scans: each scan's own low quantiles under its prior
    for points, origin, shape, c, prior in ground_calls:
        flat, inside = G._cell_index(points[:, :2], origin, c.cell_size, shape)
        z_low, _ = G._supported_low(flat[inside], points[inside, 2], shape, c)
        cone_in = np.fmin(np.where(np.isfinite(z_low), z_low, prior), prior + c.ground_tolerance)
        assert _equal(G.slope_cone(cone_in, step), _ref_slope_cone(cone_in, step))
    rng = np.random.default_rng(0)
    for t in range(200):
        r, c = rng.integers(1, 30, 2)
        z = (rng.normal(0.0, 3.0, (r, c)) * rng.choice([1e-3, 1.0, 100.0])).astype(np.float32)
        z[rng.random((r, c)) < rng.random()] = np.nan
        step = float(rng.choice([0.01, 0.1, 0.2887, 1.0, 3.0]))
        max_iter = None if t % 3 else int(rng.integers(1, 5))
        assert _equal(G.slope_cone(z, step, max_iter), _ref_slope_cone(z, step, max_iter))



def _ground_equal(a: G.GroundEstimate, b: G.GroundEstimate) -> bool:
    return (a.origin, a.cell_size) == (b.origin, b.cell_size) and all(
        _equal(getattr(a, f), getattr(b, f)) for f in ("height", "supported", "n_ground", "n_outliers")
    )


def test_estimate_ground_coarse_matches_the_reference(ground_calls) -> None:
    """The mapper's calls (scan and prior) and the same scans without a prior."""
    for points, origin, shape, cfg, prior in ground_calls:
        assert _ground_equal(
            G.estimate_ground_coarse(points, origin, shape, cfg, prior),
            _ref_estimate_ground_coarse(points, origin, shape, cfg, prior),
        )
    for points, origin, shape, cfg, _ in ground_calls[::3]:
        assert _ground_equal(
            G.estimate_ground_coarse(points, origin, shape, cfg), _ref_estimate_ground_coarse(points, origin, shape, cfg)
        )


def test_ground_stages_match_the_reference_on_random_clouds() -> None:
    """Stages 1-2 and the column minimum on clouds with low outliers, negative heights and zeros."""
    rng = np.random.default_rng(2)
    cfg = G.GroundConfig()
    for _ in range(20):
        shape = (int(rng.integers(1, 40)), int(rng.integers(1, 40)))
        n = int(rng.integers(0, 5000))
        flat = rng.integers(0, shape[0] * shape[1], n)
        z = rng.normal(-0.5, 0.3, n).astype(np.float32)
        z[rng.random(n) < 0.05] -= 3.0  # below-ground returns
        z[rng.random(n) < 0.02] = 0.0
        for a, b in zip(G._supported_low(flat, z, shape, cfg), _ref_supported_low(flat, z, shape, cfg)):
            assert _equal(a, b)
        pts = np.c_[rng.uniform(-30.0, 30.0, (n, 2)) * rng.choice([0.1, 1.0, 100.0]), z].astype(np.float32)
        assert _equal(G._column_min(pts, 0.1), _ref_column_min(pts, 0.1))


def test_plane_fit_matches_the_reference() -> None:
    rng = np.random.default_rng(6)
    cfg = G.GroundConfig()
    for _ in range(30):
        shape = (int(rng.integers(1, 40)), int(rng.integers(1, 40)))
        n = int(rng.integers(0, 3000))
        xy = rng.uniform(-0.25, np.array(shape[::-1]) * 0.5 - 0.25, (n, 2)).astype(np.float32)
        flat, inside = G._cell_index(xy, (0.0, 0.0), 0.5, shape)
        z = (0.2 * xy[:, 0] - 0.1 * xy[:, 1] + rng.normal(0.0, 0.05, n)).astype(np.float32)
        a = G._plane_fit(flat[inside], xy[inside], z[inside], shape, (0.0, 0.0), cfg)
        b = _ref_plane_fit(flat[inside], xy[inside], z[inside], shape, (0.0, 0.0), cfg)
        assert _equal(a[0], b[0]) and _equal(a[1], b[1])


def test_fill_ground_matches_the_reference() -> None:
    rng = np.random.default_rng(3)
    for _ in range(40):
        shape = (int(rng.integers(1, 50)), int(rng.integers(1, 50)))
        values = rng.normal(0.0, 2.0, shape).astype(rng.choice([np.float32, np.float64]))
        valid = rng.random(shape) < rng.random()
        radius = float(rng.choice([1.0, 2.5, 8.0]))
        min_cells = int(rng.choice([1, 3]))
        assert _equal(G.fill_ground(values, valid, radius, min_cells), _ref_fill_ground(values, valid, radius, min_cells))


def test_bilinear_matches_the_reference() -> None:
    rng = np.random.default_rng(4)
    for _ in range(300):
        shape = (int(rng.integers(1, 12)), int(rng.integers(1, 12)))
        values = rng.normal(0.0, 1.0, shape).astype(rng.choice([np.float32, np.float64]))
        values[rng.random(shape) < rng.random() * 0.7] = np.nan
        xy = rng.uniform(-3.0, 15.0, (200, 2)) * rng.choice([0.3, 1.0])
        assert _equal(G.bilinear(values, (0.1, -0.2), 0.7, xy), _ref_bilinear(values, (0.1, -0.2), 0.7, xy))


# ---------------------------------------------------------------- mapper
@contextmanager
def _reference():
    """The module functions the mapper calls, swapped for their references while a reference runs."""
    mp = pytest.MonkeyPatch()
    for mod, name, ref in _REFERENCES:
        mp.setattr(mod, name, ref)
    try:
        yield
    finally:
        mp.undo()


# (module, name, reference) of the replaced module functions
_REFERENCES: list[tuple[object, str, object]] = [
    (G, "slope_cone", _ref_slope_cone),
    (G, "bilinear", _ref_bilinear),  # upsample's
    (M, "bilinear", _ref_bilinear),
    (M, "estimate_ground_coarse", _ref_estimate_ground_coarse),
    (M, "fill_ground", _ref_fill_ground),
    (M, "signed_distance", _ref_signed_distance),
]


def _mapper_outputs(m: M.LidarEsdfMapper, pts: np.ndarray, T: np.ndarray, stamp: int) -> dict[str, object]:
    st = m.integrate(pts, T, stamp)
    esdf = m.esdf()
    g = m.last_ground
    return {
        "stats": {f.name: getattr(st, f.name) for f in fields(st) if f.name != "timings_ms"},
        "esdf": esdf.data.copy(), "esdf_frame": (esdf.origin, esdf.resolution, esdf.z),
        "log_odds": m.log_odds().data, "observed": m.observed(), "ground_map": m.ground_coarse().data,
        "ground": m.ground().data.copy(), "scan_ground": (g.height, g.supported, g.n_ground, g.n_outliers),
    }


@pytest.mark.slow
def test_mapper_integrate_and_esdf_match_the_reference(scans) -> None:
    """Every output of a scan sequence: stats, ESDF, occupancy, ground maps (the window re-centres)."""
    robot = load_robot("ghost")
    for seq in scans.values():
        new = M.LidarEsdfMapper(LidarEsdfConfig(), robot_height=robot.height)
        ref = _RefMapper(LidarEsdfConfig(), robot_height=robot.height)
        recentred = False
        for pts, T, stamp in seq:
            a = _mapper_outputs(new, pts, T, stamp)
            with _reference():
                b = _mapper_outputs(ref, pts, T, stamp)
            recentred |= a["stats"]["recentred"]
            assert a["stats"] == b["stats"]
            assert a["esdf_frame"] == b["esdf_frame"]
            for key in ("esdf", "log_odds", "observed", "ground_map", "ground"):
                assert _equal(a[key], b[key]), key
            for x, y in zip(a["scan_ground"], b["scan_ground"]):
                assert _equal(x, y)
        assert recentred  # the sequences exercise the window's move


class _OnePieceMapper(M.LidarEsdfMapper):
    """The mapper with ``integrate`` and ``_update_occupancy`` as they were before they were split
    into one method per step (#21); the helpers they call (``_place``, ``_fuse_ground``, the polar
    table) were not changed by the split and are inherited."""

    def integrate(
        self,
        points_lidar: np.ndarray,
        T_odom_lidar: np.ndarray,
        stamp_ns: int,
        point_times_ns: np.ndarray | None = None,
        knot_times_ns: np.ndarray | None = None,
        T_odom_lidar_knots: np.ndarray | None = None,
    ) -> M.IntegrationStats:
        """Integrate one scan.

        Args:
            points_lidar: [N, 3] float32 points in the LiDAR frame [m]; NaN/inf rows are dropped.
            T_odom_lidar: [4, 4] float64 sensor pose at ``stamp_ns`` (the clearing origin).
            stamp_ns: scan stamp [ns]; earlier than the previous scan's resets the map.
            point_times_ns: optional [N] int64 absolute time of each point [ns] (motion compensation).
            knot_times_ns, T_odom_lidar_knots: optional [K] int64 and [K, 4, 4] sensor poses across
                the scan; with ``point_times_ns`` each point uses the pose at its own time.

        Returns:
            ``IntegrationStats``.
        """
        cfg = self.cfg
        stats = M.IntegrationStats()
        tm = stats.timings_ms
        t0 = time.perf_counter()
        stamp_ns = int(stamp_ns)
        if self._last_stamp_ns is not None and stamp_ns < self._last_stamp_ns:
            self.reset()
            stats.reset = True
        T = np.asarray(T_odom_lidar, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ValueError(f"T_odom_lidar must be a finite 4x4 transform, got shape {T.shape}")
        pts = np.asarray(points_lidar, dtype=np.float32).reshape(-1, 3)
        r3 = np.sqrt(np.einsum("ij,ij->i", pts, pts))
        keep = np.isfinite(r3) & (r3 >= cfg.min_range) & (r3 <= cfg.max_range)
        pts = pts[keep]
        if point_times_ns is not None and knot_times_ns is not None and T_odom_lidar_knots is not None:
            times = np.asarray(point_times_ns, dtype=np.int64).reshape(-1)
            if len(times) != len(keep):
                raise ValueError(f"point_times_ns has {len(times)} entries for {len(keep)} points")
            p_odom = M.deskew(pts, times[keep], knot_times_ns, T_odom_lidar_knots)
        else:
            p_odom = (pts.astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
        stats.n_points = len(p_odom)
        self._last_stamp_ns = stamp_ns
        self._sensor_xyz = T[:3, 3].copy()
        sx, sy = float(T[0, 3]), float(T[1, 3])
        stats.recentred = self._place(sx, sy)
        tm["transform"] = (time.perf_counter() - t0) * 1e3

        # ground: this scan with the map's ground as prior
        t1 = time.perf_counter()
        prior = np.where(self._ground_w > 0, self._ground, np.nan).astype(np.float32)
        est = M.estimate_ground_coarse(p_odom, self._coarse_origin(), self._ground.shape, cfg.ground, prior)
        self.last_ground = est
        self._fuse_ground(est)
        h_cls = M._fill_nearest(est.height, np.isfinite(est.height), np.inf)  # classify everything we can
        g_pts = M.bilinear(h_cls, est.origin, est.cell_size, p_odom[:, :2])
        h = p_odom[:, 2] - g_pts
        known = np.isfinite(h)
        # beyond the window the ground is extrapolated: such points may clear (up to the window's
        # edge) but never mark
        x0, y0 = self.origin
        half = 0.5 * self._res
        in_win = (
            (p_odom[:, 0] >= x0 - half) & (p_odom[:, 0] < x0 - half + self._cols * self._res)
            & (p_odom[:, 1] >= y0 - half) & (p_odom[:, 1] < y0 - half + self._rows * self._res)
        )
        obstacle = known & (h >= cfg.min_obstacle_height) & (h <= cfg.max_obstacle_height) & in_win
        lowpts = known & (h < cfg.min_obstacle_height)
        stats.n_obstacle = int(obstacle.sum())
        stats.n_ground = int(lowpts.sum())
        stats.n_overhang = int((known & (h > cfg.max_obstacle_height)).sum())
        tm["ground"] = (time.perf_counter() - t1) * 1e3

        t2 = time.perf_counter()
        g_s = float(M.bilinear(h_cls, est.origin, est.cell_size, self._sensor_xyz[None, :2])[0])
        h_sensor = float(self._sensor_xyz[2]) - g_s if np.isfinite(g_s) else 0.0
        self._update_occupancy(p_odom, h, known, obstacle, h_sensor, stats)
        tm["occupancy"] = (time.perf_counter() - t2) * 1e3
        self._esdf_cache = None
        self._ground_cache = None
        tm["integrate_total"] = (time.perf_counter() - t0) * 1e3
        return stats

    def _update_occupancy(
        self, p_odom: np.ndarray, h: np.ndarray, known: np.ndarray, obstacle: np.ndarray, h_sensor: float,
        stats: M.IntegrationStats,
    ) -> None:
        """Hits at obstacle points; misses where beams crossed the obstacle band.

        Args:
            p_odom: [N, 3] points in odom; h: [N] height above local ground [m] (NaN unknown);
            known: [N] finite ``h``; obstacle: [N] obstacle points inside the window;
            h_sensor: sensor height above its local ground [m].
        """
        cfg, res = self.cfg, self._res
        rows, cols = self._rows, self._cols
        top = cfg.max_obstacle_height
        # sensor cell and its centre (the polar table's origin)
        sc = int(math.floor(self._sensor_xyz[0] / res)) - self._ix0
        sr = int(math.floor(self._sensor_xyz[1] / res)) - self._iy0
        ox, oy = (self._ix0 + sc + 0.5) * res, (self._iy0 + sr + 0.5) * res

        # hits: obstacle points' cells (a mask, not np.unique: no sort)
        col = np.floor(p_odom[:, 0] / res).astype(np.int64) - self._ix0
        row = np.floor(p_odom[:, 1] / res).astype(np.int64) - self._iy0
        hit_mask = np.zeros(rows * cols, dtype=bool)
        hit_mask[row[obstacle] * cols + col[obstacle]] = True
        hit_flat = np.flatnonzero(hit_mask)

        # Each beam clears, in 2D, the part of its path where it runs below the band's top
        # (height linear along the beam from the sensor's to the point's height above ground):
        # a beam passing over a car at 1.3 m does not clear the car. Intervals are accumulated
        # per (sector, range bin) with a difference array.
        nb, nrng = cfg.azimuth_bins, self._n_range
        dx = p_odom[known, 0] - ox
        dy = p_odom[known, 1] - oy
        r2 = np.hypot(dx, dy)
        hp = h[known]
        b = self._azimuth_bin(dx, dy)
        hs = np.float32(h_sensor)
        with np.errstate(divide="ignore", invalid="ignore"):
            if hs <= top:
                u_a = np.zeros_like(hp)
                u_b = np.where(hp <= top, 1.0, (top - hs) / (hp - hs))
            else:
                u_a = np.where(hp < top, (hs - top) / (hs - hp), 1.0)
                u_b = np.where(hp < top, 1.0, 0.0)
        # a beam ending on an obstacle stops short of it; one ending on the ground clears its own cell
        ob = obstacle[known]
        end = np.where(u_b >= 1.0, np.where(ob, r2 - cfg.clear_margin, r2 + 0.5 * res), u_b * r2)
        ia = np.clip(np.ceil(u_a * r2 / res), 0, nrng).astype(np.int64)
        ib = np.clip(np.floor(end / res), 0, nrng).astype(np.int64)
        # no clearing behind the nearest obstacle of a sector (nor of its neighbours): each
        # interval is cut at its sector's cap before it is accumulated
        near = M._kth_smallest_per_bin(b[ob], r2[ob], nb, cfg.clear_block_points)
        e = cfg.clear_erode_bins
        if e > 0:
            near = np.stack([np.roll(near, s) for s in range(-e, e + 1)]).min(axis=0)  # 2e+1 shifted copies
        cap = np.floor(np.maximum(near - cfg.clear_margin, 0.0) / res)
        ib = np.minimum(ib, cap[b]).astype(np.int64)  # ib <= n_range: finite
        ok = ib > ia
        width = nrng + 2
        diff = np.bincount(b[ok] * width + ia[ok], minlength=nb * width)
        diff -= np.bincount(b[ok] * width + ib[ok], minlength=nb * width)
        cleared = np.cumsum(diff.reshape(nb, width), axis=1)[:, : nrng + 1] > 0
        cleared[:, nrng] = False

        miss = np.zeros((rows, cols), dtype=bool)
        if 0 <= sr < rows and 0 <= sc < cols and ok.any():
            table = self._polar_table()
            view = table[rows - 1 - sr : 2 * rows - 1 - sr, cols - 1 - sc : 2 * cols - 1 - sc]
            # only the box the clearing can reach
            reach = int(ib[ok].max())
            r_lo, r_hi = max(sr - reach, 0), min(sr + reach + 1, rows)
            c_lo, c_hi = max(sc - reach, 0), min(sc + reach + 1, cols)
            miss[r_lo:r_hi, c_lo:c_hi] = cleared.reshape(-1)[view[r_lo:r_hi, c_lo:c_hi]]

        lo = self._logodds
        np.add(lo, cfg.log_odds_miss, out=lo, where=miss)
        lo_flat = lo.reshape(-1)
        miss_flat = miss.reshape(-1)
        # a cell hit this scan is not also missed
        lo_flat[hit_flat] += cfg.log_odds_hit - cfg.log_odds_miss * miss_flat[hit_flat]
        np.clip(lo, cfg.log_odds_min, cfg.log_odds_max, out=lo)
        self._observed |= miss
        self._observed.reshape(-1)[hit_flat] = True
        stats.n_hit_cells = int(len(hit_flat))
        stats.n_cleared_cells = int(np.count_nonzero(miss))


def _timed_scans(name: str, n: int) -> list[dict[str, object]]:
    """``n`` OS1 scans of a robot driving 0.5 m per scan (the window re-centres), then one scan
    stamped before the last (the map resets). Every other scan carries per-point times (the
    columns swept over 100 ms) and pose knots along the motion, for motion compensation."""
    robot = load_robot("ghost")
    sc = make_scenario(name, 1000, robot, lidar=LidarConfig.from_robot(robot.lidar, rate_hz=10.0))
    w = sc.world
    x0, y0, _ = sc.start
    yaw = float(np.arctan2(sc.goal[1] - y0, sc.goal[0] - x0))

    def pose(s: float) -> np.ndarray:  # s: metres along the path
        return w.ground_pose(x0 + s * np.cos(yaw), y0 + s * np.sin(yaw), yaw + 0.05 * np.sin(2.0 * s)) @ robot.T_base_lidar

    out = []
    for i, k in enumerate([*range(n), n - 2]):
        stamp = 100_000_000_000 + k * 100_000_000 + (50_000_000 if i == n else 0)
        T = pose(0.5 * k)
        s = w.lidar_scan(T, stamp)
        pts = np.stack([s["x"], s["y"], s["z"]], axis=-1).reshape(-1, 3).astype(np.float32)
        pts[np.abs(pts).sum(axis=1) == 0] = np.nan  # no return: the mapper drops it
        scan = {"points": pts, "T": T, "stamp": stamp}
        if k % 2:
            col = np.broadcast_to(np.arange(s.shape[1]), s.shape).reshape(-1)
            scan["point_times_ns"] = stamp + (col * (100_000_000 // s.shape[1])).astype(np.int64)
            knots = knot_times(stamp, int(scan["point_times_ns"].max()), 8)
            scan["knot_times_ns"] = knots
            scan["T_odom_lidar_knots"] = np.stack([pose(0.5 * k + 0.5 * (t - stamp) / 100_000_000) for t in knots])
        out.append(scan)
    return out


def test_split_integrate_matches_the_one_piece_version() -> None:
    """S1 and S3, 8 scans each (re-centre, motion compensation, a reset): after every scan the
    stats, the log-odds, the observed cells, both ground maps, the scan's ground and the ESDF are
    bit-identical."""
    robot = load_robot("ghost")
    for name in ("S1", "S3"):
        new = M.LidarEsdfMapper(LidarEsdfConfig(), robot_height=robot.height)
        old = _OnePieceMapper(LidarEsdfConfig(), robot_height=robot.height)
        seen = {"recentred": False, "reset": False, "deskewed": False}
        for scan in _timed_scans(name, 7):
            args = {k: v for k, v in scan.items() if k not in ("points", "T", "stamp")}
            st_new = new.integrate(scan["points"], scan["T"], scan["stamp"], **args)
            st_old = old.integrate(scan["points"], scan["T"], scan["stamp"], **args)
            seen["recentred"] |= st_new.recentred
            seen["reset"] |= st_new.reset
            seen["deskewed"] |= bool(args)
            assert set(st_new.timings_ms) == set(st_old.timings_ms)
            for f in fields(st_new):
                if f.name != "timings_ms":
                    assert getattr(st_new, f.name) == getattr(st_old, f.name), f.name
            assert st_new.n_obstacle > 0 and st_new.n_cleared_cells > 0
            for get in ("log_odds", "observed", "ground_coarse", "ground", "esdf"):
                a, b = getattr(new, get)(), getattr(old, get)()
                if isinstance(a, np.ndarray):
                    assert _equal(a, b), get
                else:
                    assert (a.origin, a.resolution, a.z) == (b.origin, b.resolution, b.z), get
                    assert _equal(a.data, b.data), get
            for f in ("height", "supported", "n_ground", "n_outliers"):
                assert _equal(getattr(new.last_ground, f), getattr(old.last_ground, f)), f
        assert all(seen.values()), seen


def test_kth_smallest_per_bin_matches_a_lexicographic_sort() -> None:
    rng = np.random.default_rng(1)
    for t in range(100):
        n, nb = int(rng.integers(0, 3000)), int(rng.integers(1, 800))
        bins = rng.integers(0, nb, n)
        values = rng.normal(0.0, rng.choice([1e-3, 1.0, 30.0]), n)
        values = values.astype(np.float32 if t % 2 else np.float64)
        values[rng.random(n) < 0.1] = 0.0
        values[rng.random(n) < 0.05] = -0.0
        for k in (1, 2, 3):
            assert _equal(M._kth_smallest_per_bin(bins, values, nb, k), _ref_kth_smallest_per_bin(bins, values, nb, k))


# ---------------------------------------------------------------- distance
def test_signed_distance_matches_the_reference(scans) -> None:
    """The mapper's occupancy grids of the sim sequences, and random grids: sparse to solid,
    blobs deeper than the sparse inside search (its bounding-box fallback), several resolutions."""
    robot = load_robot("ghost")
    grids = []
    for seq in scans.values():
        m = M.LidarEsdfMapper(LidarEsdfConfig(), robot_height=robot.height)
        for pts, T, stamp in seq:
            m.integrate(pts, T, stamp)
            grids.append((m.occupied(), 0.05, m.observed()))
    rng = np.random.default_rng(5)
    for _ in range(60):
        shape = (int(rng.integers(1, 120)), int(rng.integers(1, 120)))
        occ = rng.random(shape) < rng.choice([0.001, 0.01, 0.05, 0.3, 0.7, 0.95])
        if (it := int(rng.integers(0, 4))) > 0:
            occ = ndimage.binary_dilation(occ, iterations=it)
        grids.append((occ, float(rng.choice([0.03, 0.05, 0.07, 0.1, 1.0])), rng.random(shape) < 0.9))
    blob = ndimage.binary_dilation(np.pad(np.ones((1, 1), dtype=bool), 60), iterations=40)  # 40 cells deep
    grids += [(blob, 0.05, None), (np.ones((5, 7), dtype=bool), 0.05, None), (np.zeros((5, 7), dtype=bool), 0.05, None)]
    deep = 0
    for occ, res, observed in grids:
        assert _equal(D.signed_distance(occ, res, observed), _ref_signed_distance(occ, res, observed))
        if occ.any() and not occ.all():
            deep += int(np.isinf(D._inside_sparse(occ, res)[1]).sum())
    assert deep > 0  # the fallback ran
