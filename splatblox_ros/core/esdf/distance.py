"""Exact signed 2D Euclidean distance transform of an occupancy grid.

Distances are between cell centres, in metres:

* a free cell holds the distance to the nearest occupied cell (> 0; ``+inf`` when the grid
  holds no occupied cell at all),
* an occupied cell holds minus the distance to the nearest free cell (<= -resolution),
* an unobserved cell is NaN (it still counts as free for the distances of the others: unknown
  space is not an obstacle here; the costmap marks it unknown).

This is exactly ``scipy.ndimage.distance_transform_edt(~occupied, sampling=res)`` outside and
``-distance_transform_edt(occupied, sampling=res)`` inside, computed with the ``edt`` package
(Felzenszwalb-Huttenlocher lower envelopes, about 2-3x faster than scipy on these grids).

Inside, obstacles are thin (a few cells on a 5 cm map), so the inside distances are searched
sparsely: per occupied cell, the nearest free cell among the offsets of growing squared length
(``_INSIDE_ROUNDS``), each offset's distance the value the ``edt`` package gives it (read off one
transform of a single free cell), the smallest over the free offsets of the first round that
has one. All offsets of one squared length are searched in the same round, so that is the
nearest free cell. Cells deeper than the last round (rare) take the transform of the occupied
cells' bounding box padded by one free ring, which is exact: clamping any outside free cell
onto that ring never increases its distance.
"""

from __future__ import annotations

from functools import lru_cache

import edt as _edt
import numpy as np

from splatblox_ros.core.checks import check_range

_INSIDE_ROUNDS = (2, 16, 64, 256)  # [cells^2] squared lengths of the offsets searched per round


def signed_distance(
    occupied: np.ndarray, resolution: float, observed: np.ndarray | None = None, threads: int = 1
) -> np.ndarray:
    """Signed distance [rows, cols] float32 in metres.

    Args:
        occupied: [rows, cols] bool, obstacle cells.
        resolution: cell size [m].
        observed: optional [rows, cols] bool; cells that are False become NaN.
        threads: worker threads for the ``edt`` package.

    Returns:
        [rows, cols] float32: > 0 in free space, < 0 inside obstacles, NaN unobserved.
    """
    occ = np.ascontiguousarray(occupied, dtype=bool)
    if occ.ndim != 2:
        raise ValueError(f"occupied must be 2D, got shape {occ.shape}")
    check_range("resolution", resolution, 0, lo_open=True, unit="m")
    rows, cols = occ.shape
    if not occ.any():
        out = np.full(occ.shape, np.inf, dtype=np.float32)
    elif occ.all():
        out = np.full(occ.shape, -np.inf, dtype=np.float32)  # every cell occupied: no free cell to measure to
    else:
        out = np.asarray(
            _edt.edt(~occ, anisotropy=(resolution, resolution), black_border=False, parallel=threads), dtype=np.float32
        )
        flat, inside = _inside_sparse(occ, resolution)
        deep = ~np.isfinite(inside)
        if deep.any():  # deeper than the search: the bounding box transform for those
            r_any = np.flatnonzero(occ.any(axis=1))
            c_any = np.flatnonzero(occ.any(axis=0))
            r0, r1 = r_any[0], r_any[-1] + 1
            c0, c1 = c_any[0], c_any[-1] + 1
            box = _inside_box(occ, r0, r1, c0, c1, resolution, threads)
            r, c = np.divmod(flat[deep], cols)
            inside[deep] = box[r - r0, c - c0]
        np.put(out, flat, -inside)
    if observed is not None:
        out[~np.asarray(observed, dtype=bool)] = np.nan
    return out


def _inside_box(occ: np.ndarray, r0: int, r1: int, c0: int, c1: int, resolution: float, threads: int) -> np.ndarray:
    """Inside distances on the occupied cells' bounding box [r0:r1, c0:c1], computed on the box
    padded by one ring of the grid's own (free) cells, clipped at the grid border."""
    rows, cols = occ.shape
    pr0, pr1 = max(r0 - 1, 0), min(r1 + 1, rows)
    pc0, pc1 = max(c0 - 1, 0), min(c1 + 1, cols)
    sub = np.ascontiguousarray(occ[pr0:pr1, pc0:pc1])
    d = _edt.edt(sub, anisotropy=(resolution, resolution), black_border=False, parallel=threads)
    return d[r0 - pr0 : r0 - pr0 + (r1 - r0), c0 - pc0 : c0 - pc0 + (c1 - c0)]


@lru_cache(maxsize=16)
def _inside_offsets(resolution: float) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The offsets searched inside, by squared length: (R, dy [K], dx [K] int64, their distances [K]
    float32 as the ``edt`` package computes them, each round's end [len(_INSIDE_ROUNDS)])."""
    R = int(np.ceil(np.sqrt(_INSIDE_ROUNDS[-1])))
    img = np.ones((2 * R + 1, 2 * R + 1), dtype=bool)
    img[R, R] = False
    dist = _edt.edt(img, anisotropy=(resolution, resolution), black_border=False)
    dy, dx = (a.reshape(-1) for a in np.mgrid[-R : R + 1, -R : R + 1])
    d2 = dy * dy + dx * dx
    keep = (d2 > 0) & (d2 <= _INSIDE_ROUNDS[-1])
    order = np.argsort(d2[keep], kind="stable")
    dy, dx, d2 = dy[keep][order], dx[keep][order], d2[keep][order]
    value = dist[R + dy, R + dx]
    if not np.all(np.diff(value)[np.diff(d2) > 0] > 0):  # a longer offset must read farther
        raise ValueError(f"inside distances not increasing with length at resolution {resolution}")
    return R, dy, dx, value, np.searchsorted(d2, _INSIDE_ROUNDS, side="right")


def _inside_sparse(occ: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices [M] of the occupied cells and their distance [M] float32 to the nearest free
    cell (inf for those deeper than the last round), searched round by round over the offsets."""
    rows, cols = occ.shape
    R, dy, dx, value, ends = _inside_offsets(float(resolution))
    free = ~occ.reshape(-1)
    flat = np.flatnonzero(occ)
    r, c = np.divmod(flat, cols)
    # cells within R of the border look their offsets up with a bounds check (beyond the grid is
    # not free), the others directly
    edge = (r < R) | (r >= rows - R) | (c < R) | (c >= cols - R)
    out = np.full(len(flat), np.inf, dtype=np.float32)
    todo = np.arange(len(flat))
    lo = 0
    for hi in ends:  # a few rounds over all cells still unresolved, not a loop over cells
        if len(todo) == 0:
            break
        ody, odx = dy[lo:hi, None], dx[lo:hi, None]  # [K, 1]: offsets major, so the minimum runs over rows
        is_free = np.zeros((hi - lo, len(todo)), dtype=bool)
        inner = ~edge[todo]
        t_in, t_edge = todo[inner], todo[~inner]
        is_free[:, inner] = free[flat[t_in][None, :] + (ody * cols + odx)]
        if len(t_edge):
            rr, cc = r[t_edge][None, :] + ody, c[t_edge][None, :] + odx
            inb = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
            is_free[:, ~inner] = inb & free[np.where(inb, rr * cols + cc, 0)]
        best = np.where(is_free, value[lo:hi, None], np.inf).min(axis=0)
        out[todo] = best
        todo = todo[~np.isfinite(best)]
        lo = hi
    return flat, out
