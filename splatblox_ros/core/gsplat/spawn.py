"""Spawning helpers: voxel hashing of LiDAR points and PCA covariances from voxel neighbourhoods."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from .geometry import rotmat_to_quat
from .spawn_cpu import neighbour_blocks_cpu, neighbour_moments_cpu, pca_shapes_cpu, use_numba, voxel_stats_cpu

# Voxel keys pack three signed 21-bit voxel indices into one int64 (+-2^20 voxels per axis: about
# +-105 km at 0.1 m). Packing is linear, so a neighbour's key is the key plus a constant.
_BITS = 21
_OFFSET = 1 << (_BITS - 1)
_STRIDE_Y = 1 << _BITS
_STRIDE_X = 1 << (2 * _BITS)
NEIGHBOUR_OFFSETS = [dx * _STRIDE_X + dy * _STRIDE_Y + dz for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)]


def voxel_keys(points: Tensor, resolution: float) -> Tensor:
    """int64 keys [N] of the voxels of ``resolution`` (m) holding points [N, 3] (odom frame, m)."""
    ijk = torch.floor(points / resolution).long() + _OFFSET
    ijk = ijk.clamp(0, (1 << _BITS) - 1)
    return ijk[:, 0] * _STRIDE_X + ijk[:, 1] * _STRIDE_Y + ijk[:, 2]


def lookup(sorted_keys: Tensor, keys: Tensor) -> tuple[Tensor, Tensor]:
    """Positions of ``keys`` [M] in ``sorted_keys`` [K] (ascending): ``(index [M] int64, found [M] bool)``."""
    if sorted_keys.numel() == 0:
        return torch.zeros_like(keys), torch.zeros_like(keys, dtype=torch.bool)
    pos = torch.searchsorted(sorted_keys, keys).clamp_max(sorted_keys.numel() - 1)
    return pos, sorted_keys[pos] == keys


# Index pairs of the 6 unique entries of a symmetric 3x3 matrix: xx, xy, xz, yy, yz, zz.
_SYM_I = (0, 0, 0, 1, 1, 2)
_SYM_J = (0, 1, 2, 1, 2, 2)
_SYM_FULL = (0, 1, 2, 1, 3, 4, 2, 4, 5)  # [3, 3] row-major entry -> unique entry


@dataclass
class VoxelStats:
    """Per occupied voxel of one scan (V voxels).

    Moments are about each voxel's own centre, so float32 keeps them exact enough whatever the
    distance from the odom origin.

    Attributes:
        keys: [V] int64 voxel keys, ascending.
        inverse: [N] voxel index of each input point.
        count: [V] points in the voxel.
        centroid: [V, 3] mean of the voxel's points (odom frame, m, float64).
        s1: [V, 3] sum of (p - voxel centre) (m).
        s2: [V, 6] sum of the unique entries of (p - c)(p - c)^T (m^2).
        resolution: voxel size (m).
    """

    keys: Tensor
    inverse: Tensor
    count: Tensor
    centroid: Tensor
    s1: Tensor
    s2: Tensor
    resolution: float

    def _neighbour_rows(self, voxels: Tensor) -> Tensor:
        """[K, 27] int64: the index of each of the 27 neighbours of voxels [K] (``NEIGHBOUR_OFFSETS``
        order) in ``keys``, or V where that neighbour holds no point.

        One binary search per (dx, dy) column, for its dz = -1 key: the dz = 0 and +1 keys follow it
        in the sorted unique keys, at the next position when present (the same positions as a search
        for each of the 27 keys, for a third of the searches).
        """
        keys = self.keys
        V = keys.numel()
        cols = torch.tensor(NEIGHBOUR_OFFSETS[::3], dtype=torch.int64, device=keys.device)  # [9] (dx, dy) offsets, dz = -1
        q = keys.index_select(0, voxels)[:, None] + cols[None, :]  # [K, 9]
        p = torch.searchsorted(keys, q)  # [K, 9] unclamped: V where every key is smaller
        out = torch.empty(q.shape[0], 9, 3, dtype=torch.int64, device=keys.device)
        pc = torch.empty_like(p)
        for dz in range(3):  # dz = -1, 0, +1 (in place: fewer [K, 9] temporaries, the same integers)
            torch.clamp_max(p, V - 1, out=pc)
            found = keys.index_select(0, pc.view(-1)).view_as(pc) == q
            out[:, :, dz] = pc.masked_fill_(~found, V)
            p += found  # the next key's position: one further when this one is present
            q += 1
        return out.reshape(-1, 27)

    def neighbourhood(self, voxels: Tensor) -> tuple[Tensor, Tensor]:
        """Point count [K] and covariance [K, 3, 3] (m^2, float64) over the 3x3x3 neighbourhood of voxels [K] (indices)."""
        dev = self.keys.device
        K = voxels.numel()
        delta = torch.tensor(
            [[dx, dy, dz] for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)], dtype=torch.float64, device=dev
        ) * self.resolution  # [27, 3]
        dd = (delta[:, :, None] * delta[:, None, :]).reshape(27, 9)
        if use_numba(self.keys):
            # One loop for the searches, the gathers, the sums over the 27 and s1_27^T @ delta (in torch's
            # orders); the counts' products with the offsets stay torch's (MKL's order); the element-wise rest.
            n27, n, s1_sum, s2_sum, A = neighbour_blocks_cpu(self.keys, voxels, NEIGHBOUR_OFFSETS[::3], self.count, self.s1,
                                                             self.s2, delta)
            return neighbour_moments_cpu(n, s1_sum, n27 @ delta, s2_sum, A, n27 @ dd, _SYM_FULL)
        else:
            pos = self._neighbour_rows(voxels).reshape(-1)  # [K * 27], missing -> V (the zero row)
            # The neighbours' moments as float64 [K, 27, ...] blocks, each gathered from its own table
            # (contiguous, as converting strided slices of one [K, 27, 10] gather gave them).
            zero = self.s1.new_zeros(1, 1)
            n27, s1_27, s2_27 = (
                torch.cat([t.reshape(t.shape[0], -1).to(self.s1.dtype), zero.expand(1, w)]).double().index_select(0, pos)
                .reshape(K, 27, w)
                for t, w in ((self.count, 1), (self.s1, 3), (self.s2, 6))
            )
            n27 = n27.reshape(K, 27)
        n = n27.sum(1)
        s1 = s1_27.sum(1) + n27 @ delta
        A = s1_27.transpose(1, 2) @ delta  # [K, 3, 3]: sum of s1 delta^T
        s2 = s2_27.sum(1).index_select(1, torch.tensor(_SYM_FULL, device=dev)).reshape(K, 3, 3)
        s2 = s2 + A + A.transpose(1, 2) + (n27 @ dd).reshape(K, 3, 3)
        nn = n.clamp_min(1)
        mean = s1 / nn[:, None]
        cov = s2 / nn[:, None, None] - mean[:, :, None] * mean[:, None, :]
        return n.long(), cov


def voxel_stats(points: Tensor, resolution: float) -> VoxelStats:
    """Voxelise points [N, 3] (odom, m): keys, counts, centroids and moments per voxel."""
    if use_numba(points) and points.dtype == torch.float64:  # one pass over the points (spawn_cpu), the same values
        keys, inverse, count, centroid, s1, s2 = voxel_stats_cpu(points, resolution, _OFFSET, _BITS, _STRIDE_X, _STRIDE_Y)
        return VoxelStats(keys, inverse, count, centroid, s1, s2, float(resolution))
    keys_all = voxel_keys(points, resolution)
    keys, inverse = torch.unique(keys_all, return_inverse=True)
    V = keys.numel()
    count = torch.bincount(inverse, minlength=V)
    centre = (torch.floor(points.double() / resolution) + 0.5) * resolution
    q64 = points.double() - centre  # in [-res/2, res/2): exact in float32
    q = q64.float()
    s1 = torch.zeros(V, 3, dtype=torch.float32, device=points.device).index_add_(0, inverse, q)
    outer = q.index_select(1, torch.tensor(_SYM_I, device=q.device)) * q.index_select(1, torch.tensor(_SYM_J, device=q.device))
    s2 = torch.zeros(V, 6, dtype=torch.float32, device=points.device).index_add_(0, inverse, outer)
    vox_centre = torch.zeros(V, 3, dtype=torch.float64, device=points.device)
    vox_centre[inverse] = centre
    centroid = vox_centre + s1.double() / count[:, None].double()
    return VoxelStats(keys, inverse, count, centroid, s1, s2, float(resolution))


def pca_gaussians(
    cov: Tensor,  # [V, 3, 3] neighbourhood covariance (m^2)
    nb_count: Tensor,  # [V] neighbourhood point count
    min_scale: float,
    max_scale: float,
    min_points: int,
    isotropic_scale: float,
) -> tuple[Tensor, Tensor]:
    """Scales [V, 3] (standard deviations, m) and quaternions [V, 4] xyzw from neighbourhood PCA.

    Flat neighbourhoods give flat Gaussians (the normal axis clamps to ``min_scale``), thin
    structures elongated ones; every axis is clamped to [min_scale, max_scale]. Neighbourhoods with
    fewer than ``min_points`` points get isotropic Gaussians of ``isotropic_scale``.
    """
    V = cov.shape[0]
    few = nb_count < min_points
    # Neighbourhoods with too few points take the identity, whose decomposition LAPACK gives exactly
    # (eigenvalues 1, eigenvectors I, to the bit: test_speed_equivalence): only the others go to eigh.
    many = torch.nonzero(~few).squeeze(1)
    if use_numba(cov) and cov.dtype == torch.float64:  # the shapes and rotations below in one loop (spawn_cpu)
        c = cov.index_select(0, many)
        e, v = torch.linalg.eigh(0.5 * (c + c.transpose(1, 2)))
        return pca_shapes_cpu(few, e, v, min_scale, max_scale, isotropic_scale)
    evals = torch.ones(V, 3, dtype=cov.dtype, device=cov.device)
    evecs = torch.eye(3, dtype=cov.dtype, device=cov.device).repeat(V, 1, 1)
    if many.numel():
        c = cov.index_select(0, many)
        e, v = torch.linalg.eigh(0.5 * (c + c.transpose(1, 2)))
        evals.index_copy_(0, many, e)
        evecs.index_copy_(0, many, v)
    scales = evals.clamp_min(0.0).sqrt().clamp(min_scale, max_scale)
    scales = torch.where(few[:, None], torch.full_like(scales, isotropic_scale), scales)
    # Right-handed frame: flip the last eigenvector where the determinant is negative.
    # det(evecs) is +-1 (orthonormal columns): the cofactor expansion decides its sign as LU did.
    e = evecs.reshape(V, 9).T
    det = e[0] * (e[4] * e[8] - e[5] * e[7]) - e[1] * (e[3] * e[8] - e[5] * e[6]) + e[2] * (e[3] * e[7] - e[4] * e[6])
    evecs = torch.cat([evecs[:, :, :2], evecs[:, :, 2:] * torch.sign(det + 0.5)[:, None, None]], dim=2)
    return scales, rotmat_to_quat(evecs)
