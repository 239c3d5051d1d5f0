"""The paper's objective L = L1(I, I_gt) + (1 - SSIM(I, I_gt)) over pixels with a valid cost."""

from __future__ import annotations

import torch
from torch import Tensor

SSIM_WINDOW = 11  # [px] Gaussian window of SSIM (Wang et al. 2004, as in 3DGS)
SSIM_SIGMA = 1.5  # [px]
SSIM_C1 = 0.01**2  # data range 1 (costs in [0, 1])
SSIM_C2 = 0.03**2


def _blur_matrix(n: int, dtype: torch.dtype, device: torch.device) -> Tensor:
    """[n, n] banded matrix of the normalised Gaussian window with zero padding ('same' size)."""
    x = torch.arange(SSIM_WINDOW, dtype=dtype, device=device) - (SSIM_WINDOW - 1) / 2
    k = torch.exp(-0.5 * (x / SSIM_SIGMA) ** 2)
    k = k / k.sum()
    i = torch.arange(n, device=device)
    d = i[None, :] - i[:, None] + SSIM_WINDOW // 2  # tap index of column j for output row i
    inside = (d >= 0) & (d < SSIM_WINDOW)
    return torch.where(inside, k[d.clamp(0, SSIM_WINDOW - 1)], torch.zeros((), dtype=dtype, device=device))


def ssim_map(img: Tensor, ref: Tensor) -> Tensor:
    """Per-pixel SSIM [H, W] between images [H, W] (values in [0, 1]).

    Local statistics use the 11 x 11 Gaussian window (sigma 1.5 px) with zero padding, applied
    as two banded matrix products (fast on CPU and GPU, and so is their backward).
    """
    H, W = img.shape
    Gv = _blur_matrix(H, img.dtype, img.device)
    Gh = _blur_matrix(W, img.dtype, img.device)
    x = torch.stack([img, ref, img * img, ref * ref, img * ref])  # [5, H, W]
    mu_x, mu_y, xx, yy, xy = Gv @ x @ Gh.T
    var_x = xx - mu_x * mu_x
    var_y = yy - mu_y * mu_y
    cov = xy - mu_x * mu_y
    num = (2 * mu_x * mu_y + SSIM_C1) * (2 * cov + SSIM_C2)
    den = (mu_x * mu_x + mu_y * mu_y + SSIM_C1) * (var_x + var_y + SSIM_C2)
    return num / den


def cost_loss(rendered: Tensor, target: Tensor, valid: Tensor, alpha: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
    """L1 + (1 - SSIM) over valid pixels.

    Args:
        rendered: [H, W] rendered cost image (``sum_i c_i alpha_i T_i``).
        target: [H, W] segmentation cost image (values at invalid pixels are ignored).
        valid: [H, W] bool, pixels with a known cost.
        alpha: [H, W] accumulated alpha of the rendering, or None. When given, the share of each
            pixel the map leaves uncovered (``1 - alpha``) shows the target itself: a partly covered
            pixel is judged by the cost of what covers it. Without it, a pixel of cost 0.7 that
            sparse Gaussians cover to alpha 0.6 asks them for cost 1.17, and the optimisation turns
            thin vegetation lethal (measured on the bundled S3 bag: 70 % of the grass cells within
            0.1 m of a lethal cell after 60 updates, against 4 % unoptimised).

    Returns ``(loss, l1, ssim)`` scalars. Invalid target pixels are filled with the (detached)
    rendering, so they carry no error into the SSIM windows of their valid neighbours; both
    terms average over valid pixels only.
    """
    if alpha is not None:
        rendered = rendered + (1.0 - alpha) * torch.where(valid, target, torch.zeros_like(target))
    n = valid.sum().clamp_min(1)
    filled = torch.where(valid, target, rendered.detach())
    l1 = ((rendered - filled).abs() * valid).sum() / n
    ssim = (ssim_map(rendered, filled) * valid).sum() / n
    return l1 + (1.0 - ssim), l1, ssim
