"""Small torch helpers on batches of rotations (quaternions are xyzw, as in core.transforms)."""

from __future__ import annotations

import torch
from torch import Tensor


def rotmat_entries(quats: Tensor) -> list[Tensor]:
    """The 9 entries of the rotation matrices of quaternions [..., 4] xyzw (normalised here, any norm
    > 0), row-major, each a contiguous [...] tensor.

    The components are made contiguous before the products: the same values as on strided views
    (multiplications and additions), without the strided element loops.
    """
    q = quats / quats.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    x, y, z, w = q.movedim(-1, 0).contiguous()
    return [
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ]


def quat_to_rotmat(quats: Tensor) -> Tensor:
    """Rotation matrices [N, 3, 3] from quaternions [N, 4] xyzw (normalised here, any norm > 0)."""
    return torch.stack(rotmat_entries(quats), dim=-1).reshape(quats.shape[:-1] + (3, 3))


def rotmat_to_quat(R: Tensor) -> Tensor:
    """Unit quaternions [N, 4] xyzw (w >= 0) from rotation matrices [N, 3, 3] (Shepperd's method, batched)."""
    r00, r01, r02 = R[:, 0, 0], R[:, 0, 1], R[:, 0, 2]
    r10, r11, r12 = R[:, 1, 0], R[:, 1, 1], R[:, 1, 2]
    r20, r21, r22 = R[:, 2, 0], R[:, 2, 1], R[:, 2, 2]
    t = torch.stack([1 + r00 + r11 + r22, 1 + r00 - r11 - r22, 1 - r00 + r11 - r22, 1 - r00 - r11 + r22], dim=1)
    cands = torch.stack(
        [
            torch.stack([r21 - r12, r02 - r20, r10 - r01, t[:, 0]], dim=1),
            torch.stack([t[:, 1], r01 + r10, r02 + r20, r21 - r12], dim=1),
            torch.stack([r01 + r10, t[:, 2], r12 + r21, r02 - r20], dim=1),
            torch.stack([r02 + r20, r12 + r21, t[:, 3], r10 - r01], dim=1),
        ],
        dim=1,
    )  # [N, 4 cases, 4]
    best = t.argmax(dim=1)
    ar = torch.arange(R.shape[0], device=R.device)
    q = cands[ar, best] / (2 * t[ar, best].clamp_min(1e-12).sqrt())[:, None]
    q = q / q.norm(dim=1, keepdim=True)
    return torch.where(q[:, 3:4] < 0, -q, q)


def covariances(quats: Tensor, scales: Tensor) -> Tensor:
    """3D covariances [N, 3, 3] = R S S^T R^T from quaternions [N, 4] xyzw and standard deviations [N, 3] (m)."""
    M = quat_to_rotmat(quats) * scales[:, None, :]
    return M @ M.transpose(1, 2)
