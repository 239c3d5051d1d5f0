"""Spawning helpers: voxel hashing of LiDAR points and PCA covariances from voxel neighbourhoods."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from .geometry import rotmat_to_quat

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


@dataclass
class VoxelStats:
    """Per occupied voxel of one scan (V voxels).

    Attributes:
        keys: [V] int64 voxel keys, ascending.
        inverse: [N] voxel index of each input point.
        count: [V] points in the voxel.
        centroid: [V, 3] mean of the voxel's points (odom frame, m, float64).
        nb_count: [V] points in the 3x3x3 neighbourhood.
        nb_cov: [V, 3, 3] covariance of the neighbourhood's points (m^2, float64).
    """

    keys: Tensor
    inverse: Tensor
    count: Tensor
    centroid: Tensor
    nb_count: Tensor
    nb_cov: Tensor


def voxel_stats(points: Tensor, resolution: float) -> VoxelStats:
    """Voxelise points [N, 3] (odom, m) and gather first and second moments over each voxel's 3x3x3 neighbourhood."""
    p = points.double()
    origin = p.mean(dim=0) if p.shape[0] else p.new_zeros(3)
    q = p - origin  # centred: keeps the second moments well conditioned
    keys, inverse = torch.unique(voxel_keys(points, resolution), return_inverse=True)
    V = keys.numel()
    count = torch.bincount(inverse, minlength=V).double()
    s1 = torch.zeros(V, 3, dtype=torch.float64, device=p.device).index_add_(0, inverse, q)
    outer = (q[:, :, None] * q[:, None, :]).reshape(-1, 9)
    s2 = torch.zeros(V, 9, dtype=torch.float64, device=p.device).index_add_(0, inverse, outer)
    nb_n = torch.zeros_like(count)
    nb_s1 = torch.zeros_like(s1)
    nb_s2 = torch.zeros_like(s2)
    for off in NEIGHBOUR_OFFSETS:  # 27 shifts of the whole voxel set, not a loop over points
        pos, found = lookup(keys, keys + off)
        f = found.double()
        nb_n += count[pos] * f
        nb_s1 += s1[pos] * f[:, None]
        nb_s2 += s2[pos] * f[:, None]
    mean = nb_s1 / nb_n[:, None]
    cov = nb_s2.reshape(V, 3, 3) / nb_n[:, None, None] - mean[:, :, None] * mean[:, None, :]
    centroid = s1 / count[:, None] + origin
    return VoxelStats(keys, inverse, count.long(), centroid, nb_n.long(), cov)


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
    sym = 0.5 * (cov + cov.transpose(1, 2))
    sym = torch.where(few[:, None, None], torch.eye(3, dtype=sym.dtype, device=sym.device).expand(V, 3, 3), sym)
    evals, evecs = torch.linalg.eigh(sym)
    scales = evals.clamp_min(0.0).sqrt().clamp(min_scale, max_scale)
    scales = torch.where(few[:, None], torch.full_like(scales, isotropic_scale), scales)
    # Right-handed frame: flip the last eigenvector where the determinant is negative.
    det = torch.linalg.det(evecs)
    evecs = torch.cat([evecs[:, :, :2], evecs[:, :, 2:] * torch.sign(det + 0.5)[:, None, None]], dim=2)
    return scales, rotmat_to_quat(evecs)
