"""Numba CPU kernels of spawning and sampling (issue #22): the same bits as the torch code they stand in for.

The torch code (``spawn.voxel_stats``, ``VoxelStats.neighbourhood``, ``GaussianMapper.sample_points``)
works on every device and stays the reference; on CPU tensors these single-threaded loops replace
its passes over the points, its binary searches and gathers, and its temporaries:

- :func:`voxel_stats_cpu`: voxel keys, the sorted unique keys, each point's voxel, counts and the
  float32 moment sums in point order (as ``index_add_`` adds them), the voxel centres and centroids.
- :func:`neighbour_blocks_cpu`: each new voxel's 27 neighbours (the positions ``searchsorted`` finds,
  V where a neighbour is empty), their counts as a float64 [K, 27] block for torch's (MKL's)
  products with the offsets, the sums over the 27 in the order of torch's reduction (``_sum27``)
  and the batched product ``s1_27^T @ delta`` in the order of torch's ``bmm``;
  :func:`neighbour_moments_cpu` the element-wise rest.
- :func:`pca_shapes_cpu`: the scales and quaternions from ``eigh``'s output (``eigh`` and the square
  roots stay torch's); :func:`replace_sorted_keys_cpu` and :func:`copy_rows_cpu`: the map's
  evict-and-spawn row replacement and its spatial hash.
- :func:`sample_affine_cpu`: ``mean + R S eps`` per sample, R from the quaternion as
  ``geometry.rotmat_entries`` computes it, then ``((M_c0 e_0 + M_c1 e_1) + M_c2 e_2) + mean_c``, in
  float32 operation by operation as the torch path (no fused multiply-adds: numba does not
  contract them without ``fastmath``).

``ENABLED`` switches them off (the tests run the torch path on CPU that way).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from numba import njit
from torch import Tensor

ENABLED = True


def use_numba(t: Tensor) -> bool:
    """Whether the numba kernels serve tensor ``t`` (a CPU tensor, kernels enabled)."""
    return ENABLED and t.device.type == "cpu"


# ------------------------------------------------------------------ voxel statistics
@njit(cache=True, nogil=True)
def _argsort_keys(keys, ijk, max_index):
    """A stable argsort of voxel keys [N] (the lexicographic order of their clamped indices ijk [N, 3]).

    LSD radix passes of 11 bits over compact keys (each index less its minimum, packed into the
    bits the scan's extent needs), or a merge sort when they need more than 44 bits.
    """
    N = keys.shape[0]
    if N == 0:
        return np.zeros(0, dtype=np.int64)
    lo = np.full(3, max_index, dtype=np.int64)
    hi = np.zeros(3, dtype=np.int64)
    for i in range(N):
        for a in range(3):
            lo[a] = min(lo[a], ijk[i, a])
            hi[a] = max(hi[a], ijk[i, a])
    ny, nz = hi[1] - lo[1] + 1, hi[2] - lo[2] + 1
    span = (hi[0] - lo[0] + 1) * ny * nz
    if span > (1 << 44):
        return np.argsort(keys, kind="mergesort")
    compact = np.empty(N, dtype=np.int64)
    for i in range(N):
        compact[i] = ((ijk[i, 0] - lo[0]) * ny + (ijk[i, 1] - lo[1])) * nz + (ijk[i, 2] - lo[2])
    order = np.arange(N)
    tmp = np.empty(N, dtype=np.int64)
    hist = np.empty(2048, dtype=np.int64)
    shift = 0
    while (span - 1) >> shift:
        hist[:] = 0
        for i in range(N):
            hist[(compact[order[i]] >> shift) & 2047] += 1
        total = 0
        for b in range(2048):
            c = hist[b]
            hist[b] = total
            total += c
        for i in range(N):
            j = order[i]
            b = (compact[j] >> shift) & 2047
            tmp[hist[b]] = j
            hist[b] += 1
        order, tmp = tmp, order
        shift += 11
    return order


@njit(cache=True, nogil=True)
def _voxel_stats(points, resolution, offset, max_index, stride_x, stride_y):
    N = points.shape[0]
    keys_all = np.empty(N, dtype=np.int64)
    centre = np.empty((N, 3), dtype=np.float64)
    q = np.empty((N, 3), dtype=np.float32)
    ijk = np.empty((N, 3), dtype=np.int64)
    for i in range(N):
        for a in range(3):
            f = np.floor(points[i, a] / resolution)
            c = (f + 0.5) * resolution
            centre[i, a] = c
            q[i, a] = np.float32(points[i, a] - c)
            ijk[i, a] = min(max(np.int64(f) + offset, 0), max_index)
        keys_all[i] = ijk[i, 0] * stride_x + ijk[i, 1] * stride_y + ijk[i, 2]
    order = _argsort_keys(keys_all, ijk, max_index)
    inverse = np.empty(N, dtype=np.int64)
    V = 0
    for j in range(N):
        i = order[j]
        if j == 0 or keys_all[i] != keys_all[order[j - 1]]:
            V += 1
        inverse[i] = V - 1
    keys = np.empty(V, dtype=np.int64)
    count = np.zeros(V, dtype=np.int64)
    s1 = np.zeros((V, 3), dtype=np.float32)
    s2 = np.zeros((V, 6), dtype=np.float32)
    vox_centre = np.zeros((V, 3), dtype=np.float64)
    for i in range(N):  # point order: the order in which index_add_ adds the moments (and index_put_ writes the centres)
        v = inverse[i]
        keys[v] = keys_all[i]
        count[v] += 1
        x, y, z = q[i, 0], q[i, 1], q[i, 2]
        s1[v, 0] += x
        s1[v, 1] += y
        s1[v, 2] += z
        s2[v, 0] += x * x
        s2[v, 1] += x * y
        s2[v, 2] += x * z
        s2[v, 3] += y * y
        s2[v, 4] += y * z
        s2[v, 5] += z * z
        vox_centre[v, 0] = centre[i, 0]
        vox_centre[v, 1] = centre[i, 1]
        vox_centre[v, 2] = centre[i, 2]
    centroid = np.empty((V, 3), dtype=np.float64)
    for v in range(V):
        n = np.float64(count[v])
        for a in range(3):
            centroid[v, a] = vox_centre[v, a] + np.float64(s1[v, a]) / n
    return keys, inverse, count, centroid, s1, s2


def voxel_stats_cpu(points: Tensor, resolution: float, offset: int, bits: int, stride_x: int, stride_y: int):
    """``(keys [V], inverse [N], count [V], centroid [V, 3] float64, s1 [V, 3], s2 [V, 6] float32)`` of points
    [N, 3] (a CPU tensor), as ``spawn.voxel_stats`` computes them."""
    p = np.ascontiguousarray(points.detach().numpy(), dtype=np.float64)
    out = _voxel_stats(p, float(resolution), int(offset), (1 << bits) - 1, int(stride_x), int(stride_y))
    return tuple(torch.from_numpy(a) for a in out)


# ------------------------------------------------------------------ neighbourhoods
@njit(cache=True, nogil=True, inline="always")
def _sum27(x):
    """torch's sum of 27 float64 values over a non-innermost dimension (``row_sum``: four interleaved
    accumulators over the first 24, the last 3 into the first, then ((a0 + a1) + a2) + a3)."""
    a0 = a1 = a2 = a3 = 0.0
    for i in range(6):
        a0 += x[4 * i]
        a1 += x[4 * i + 1]
        a2 += x[4 * i + 2]
        a3 += x[4 * i + 3]
    for i in range(24, 27):
        a0 += x[i]
    return ((a0 + a1) + a2) + a3


@njit(cache=True, nogil=True)
def _neighbour_blocks(keys, voxels, cols, count, s1, s2, delta):
    V = keys.shape[0]
    K = voxels.shape[0]
    n27 = np.zeros((K, 27), dtype=np.float64)
    A = np.empty((K, 3, 3), dtype=np.float64)
    n = np.empty(K, dtype=np.float64)
    s1_sum = np.empty((K, 3), dtype=np.float64)
    s2_sum = np.empty((K, 6), dtype=np.float64)
    col = np.empty((9, 27), dtype=np.float64)  # one voxel's neighbours: s1 (3) and s2 (6) entries, zeros where empty
    ascending = True
    for k in range(1, K):
        ascending &= voxels[k] > voxels[k - 1]
    start = np.zeros(9, dtype=np.int64)  # per column: the position of the last query's key (ascending voxels)
    for k in range(K):
        base = keys[voxels[k]]
        col[:] = 0.0
        total = 0.0
        for c in range(9):
            q = base + cols[c]  # the dz = -1 key of this (dx, dy) column; dz = 0, +1 follow it
            if ascending:  # the queries of a column ascend with the voxels: walk on from the last one
                p = start[c]
                while p < V and keys[p] < q:
                    p += 1
                start[c] = p
            else:
                p = np.searchsorted(keys, q)
            for dz in range(3):
                if p < V and keys[p] == q + dz:
                    j = 3 * c + dz
                    n27[k, j] = np.float64(np.float32(count[p]))  # count -> float32 -> float64, as the torch gather
                    total += n27[k, j]  # integers: exact in any order
                    for a in range(3):
                        col[a, j] = np.float64(s1[p, a])
                    for a in range(6):
                        col[3 + a, j] = np.float64(s2[p, a])
                    p += 1
        n[k] = total
        for a in range(3):
            s1_sum[k, a] = _sum27(col[a])
        for a in range(6):
            s2_sum[k, a] = _sum27(col[3 + a])
        for a in range(3):  # torch's batched s1_27^T @ delta: products added in order, no fused multiply-adds
            for b in range(3):
                acc = 0.0
                for j in range(27):
                    acc += col[a, j] * delta[j, b]
                A[k, a, b] = acc
    return n27, n, s1_sum, s2_sum, A


def neighbour_blocks_cpu(keys: Tensor, voxels: Tensor, cols: list[int], count: Tensor, s1: Tensor, s2: Tensor,
                         delta: Tensor):
    """The moments of the 27 neighbours of voxels [K] (``cols``: the 9 (dx, dy) key offsets at dz = -1), float64,
    zeros where a neighbour holds no point: ``(n27 [K, 27], n [K], s1 [K, 3], s2 [K, 6], A [K, 3, 3])``, the
    counts, the sums over the 27 in torch's summation order (``_sum27``) and ``A = s1_27^T @ delta`` (delta
    [27, 3] the neighbours' offsets, m) as torch's batched product computes it."""
    out = _neighbour_blocks(keys.numpy(), voxels.numpy().astype(np.int64, copy=False), np.asarray(cols, dtype=np.int64),
                            count.numpy(), s1.numpy(), s2.numpy(), delta.numpy())
    return tuple(torch.from_numpy(a) for a in out)


@njit(cache=True, nogil=True)
def _neighbour_moments(n, s1_sum, n_delta, s2_sum, A, n_dd, sym_full):
    K = n.shape[0]
    count = np.empty(K, dtype=np.int64)
    cov = np.empty((K, 3, 3), dtype=np.float64)
    mean = np.empty(3, dtype=np.float64)
    for k in range(K):
        nn = n[k] if not n[k] < 1.0 else 1.0  # clamp_min(1)
        count[k] = np.int64(n[k])
        for a in range(3):
            mean[a] = (s1_sum[k, a] + n_delta[k, a]) / nn
        for a in range(3):
            for b in range(3):
                s2 = ((s2_sum[k, sym_full[3 * a + b]] + A[k, a, b]) + A[k, b, a]) + n_dd[k, 3 * a + b]
                cov[k, a, b] = s2 / nn - mean[a] * mean[b]
    return count, cov


def neighbour_moments_cpu(n: Tensor, s1_sum: Tensor, n_delta: Tensor, s2_sum: Tensor, A: Tensor, n_dd: Tensor,
                          sym_full: tuple[int, ...]) -> tuple[Tensor, Tensor]:
    """``VoxelStats.neighbourhood``'s element-wise end, (count [K] int64, covariance [K, 3, 3] float64), from the
    torch sums and products over the 27 neighbours (their summation order stays torch's and MKL's)."""
    out = _neighbour_moments(n.numpy(), s1_sum.numpy(), n_delta.numpy(), s2_sum.numpy(), A.numpy(), n_dd.numpy(),
                             np.asarray(sym_full, dtype=np.int64))
    return torch.from_numpy(out[0]), torch.from_numpy(out[1])


# ------------------------------------------------------------------ sampling
@njit(cache=True, nogil=True)
def _sample_affine(eps, quats, s, means, out):
    N, k = eps.shape[0], eps.shape[1]
    one, two, tiny = np.float32(1.0), np.float32(2.0), np.float32(1e-12)
    for n in range(N):
        # geometry.rotmat_entries: the quaternion normalised (torch's norm sums the squares in order), R row-major.
        qx, qy, qz, qw = quats[n, 0], quats[n, 1], quats[n, 2], quats[n, 3]
        nrm = np.sqrt(((qx * qx + qy * qy) + qz * qz) + qw * qw)
        nrm = nrm if not nrm < tiny else tiny
        x, y, z, w = qx / nrm, qy / nrm, qz / nrm, qw / nrm
        r0, r1, r2 = one - two * (y * y + z * z), two * (x * y - z * w), two * (x * z + y * w)
        r3, r4, r5 = two * (x * y + z * w), one - two * (x * x + z * z), two * (y * z - x * w)
        r6, r7, r8 = two * (x * z - y * w), two * (y * z + x * w), one - two * (x * x + y * y)
        m00, m01, m02 = r0 * s[n, 0], r1 * s[n, 1], r2 * s[n, 2]  # M = R S
        m10, m11, m12 = r3 * s[n, 0], r4 * s[n, 1], r5 * s[n, 2]
        m20, m21, m22 = r6 * s[n, 0], r7 * s[n, 1], r8 * s[n, 2]
        mx, my, mz = means[n, 0], means[n, 1], means[n, 2]
        for j in range(k):
            e0, e1, e2 = eps[n, j, 0], eps[n, j, 1], eps[n, j, 2]
            out[n, j, 0] = mx + ((m00 * e0 + m01 * e1) + m02 * e2)
            out[n, j, 1] = my + ((m10 * e0 + m11 * e1) + m12 * e2)
            out[n, j, 2] = mz + ((m20 * e0 + m21 * e1) + m22 * e2)


def sample_affine_cpu(eps: Tensor, quats: Tensor, s: Tensor, means: Tensor) -> Tensor:
    """[N, k, 3] float32: ``means + R S eps`` per sample for eps [N, k, 3], quaternions [N, 4] xyzw (any norm > 0;
    R as ``geometry.rotmat_entries`` makes it), standard deviations ``s`` [N, 3] and means [N, 3] (float32, CPU)."""
    if not all(t.dtype == torch.float32 for t in (eps, quats, s, means)):
        raise ValueError("sample_affine_cpu: float32 tensors only (the kernel's constants are float32)")
    out = torch.empty_like(eps)
    _sample_affine(eps.contiguous().numpy(), quats.contiguous().numpy(), s.contiguous().numpy(), means.contiguous().numpy(),
                   out.numpy())
    return out


# ------------------------------------------------------------------ the spatial hash
@njit(cache=True, nogil=True)
def _merge_sorted_keys(keys_s, rows_s, slots, new_keys):
    N, M = keys_s.shape[0], slots.shape[0]
    gone = np.zeros(N, dtype=np.bool_)
    for i in range(M):
        gone[slots[i]] = True
    order = np.argsort(new_keys, kind="mergesort")
    keys = np.empty(N, dtype=np.int64)
    rows = np.empty(N, dtype=np.int64)
    i = j = n = 0
    while i < N or j < M:
        while i < N and gone[rows_s[i]]:
            i += 1
        if n == N:  # more entries than rows (repeated slots): leave it to the sort
            return keys, rows, False
        if i < N and (j >= M or keys_s[i] < new_keys[order[j]]):
            keys[n], rows[n] = keys_s[i], rows_s[i]
            i += 1
        elif j < M:
            keys[n], rows[n] = new_keys[order[j]], slots[order[j]]
            j += 1
        else:
            break
        if n > 0 and keys[n] == keys[n - 1]:
            return keys, rows, False  # a repeated key: its rows' order would be the sort's own
        n += 1
    return keys, rows, n == N


def replace_sorted_keys_cpu(sorted_keys: tuple[Tensor, Tensor], slots: Tensor, new_keys: Tensor) -> tuple[Tensor, Tensor] | None:
    """``GaussianMap.sorted_keys()`` after the rows ``slots`` [M] (distinct) took the keys ``new_keys`` [M]: the
    other rows' entries kept in order, the new ones merged in (CPU tensors). None where a key repeats (then a
    full sort decides the order of its rows)."""
    keys, rows, ok = _merge_sorted_keys(sorted_keys[0].numpy(), sorted_keys[1].numpy(), slots.numpy(), new_keys.numpy())
    return (torch.from_numpy(keys), torch.from_numpy(rows)) if ok else None


# ------------------------------------------------------------------ PCA shapes
@njit(cache=True, nogil=True)
def _pca_frames(few, e, v):
    """Before the square roots: the clamped eigenvalues [V, 3], the rotation's Shepperd candidate [V, 4] and its
    clamped trace term [V] (``geometry.rotmat_to_quat`` operation by operation)."""
    V = few.shape[0]
    ev = np.empty((V, 3), dtype=np.float64)
    cand = np.empty((V, 4), dtype=np.float64)
    tb = np.empty(V, dtype=np.float64)
    R = np.empty((3, 3), dtype=np.float64)
    t = np.empty(4, dtype=np.float64)
    j = 0
    for i in range(V):
        if few[i]:  # the identity's decomposition: eigenvalues 1, eigenvectors I
            for a in range(3):
                ev[i, a] = 1.0
                for b in range(3):
                    R[a, b] = 1.0 if a == b else 0.0
        else:
            for a in range(3):
                x = e[j, a]
                ev[i, a] = x if not x < 0.0 else 0.0  # clamp_min(0) (NaN stays NaN)
                for b in range(3):
                    R[a, b] = v[j, a, b]
            j += 1
        # Right-handed: the last column times sign(det + 0.5), det by the cofactor expansion.
        det = (R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1]) - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
               + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0]))
        d = det + 0.5
        sgn = np.float64(d > 0.0) - np.float64(d < 0.0)  # torch.sign: 0 for NaN
        for a in range(3):
            R[a, 2] = R[a, 2] * sgn
        r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
        r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
        r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
        t[0] = 1 + r00 + r11 + r22
        t[1] = 1 + r00 - r11 - r22
        t[2] = 1 - r00 + r11 - r22
        t[3] = 1 - r00 - r11 + r22
        best = 0  # argmax: the first maximum, or the first NaN
        if not np.isnan(t[0]):
            for k in range(1, 4):
                if np.isnan(t[k]):
                    best = k
                    break
                if t[k] > t[best]:
                    best = k
        if best == 0:
            cand[i, 0], cand[i, 1], cand[i, 2], cand[i, 3] = r21 - r12, r02 - r20, r10 - r01, t[0]
        elif best == 1:
            cand[i, 0], cand[i, 1], cand[i, 2], cand[i, 3] = t[1], r01 + r10, r02 + r20, r21 - r12
        elif best == 2:
            cand[i, 0], cand[i, 1], cand[i, 2], cand[i, 3] = r01 + r10, t[2], r12 + r21, r02 - r20
        else:
            cand[i, 0], cand[i, 1], cand[i, 2], cand[i, 3] = r02 + r20, r12 + r21, t[3], r10 - r01
        x = t[best]
        tb[i] = x if not x < 1e-12 else 1e-12
    return ev, cand, tb


@njit(cache=True, nogil=True)
def _pca_finish(few, root_ev, cand, root_tb, min_scale, max_scale, isotropic_scale):
    V = few.shape[0]
    scales = np.empty((V, 3), dtype=np.float64)
    quats = np.empty((V, 4), dtype=np.float64)
    c = np.empty(4, dtype=np.float64)
    for i in range(V):
        for a in range(3):
            x = root_ev[i, a]
            x = x if not x < min_scale else min_scale  # clamp(min_scale, max_scale) (NaN stays NaN)
            x = x if not x > max_scale else max_scale
            scales[i, a] = isotropic_scale if few[i] else x
        den = 2 * root_tb[i]
        for k in range(4):
            c[k] = cand[i, k] / den
        nrm = np.sqrt(((c[0] * c[0] + c[1] * c[1]) + c[2] * c[2]) + c[3] * c[3])  # torch's norm: in order
        for k in range(4):
            c[k] = c[k] / nrm
        flip = c[3] < 0
        for k in range(4):
            quats[i, k] = -c[k] if flip else c[k]
    return scales, quats


def pca_shapes_cpu(few: Tensor, evals: Tensor, evecs: Tensor, min_scale: float, max_scale: float,
                   isotropic_scale: float) -> tuple[Tensor, Tensor]:
    """``pca_gaussians``' scales [V, 3] and quaternions [V, 4] (float64) from the eigen-decompositions (evals
    [M, 3], evecs [M, 3, 3], float64) of the M neighbourhoods that are not ``few`` [V] (in row order).

    The two square roots are torch's, on tensors of the torch path's shapes: on large tensors torch's
    ``sqrt`` is MKL's vector one, which is not always the correctly rounded root that numba computes.
    """
    f = few.numpy()
    ev, cand, tb = _pca_frames(f, evals.numpy(), evecs.numpy())
    root_ev, root_tb = torch.from_numpy(ev).sqrt(), torch.from_numpy(tb).sqrt()
    out = _pca_finish(f, root_ev.numpy(), cand, root_tb.numpy(), float(min_scale), float(max_scale), float(isotropic_scale))
    return torch.from_numpy(out[0]), torch.from_numpy(out[1])


# ------------------------------------------------------------------ row replacement
@njit(cache=True, nogil=True)
def _copy_rows(dst, slots, src):
    N, w = dst.shape
    for i in range(slots.shape[0]):
        r = slots[i]
        if r < 0 or r >= N:
            raise IndexError("copy_rows_cpu: row index out of range")
        for a in range(w):
            dst[r, a] = src[i, a]


@njit(cache=True, nogil=True)
def _zero_rows(dst, slots):
    N, w = dst.shape
    for i in range(slots.shape[0]):
        r = slots[i]
        if r < 0 or r >= N:
            raise IndexError("zero_rows_cpu: row index out of range")
        for a in range(w):
            dst[r, a] = 0


def copy_rows_cpu(dst: Tensor, slots: Tensor, src: Tensor | None) -> None:
    """``dst.index_copy_(0, slots, src)`` for rows ``slots`` [M] int64 (distinct) and ``src`` [M, ...] of ``dst``'s
    dtype, or ``dst.index_fill_(0, slots, 0)`` for ``src`` None, on a contiguous CPU tensor ``dst``: written
    through numpy, so autograd's version counter is bumped here (as an in-place torch op bumps it)."""
    d = dst.detach()
    if not d.is_contiguous():
        raise ValueError("copy_rows_cpu: the destination must be contiguous")
    width = math.prod(d.shape[1:])
    rows = slots.numpy()
    if src is None:
        _zero_rows(d.numpy().reshape(d.shape[0], width), rows)
    else:
        if src.dtype != d.dtype or tuple(src.shape) != (slots.numel(),) + tuple(d.shape[1:]):
            raise ValueError(f"copy_rows_cpu: {tuple(src.shape)} {src.dtype} rows into {tuple(d.shape)} {d.dtype}")
        _copy_rows(d.numpy().reshape(d.shape[0], width), rows, src.detach().contiguous().numpy().reshape(slots.numel(), width))
    torch.autograd.graph.increment_version(dst)


# ------------------------------------------------------------------ eviction's view test
@njit(cache=True, nogil=True)
def _in_view(means, rw, vc, view):
    """``GaussianMapper.in_view`` per Gaussian into ``view`` [N] bool, operation by operation in float32:
    ``means @ R^T`` (summed left to right, as torch's matmul) ``+ t`` (``rw`` [12]: R row-major, t),
    then the pixel of the mean (depth clamped to ``vc[10]``) against the enlarged image and the depths.

    ``vc``: near, max depth, fx, fy, cx, cy, u low, u high, v low, v high, 1e-6.
    """
    for i in range(means.shape[0]):
        mx, my, mz = means[i, 0], means[i, 1], means[i, 2]
        x = ((mx * rw[0] + my * rw[1]) + mz * rw[2]) + rw[9]
        y = ((mx * rw[3] + my * rw[4]) + mz * rw[5]) + rw[10]
        z = ((mx * rw[6] + my * rw[7]) + mz * rw[8]) + rw[11]
        zs = max(z, vc[10])
        u = vc[2] * x / zs + vc[4]
        v = vc[3] * y / zs + vc[5]
        view[i] = (z > vc[0]) and (z < vc[1]) and (u >= vc[6]) and (u <= vc[7]) and (v >= vc[8]) and (v <= vc[9])


def in_view_cpu(means: Tensor, T_cam_odom: Tensor, consts: list[float]) -> Tensor:
    """[N] bool: ``GaussianMapper.in_view`` of the float32 means [N, 3] from ``T_cam_odom`` [4, 4] float32
    (``consts``: ``_in_view``'s ``vc``), in one loop over the map (the same bits as the torch code)."""
    rw = np.concatenate([T_cam_odom[:3, :3].reshape(-1).numpy(), T_cam_odom[:3, 3].numpy()]).astype(np.float32)
    view = np.empty(means.shape[0], dtype=np.bool_)
    _in_view(np.ascontiguousarray(means.detach().numpy()), rw, np.asarray(consts, dtype=np.float32), view)
    return torch.from_numpy(view)
