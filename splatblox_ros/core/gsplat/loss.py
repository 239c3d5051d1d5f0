"""The optimisation objective: the paper's L1 + (1 - SSIM) on the alpha-normalised cost, plus LiDAR coverage (docs/gsplat.md)."""

from __future__ import annotations

import torch
from torch import Tensor

SSIM_WINDOW = 11  # [px] Gaussian window of SSIM (Wang et al. 2004, as in 3DGS)
SSIM_SIGMA = 1.5  # [px]
SSIM_C1 = 0.01**2  # data range 1 (costs in [0, 1])
SSIM_C2 = 0.03**2
MIN_COVER = 0.05  # accumulated alpha below this: the pixel counts as uncovered in the cost comparison


_BLUR_CACHE: dict[tuple[int, torch.dtype, str], Tensor] = {}  # (n, dtype, device) -> _blur_matrix (a few window sizes)
_BLUR_CACHE_SIZE = 64


def _blur_matrix(n: int, dtype: torch.dtype, device: torch.device) -> Tensor:
    """[n, n] banded matrix of the normalised Gaussian window with zero padding ('same' size).

    Made once per size, dtype and device and kept (read-only: nothing writes into it), since the
    optimisation renders the same few window sizes over and over.
    """
    key = (int(n), dtype, str(device))
    G = _BLUR_CACHE.get(key)
    if G is None:
        if len(_BLUR_CACHE) >= _BLUR_CACHE_SIZE:
            _BLUR_CACHE.clear()
        G = _BLUR_CACHE[key] = _make_blur_matrix(int(n), dtype, device)
    return G


def _make_blur_matrix(n: int, dtype: torch.dtype, device: torch.device) -> Tensor:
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
    """L1 + (1 - SSIM) between the map's cost where it covers a pixel and the target, over valid pixels.

    Args:
        rendered: [H, W] rendered cost image (``sum_i c_i alpha_i T_i``).
        target: [H, W] segmentation cost image (values at invalid pixels are ignored).
        valid: [H, W] bool, pixels with a known cost.
        alpha: [H, W] accumulated alpha of the rendering, or None (then ``rendered`` is compared as
            it is). When given, ``rendered / alpha`` (the weighted mean cost of the Gaussians that
            cover the pixel) is compared at the valid pixels of alpha >= ``MIN_COVER``; the other
            valid pixels show the target (no error, no gradient). The normalised cost does not
            change when every opacity is scaled alike, so fading the map cannot lower this loss;
            coverage is supervised separately (``coverage_loss``).

    Returns ``(loss, l1, ssim)`` scalars. Invalid target pixels are filled with the (detached)
    comparison image, so they carry no error into the SSIM windows of their valid neighbours; both
    terms average over valid pixels only (their count does not depend on the map).
    """
    if alpha is not None:
        covered = valid & (alpha.detach() >= MIN_COVER)
        rendered = torch.where(covered, rendered / alpha.clamp_min(MIN_COVER), target)
    n = valid.sum().clamp_min(1)
    filled = torch.where(valid, target, rendered.detach())
    l1 = ((rendered - filled).abs() * valid).sum() / n
    ssim = (ssim_map(rendered, filled) * valid).sum() / n
    return l1 + (1.0 - ssim), l1, ssim


def coverage_loss(alpha: Tensor, support: Tensor, target: float) -> Tensor:
    """Mean shortfall ``max(0, target - alpha)`` over the pixels ``support`` [H, W] bool (0 when none).

    ``support`` are the pixels the keyframe's LiDAR scan hit (on a surface with a known cost): the
    map must cover them. Only a shortfall costs, so the term never asks for more than ``target``.
    """
    n = support.sum()
    if int(n) == 0:
        return alpha.sum() * 0.0
    return ((target - alpha).clamp_min(0.0) * support).sum() / n
