"""Exact signed 2D Euclidean distance transform of an occupancy grid.

Distances are between cell centres, in metres:

* a free cell holds the distance to the nearest occupied cell (> 0; ``+inf`` when the grid
  holds no occupied cell at all),
* an occupied cell holds minus the distance to the nearest free cell (<= -resolution),
* an unobserved cell is NaN (it still counts as free for the distances of the others: unknown
  space is not an obstacle here; the costmap marks it unknown).

This is exactly ``scipy.ndimage.distance_transform_edt(~occupied, sampling=res)`` outside and
``-distance_transform_edt(occupied, sampling=res)`` inside, computed with the ``edt`` package
(Felzenszwalb-Huttenlocher lower envelopes, about 2-3x faster than scipy on these grids). The
inside transform runs only on the bounding box of the occupied cells padded by one free ring,
which is exact: clamping any outside free cell onto that ring never increases its distance.
"""

from __future__ import annotations

import edt as _edt
import numpy as np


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
    if not resolution > 0:
        raise ValueError(f"resolution must be > 0 m, got {resolution}")
    rows, cols = occ.shape
    out = np.empty(occ.shape, dtype=np.float32)
    if not occ.any():
        out[:] = np.inf
    else:
        out[:] = _edt.edt(~occ, anisotropy=(resolution, resolution), black_border=False, parallel=threads)
        r_any = np.flatnonzero(occ.any(axis=1))
        c_any = np.flatnonzero(occ.any(axis=0))
        r0, r1 = r_any[0], r_any[-1] + 1
        c0, c1 = c_any[0], c_any[-1] + 1
        if r0 == 0 and c0 == 0 and r1 == rows and c1 == cols and occ.all():
            out[:] = -np.inf  # every cell occupied: no free cell to measure to
        else:
            inside = _inside_box(occ, r0, r1, c0, c1, resolution, threads)
            sub = out[r0:r1, c0:c1]
            m = occ[r0:r1, c0:c1]
            sub[m] = -inside[m]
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
