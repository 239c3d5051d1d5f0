"""Differentiable cost rasterizer: 3D Gaussians -> cost, accumulated alpha and depth images.

Vectorised torch, the same code on CPU and CUDA, gradients through torch autograd; on CPU the
compositing can run in numba kernels instead (``RasterSettings.rasterizer``, ``rasterize_cpu.py``).

Camera: an undistorted pinhole ``(fx, fy, cx, cy)`` at the render resolution (pixel centres at
integer coordinates, the top-left pixel's centre at (0, 0), as in ``core.camera``); skew is
ignored. Gaussians are given in a world frame (here ``odom``) with ``T_cam_world`` the 4x4
transform from that frame to the camera optical frame (x right, y down, z forward).

Per Gaussian i (as in 3DGS): the 2D covariance is ``Sigma'_i = J_i W Sigma_i W^T J_i^T +
dilation * I`` with ``W`` the rotation of ``T_cam_world`` and ``J_i`` the affine (first-order)
projection at the mean; its footprint is the ``sigma_cutoff`` ellipse; at pixel x,
``alpha_i(x) = min(max_alpha, o_i * g_i(x))`` and pairs with ``alpha < min_alpha`` are skipped.
Compositing is front to back in depth order,

    C(x) = sum_i c_i alpha_i T_i,   T_i = prod_{j<i} (1 - alpha_j),

and stops at a pixel before the Gaussian that would take the transmittance below
``min_transmittance`` (early termination). Also rendered: accumulated alpha ``sum_i alpha_i T_i``
and accumulated depth ``sum_i z_i alpha_i T_i`` (divide by alpha for the mean depth).

Implementation (``rasterize``): cull to the frustum, project, enumerate every (Gaussian, pixel)
pair inside each footprint's bounding box with Gaussians in depth order, drop pairs outside the
ellipse or below ``min_alpha``, stable-sort the pairs by pixel (so each pixel's list stays in
depth order), get transmittance from a per-pixel exclusive cumulative sum of ``log(1 - alpha)``,
apply early termination, then recompute alpha with gradients on the surviving pairs only and
scatter-add the weights into the images. With the numba compositing (CPU tensors, ``rasterizer``
"numba", or "auto" where numba imports) the same depth-sorted footprints go instead to the forward
and backward kernels of ``rasterize_cpu`` (per pixel front to back, and back to front for the
gradients), and the culling and projection run in its loops too (the torch formulas' values, a
hand-written backward), as does ``footprint_density``; torch autograd joins them. ``rasterize_reference`` is the slow dense twin (every
Gaussian against every pixel, explicit matrices, ``torch.cumprod``) that the tests compare against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from .geometry import covariances, quat_to_rotmat, rotmat_entries

# The affine projection is evaluated with x/z, y/z clamped to this multiple of the image's
# half-angle tangents (as in 3DGS): Gaussians far outside the view would otherwise get huge,
# meaningless 2D footprints.
JACOBIAN_CLAMP = 1.3
RASTERIZERS = ("auto", "torch", "numba")


@dataclass(frozen=True)
class RasterSettings:
    """Image size and compositing constants (see ``GSplatConfig`` for their meaning and units)."""

    width: int
    height: int
    near_plane: float = 0.1
    far_plane: float = 60.0
    sigma_cutoff: float = 3.0
    screen_dilation: float = 0.3
    min_alpha: float = 1.0 / 255.0
    max_alpha: float = 0.99
    min_transmittance: float = 1e-4
    rasterizer: str = "auto"  # compositing of CPU tensors (see ``GSplatConfig.rasterizer``): auto | torch | numba

    def __post_init__(self) -> None:
        if self.rasterizer not in RASTERIZERS:
            raise ValueError(f"rasterizer must be one of {RASTERIZERS}, got {self.rasterizer!r}")

    @classmethod
    def from_config(cls, cfg) -> RasterSettings:
        """The settings of a ``GSplatConfig`` (render resolution, compositing constants and the rasterizer)."""
        return cls(
            cfg.render_width, cfg.render_height, cfg.near_plane, cfg.far_plane, cfg.sigma_cutoff,
            cfg.screen_dilation, cfg.min_alpha, cfg.max_alpha, cfg.min_transmittance, cfg.rasterizer,
        )


@dataclass
class RenderOutput:
    """Rendered images and bookkeeping.

    Attributes:
        cost: [H, W] composited cost, sum_i c_i alpha_i T_i.
        alpha: [H, W] accumulated alpha (opacity), in [0, 1].
        depth: [H, W] accumulated depth sum_i z_i alpha_i T_i [m] (camera z); ``depth / alpha`` is the mean.
        visible: [N] bool, Gaussians that contributed to at least one pixel.
        n_pairs: number of (Gaussian, pixel) pairs composited.
        n_candidates: (Gaussian, pixel) pairs enumerated inside the footprints before the ``min_alpha``
            skip and early termination (what the rasterizer's time scales with).
    """

    cost: Tensor
    alpha: Tensor
    depth: Tensor
    visible: Tensor
    n_pairs: int
    n_candidates: int = 0
    cost_alpha: Tensor | None = None  # [H, W] the accumulated alpha of the weights ``cost`` used (same values as
    # ``alpha``); with ``opacity_in_cost=False`` neither it nor ``cost`` carries a gradient to the opacities


def _as_tensor(T, like: Tensor) -> Tensor:
    return torch.as_tensor(np.asarray(T) if not isinstance(T, Tensor) else T, dtype=like.dtype, device=like.device)


def _tangent_limits(intrinsics, width: int, height: int) -> tuple[float, float, float, float]:
    """x/z and y/z of the outer image edges (left, right, top, bottom)."""
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    return -(cx + 0.5) / fx, (width - 0.5 - cx) / fx, -(cy + 0.5) / fy, (height - 0.5 - cy) / fy


_NUMBA_MODULE = []  # [rasterize_cpu module or None] once imported


def _numba_kernels(settings: RasterSettings, like: Tensor):
    """The numba compositing module (``rasterize_cpu``) when it composites ``like``'s tensors, else None.

    CPU float32/float64 tensors go to numba under ``rasterizer`` "auto" (when numba imports) and
    "numba" (numba required); CUDA tensors and ``rasterizer`` "torch" use the torch compositing.
    """
    if settings.rasterizer == "torch" or like.device.type != "cpu" or like.dtype not in (torch.float32, torch.float64):
        return None
    if not _NUMBA_MODULE:
        try:
            from . import rasterize_cpu  # noqa: PLC0415 - numba (~0.5 s to import) only for a CPU render
        except ImportError:
            if settings.rasterizer == "numba":
                raise
            rasterize_cpu = None
        _NUMBA_MODULE.append(rasterize_cpu)
    if _NUMBA_MODULE[0] is None and settings.rasterizer == "numba":
        raise ImportError("rasterizer 'numba' asks for numba, which did not import")
    return _NUMBA_MODULE[0]


def _segment_exclusive_cumsum(values: Tensor, pix: Tensor, n_pix: int) -> Tensor:
    """Exclusive cumulative sum of ``values`` [P] within runs of equal ``pix`` [P] (sorted, int64)."""
    cs = torch.cumsum(values, dim=0)
    counts = torch.bincount(pix, minlength=n_pix)
    starts = torch.cumsum(counts, dim=0) - counts
    before = torch.cat([cs.new_zeros(1), cs])[starts]  # cumulative sum before each pixel's run
    return cs - values - before[pix]


@dataclass
class _Projected:
    """Gaussians projected into a (window of the) render image: the culled ones ``idx`` and their 2D footprints.

    Pixel coordinates are the window's (its top-left pixel's centre at (0, 0)); ``width`` x ``height``
    is the window's size. Means, covariances and conics carry gradients when the inputs do.
    """

    width: int
    height: int
    idx: Tensor  # [n] indices of the Gaussians that survive frustum culling
    z: Tensor  # [n] camera depth [m]
    mu_u: Tensor  # [n] projected mean [px]
    mu_v: Tensor
    cov_a: Tensor  # [n] 2D covariance (a b; b c) [px^2]
    cov_b: Tensor
    cov_c: Tensor
    det: Tensor
    op: Tensor  # [n] opacities
    r2: Tensor  # [n] squared Mahalanobis radius of the footprint (no gradient)
    box: tuple[Tensor, Tensor, Tensor, Tensor]  # (u0, u1, v0, v1) [n] footprint bounding box [px] (no gradient)
    ok: Tensor  # [n] bool: footprint non-empty and overlapping the window


def _project(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, T_cam_world, intrinsics,
             settings: RasterSettings, window: tuple[int, int, int, int] | None, entrywise: bool = False,
             kernels=None) -> _Projected:
    """Cull, project and bound the footprints of the Gaussians (see ``rasterize``).

    ``entrywise``: the entry-by-entry formulas on [n] vectors also when gradients are needed (the
    same values; the gradients add up in another order than the batched 3x3 products' do).
    ``kernels`` (``rasterize_cpu``, CPU tensors): the culling and the entry-by-entry projection run in
    its numba loops (``rasterize_cpu.project``: the same values, so the same Gaussians and footprints),
    with a numba backward; no pass of the whole map in torch, with or without gradients.
    """
    W_full, H_full = settings.width, settings.height
    wu0, wv0, W, H = (0, 0, W_full, H_full) if window is None else (int(v) for v in window)
    if not (0 <= wu0 and 0 <= wv0 and W >= 1 and H >= 1 and wu0 + W <= W_full and wv0 + H <= H_full):
        raise ValueError(f"window {window} must lie inside the {W_full}x{H_full} image")
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    T = _as_tensor(T_cam_world, means)
    R, t = T[:3, :3], T[:3, 3]
    cutoff = settings.sigma_cutoff
    # The Jacobian clamp follows the whole image (so a window renders exactly its crop of it);
    # culling and pixel coordinates follow the window (principal point shifted by its origin).
    clo_x, chi_x, clo_y, chi_y = _tangent_limits(intrinsics, W_full, H_full)
    cx, cy = cx - wu0, cy - wv0
    lo_x, hi_x, lo_y, hi_y = _tangent_limits((fx, fy, cx, cy), W, H)

    grad = not entrywise and kernels is None and torch.is_grad_enabled() and any(
        v.requires_grad for v in (means, quats, scales))
    if kernels is not None:
        idx, z, mu_u, mu_v, cov_a, cov_b, cov_c = kernels.project(
            means, quats, scales, T, _cull_constants(settings, fx, fy, lo_x, hi_x, lo_y, hi_y),
            _projection_constants(settings, fx, fy, cx, cy, clo_x, chi_x, clo_y, chi_y))
    else:
        if grad:
            p_all = means @ R.T + t  # [N, 3] camera frame
            x, y, z = p_all.detach().unbind(1)
        else:
            # The same sums, the translation added column by column into contiguous columns.
            x, y, z = (means @ R.T).unbind(1)
            x, y, z = x + t[0], y + t[1], z + t[2]
        with torch.no_grad():
            # Conservative frustum culling of each Gaussian's cutoff sphere (doubled for the affine
            # approximation's error, plus the dilation's footprint at that depth). (amax: max(dim=1)'s values
            # without its indices, faster.) ``_cull_constants`` lists these constants for the numba loop.
            r = 2.0 * cutoff * scales.amax(dim=1) + (cutoff * settings.screen_dilation**0.5 + 1.0) * z.abs() / min(fx, fy)
            cand = (z > settings.near_plane) & (z < settings.far_plane)
            cand &= (x - hi_x * z) <= r * (1 + hi_x**2) ** 0.5
            cand &= (lo_x * z - x) <= r * (1 + lo_x**2) ** 0.5
            cand &= (y - hi_y * z) <= r * (1 + hi_y**2) ** 0.5
            cand &= (lo_y * z - y) <= r * (1 + lo_y**2) ** 0.5
            idx = torch.nonzero(cand).squeeze(1)

    # (index_select: the gathers of indexing, faster; the same gradients, each row gathered once)
    if grad:
        x, y, z = p_all.index_select(0, idx).unbind(1)
        M = R @ (quat_to_rotmat(quats.index_select(0, idx)) * scales.index_select(0, idx)[:, None, :])  # [n, 3, 3]: W R_i S_i
        tx = z * (x / z).clamp(JACOBIAN_CLAMP * clo_x, JACOBIAN_CLAMP * chi_x)
        ty = z * (y / z).clamp(JACOBIAN_CLAMP * clo_y, JACOBIAN_CLAMP * chi_y)
        A0 = (fx / z)[:, None] * M[:, 0, :] - (fx * tx / (z * z))[:, None] * M[:, 2, :]  # row 0 of J W R S
        A1 = (fy / z)[:, None] * M[:, 1, :] - (fy * ty / (z * z))[:, None] * M[:, 2, :]
        cov_a = (A0 * A0).sum(1) + settings.screen_dilation
        cov_b = (A0 * A1).sum(1)
        cov_c = (A1 * A1).sum(1) + settings.screen_dilation
    elif kernels is None:
        # Without gradients (footprint passes, plain renders): the same values entry by entry on
        # contiguous [n] vectors (the 3x3 products summed left to right, as the batched products
        # above do), without their 3-long inner loops. The graph above is kept for gradients:
        # this one would accumulate them in another order.
        x, y, z = (v.index_select(0, idx) for v in (x, y, z))
        Ri = rotmat_entries(quats.index_select(0, idx))  # 9 x [n], row-major
        sc = scales.index_select(0, idx).T.contiguous()  # [3, n]
        S = [Ri[j] * sc[j % 3] for j in range(9)]  # R_i S_i, row-major
        Rw = R.tolist()
        M = [(Rw[r][0] * S[c] + Rw[r][1] * S[3 + c]) + Rw[r][2] * S[6 + c] for r in range(3) for c in range(3)]
        tx = z * (x / z).clamp(JACOBIAN_CLAMP * clo_x, JACOBIAN_CLAMP * chi_x)
        ty = z * (y / z).clamp(JACOBIAN_CLAMP * clo_y, JACOBIAN_CLAMP * chi_y)
        jx, jxz = fx / z, fx * tx / (z * z)
        jy, jyz = fy / z, fy * ty / (z * z)
        A0 = [jx * M[c] - jxz * M[6 + c] for c in range(3)]  # row 0 of J W R S
        A1 = [jy * M[3 + c] - jyz * M[6 + c] for c in range(3)]
        cov_a = ((A0[0] * A0[0] + A0[1] * A0[1]) + A0[2] * A0[2]) + settings.screen_dilation
        cov_b = (A0[0] * A1[0] + A0[1] * A1[1]) + A0[2] * A1[2]
        cov_c = ((A1[0] * A1[0] + A1[1] * A1[1]) + A1[2] * A1[2]) + settings.screen_dilation
    if kernels is None:
        mu_u = fx * x / z + cx
        mu_v = fy * y / z + cy
    det = cov_a * cov_c - cov_b * cov_b

    op = opacities.index_select(0, idx)
    with torch.no_grad():
        # Footprint: the cutoff ellipse, shrunk where the opacity makes alpha fall below min_alpha sooner.
        r2 = torch.full_like(op, cutoff * cutoff)
        if settings.min_alpha > 0:
            r2 = torch.minimum(r2, 2.0 * torch.log(op.clamp_min(1e-30) / settings.min_alpha).clamp_min(0.0))
        ex = (r2 * cov_a).sqrt()
        ey = (r2 * cov_c).sqrt()
        u0, u1 = torch.ceil(mu_u - ex), torch.floor(mu_u + ex)
        v0, v1 = torch.ceil(mu_v - ey), torch.floor(mu_v + ey)
        ok = (det > 0) & (u1 >= 0) & (u0 <= W - 1) & (u0 <= u1) & (v1 >= 0) & (v0 <= H - 1) & (v0 <= v1)
    return _Projected(W, H, idx, z, mu_u, mu_v, cov_a, cov_b, cov_c, det, op, r2, (u0, u1, v0, v1), ok)


def _cull_constants(settings: RasterSettings, fx: float, fy: float, lo_x: float, hi_x: float, lo_y: float,
                    hi_y: float) -> list[float]:
    """The constants of ``_project``'s culling, as the numba loop takes them (``rasterize_cpu._in_frustum``):
    near, far, hi_x, lo_x, hi_y, lo_y, the four ``(1 + tan^2) ** 0.5``, the radius's two factors, min(fx, fy)."""
    c = settings.sigma_cutoff
    return [settings.near_plane, settings.far_plane, hi_x, lo_x, hi_y, lo_y, (1 + hi_x**2) ** 0.5, (1 + lo_x**2) ** 0.5,
            (1 + hi_y**2) ** 0.5, (1 + lo_y**2) ** 0.5, 2.0 * c, c * settings.screen_dilation**0.5 + 1.0, min(fx, fy)]


def _projection_constants(settings: RasterSettings, fx: float, fy: float, cx: float, cy: float, clo_x: float,
                          chi_x: float, clo_y: float, chi_y: float) -> list[float]:
    """The constants of ``_project``'s entry-by-entry formulas, as ``rasterize_cpu._project_one`` takes them:
    fx, fy, cx, cy (of the window), the Jacobian clamp's tangents, dilation, cutoff^2, min_alpha, 1e-30, 1e-12, 2, 1."""
    return [fx, fy, cx, cy] + [JACOBIAN_CLAMP * v for v in (clo_x, chi_x, clo_y, chi_y)] + [
        settings.screen_dilation, settings.sigma_cutoff**2, settings.min_alpha, 1e-30, 1e-12, 2.0, 1.0]


def footprint_density(
    means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, T_cam_world, intrinsics, settings: RasterSettings,
) -> Tensor:
    """[H, W] float64: how many Gaussian footprint bounding boxes cover each pixel of the full image.

    An upper bound on the (Gaussian, pixel) pairs that ``rasterize`` enumerates at each pixel (the
    footprint ellipse lies inside its box), so a window's sum predicts its rendering work. Costs one
    projection of the Gaussians (no compositing, no gradients).
    """
    kernels = _numba_kernels(settings, means)
    if kernels is not None:  # the same boxes from rasterize_cpu's loop over the map (one pass, no temporaries)
        W, H = settings.width, settings.height
        fx, fy, cx, cy = (float(v) for v in intrinsics)
        lo_x, hi_x, lo_y, hi_y = _tangent_limits(intrinsics, W, H)
        diff = kernels.density(means, quats, scales, opacities, _as_tensor(T_cam_world, means),
                               _cull_constants(settings, fx, fy, lo_x, hi_x, lo_y, hi_y),
                               _projection_constants(settings, fx, fy, cx, cy, lo_x, hi_x, lo_y, hi_y), W, H)
        return diff.reshape(H + 1, W + 1).cumsum(0).cumsum(1)[:H, :W]
    with torch.no_grad():
        pr = _project(means, quats, scales, opacities, T_cam_world, intrinsics, settings, None)
        W, H = pr.width, pr.height
        ok = torch.nonzero(pr.ok).squeeze(1)
        u0, u1, v0, v1 = (b.index_select(0, ok) for b in pr.box)
        u0, v0 = u0.clamp_min(0).long(), v0.clamp_min(0).long()
        u1, v1 = u1.clamp_max(W - 1).long() + 1, v1.clamp_max(H - 1).long() + 1
        # 2D difference array of the boxes, then two cumulative sums.
        diff = torch.zeros((H + 1) * (W + 1), dtype=torch.float64, device=means.device)
        ones = torch.ones(u0.numel(), dtype=torch.float64, device=means.device)
        for vv, uu, sign in ((v0, u0, 1.0), (v0, u1, -1.0), (v1, u0, -1.0), (v1, u1, 1.0)):
            diff.index_add_(0, vv * (W + 1) + uu, ones if sign > 0 else -ones)
        return diff.reshape(H + 1, W + 1).cumsum(0).cumsum(1)[:H, :W]


def rasterize(
    means: Tensor,  # [N, 3] world frame (m)
    quats: Tensor,  # [N, 4] xyzw, any norm > 0
    scales: Tensor,  # [N, 3] standard deviations (m), positive
    opacities: Tensor,  # [N] in (0, 1)
    costs: Tensor,  # [N] in [0, 1]
    T_cam_world,  # [4, 4] tensor or array: world -> camera optical frame
    intrinsics,  # (fx, fy, cx, cy) of the render camera [px]
    settings: RasterSettings,
    window: tuple[int, int, int, int] | None = None,  # (u0, v0, w, h) [px]: render only this sub-image
    opacity_in_cost: bool = True,
) -> RenderOutput:
    """Render cost, alpha and depth images [H, W] of the Gaussians (differentiable w.r.t. all inputs but the camera).

    With ``opacity_in_cost=False`` the cost image (and ``cost_alpha``, the alpha of its weights) is
    composited with the opacities detached: a loss on it moves costs and geometry but no opacity;
    ``alpha`` and ``depth`` keep the opacities' gradients (the values are the same either way).

    With ``window = (u0, v0, w, h)`` only the pixels ``[v0, v0 + h) x [u0, u0 + w)`` of the
    ``settings.width x settings.height`` image are rendered, as [h, w] images equal to that crop of
    the full rendering (same projection and Jacobian clamp; only the Gaussians whose footprint
    reaches the window are composited), at a cost that scales with the window's candidate pairs.
    """
    numba_kernels = _numba_kernels(settings, means)
    # (the numba compositing is tested to a tolerance, not to the bit: it takes the projection's
    # entry-by-entry formulas with gradients, whose backward is about twice as fast)
    if numba_kernels is None:
        pr = _project(means, quats, scales, opacities, T_cam_world, intrinsics, settings, window)
    else:
        pr = _project(means, quats, scales, opacities, T_cam_world, intrinsics, settings, window, entrywise=True,
                      kernels=numba_kernels)
    W, H = pr.width, pr.height
    n_pix = W * H
    dtype, dev = means.dtype, means.device
    N = means.shape[0]
    idx, z, mu_u, mu_v, op, r2 = pr.idx, pr.z, pr.mu_u, pr.mu_v, pr.op, pr.r2
    cov_a, cov_b, cov_c, det = pr.cov_a, pr.cov_b, pr.cov_c, pr.det
    con_a, con_b, con_c = cov_c / det, -cov_b / det, cov_a / det
    u0, u1, v0, v1 = pr.box
    ok = pr.ok
    with torch.no_grad():
        sel = torch.nonzero(ok).squeeze(1)
        # (index_select: the gathers of indexing, faster)
        sel = sel.index_select(0, torch.argsort(z.index_select(0, sel)))  # front to back
    if numba_kernels is not None:
        # The same footprints in the same order, composited by the numba kernels (rasterize_cpu.py).
        # (index_select: one gather per input; its backward adds each footprint's gradient once)
        cost_img, cost_alpha, alpha_img, depth_img, hit_sel, n_pairs, n_cand = numba_kernels.composite(
            *(v.index_select(0, sel) for v in (mu_u, mu_v, con_a, con_b, con_c, op)),
            costs.index_select(0, idx.index_select(0, sel)), z.index_select(0, sel), r2.index_select(0, sel),
            (v0.index_select(0, sel), v1.index_select(0, sel)), W, H, settings, opacity_in_cost,
        )
        visible = torch.zeros(N, dtype=torch.bool, device=dev)
        visible[idx.index_select(0, sel)[hit_sel]] = True
        return RenderOutput(cost_img, alpha_img, depth_img, visible, n_pairs, n_cand,
                            cost_alpha if not opacity_in_cost else alpha_img)
    with torch.no_grad():
        v0s = v0.index_select(0, sel).clamp(0, H - 1)
        bh = (v1.index_select(0, sel).clamp(0, H - 1) - v0s).long() + 1
        # Scanlines: one row per (Gaussian, image row) inside its ellipse, Gaussians in depth order.
        n_rows = int(bh.sum())
        jr = torch.repeat_interleave(torch.arange(sel.numel(), device=dev), bh, output_size=n_rows)
        row_v = v0s.index_select(0, jr) + (torch.arange(n_rows, device=dev) - (torch.cumsum(bh, 0) - bh).index_select(0, jr)).to(dtype)
        gs = sel.index_select(0, jr)
        ca, cb, cc, mu = (v.detach().index_select(0, gs) for v in (con_a, con_b, con_c, mu_u))
        dy = row_v - mu_v.detach().index_select(0, gs)
        # Ellipse a dx^2 + 2 b dx dy + c dy^2 <= r2 on this row: an interval of dx.
        half = (cb * cb * dy * dy - ca * (cc * dy * dy - r2.index_select(0, gs))).clamp_min(0.0).sqrt() / ca
        mid = -cb * dy / ca
        ru0 = torch.ceil(mu + mid - half).clamp_min(0)
        ru1 = torch.floor(mu + mid + half).clamp_max(W - 1)
        row_n = (ru1 - ru0 + 1).clamp_min(0).long()
        # log alpha on the row = q0 + q1 dx + q2 dx^2 with dx = u - mu_u.
        q0 = torch.log(op.detach().index_select(0, gs)) - 0.5 * cc * dy * dy
        row_table = torch.stack([ru0, row_v * W, mu, q0, -cb * dy, -0.5 * ca], dim=1)
        del ca, cb, cc, dy, half, mid, ru1, q0, gs
        n_cand = int(row_n.sum())
        jp = torch.repeat_interleave(torch.arange(n_rows, device=dev), row_n, output_size=n_cand)
        local = (torch.arange(n_cand, device=dev) - (torch.cumsum(row_n, 0) - row_n).index_select(0, jp)).to(dtype)
        tab = row_table.index_select(0, jp)
        u = tab[:, 0] + local
        dx = u - tab[:, 2]
        alpha = torch.exp(tab[:, 3] + dx * (tab[:, 4] + dx * tab[:, 5])).clamp_max(settings.max_alpha)
        pix_all = (tab[:, 1] + u).long()
        del tab, u, dx, local
        keep = torch.nonzero(alpha >= settings.min_alpha).squeeze(1)
        pix = pix_all.index_select(0, keep)
        order = keep.index_select(0, torch.sort(pix.to(torch.int32), stable=True).indices)
        pix = pix_all.index_select(0, order)
        g = sel.index_select(0, jr.index_select(0, jp.index_select(0, order)))  # index into the culled set
        alpha = alpha.index_select(0, order)
        del pix_all, jp, keep, order
        log1m = torch.log1p(-alpha.double())
        log_t = _segment_exclusive_cumsum(log1m, pix, n_pix)
        if settings.min_transmittance > 0:
            keep = torch.nonzero((log_t + log1m) >= np.log(settings.min_transmittance)).squeeze(1)
            g, pix, alpha, log_t = (v.index_select(0, keep) for v in (g, pix, alpha, log_t))

    needs_grad = torch.is_grad_enabled() and any(
        v.requires_grad for v in (means, quats, scales, opacities, costs)
    )
    if needs_grad:
        # Differentiable pass on the surviving pairs: they are a prefix of each pixel's list, so
        # their transmittance is unchanged by dropping the rest.
        # (index_select: its backward adds each pair's gradient into its row in pair order, as indexing's does)
        tab = torch.stack([mu_u, mu_v, con_a, con_b, con_c, op], dim=1).index_select(0, g)
        dx = (pix % W).to(dtype) - tab[:, 0]
        dy = (pix // W).to(dtype) - tab[:, 1]
        power = -0.5 * (tab[:, 2] * dx * dx + tab[:, 4] * dy * dy) - tab[:, 3] * dx * dy
        gauss = torch.exp(power)
        alpha = (tab[:, 5] * gauss).clamp_max(settings.max_alpha)
        log_t = _segment_exclusive_cumsum(torch.log1p(-alpha.double()), pix, n_pix)
    weight = alpha * torch.exp(log_t).to(dtype)
    weight_c = weight
    if needs_grad and not opacity_in_cost:
        alpha_c = (tab[:, 5].detach() * gauss).clamp_max(settings.max_alpha)
        weight_c = alpha_c * torch.exp(_segment_exclusive_cumsum(torch.log1p(-alpha_c.double()), pix, n_pix)).to(dtype)
    zero = torch.zeros(n_pix, dtype=dtype, device=dev)
    cost_img = zero.index_add(0, pix, weight_c * costs.index_select(0, idx).index_select(0, g))
    alpha_img = zero.index_add(0, pix, weight)
    cost_alpha = alpha_img if weight_c is weight else zero.index_add(0, pix, weight_c)
    depth_img = zero.index_add(0, pix, weight * z.index_select(0, g))
    visible = torch.zeros(N, dtype=torch.bool, device=dev)
    hit = torch.zeros(idx.numel(), dtype=torch.bool, device=dev)
    hit[g] = True  # the culled Gaussians with a composited pair (was torch.unique(g): a sort)
    visible[idx[hit]] = True
    return RenderOutput(
        cost_img.reshape(H, W), alpha_img.reshape(H, W), depth_img.reshape(H, W), visible, int(pix.numel()), n_cand,
        cost_alpha.reshape(H, W),
    )


def rasterize_reference(
    means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, costs: Tensor, T_cam_world, intrinsics,
    settings: RasterSettings,
) -> RenderOutput:
    """Slow dense twin of ``rasterize`` (same arguments): every Gaussian against every pixel, for tests."""
    W, H = settings.width, settings.height
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    T = _as_tensor(T_cam_world, means)
    Rw, tw = T[:3, :3], T[:3, 3]
    lo_x, hi_x, lo_y, hi_y = _tangent_limits(intrinsics, W, H)
    N = means.shape[0]
    p = (Rw @ means.T).T + tw  # [N, 3]
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    cov_cam = Rw @ covariances(quats, scales) @ Rw.T  # [N, 3, 3]
    tx = z * torch.clamp(x / z, JACOBIAN_CLAMP * lo_x, JACOBIAN_CLAMP * hi_x)
    ty = z * torch.clamp(y / z, JACOBIAN_CLAMP * lo_y, JACOBIAN_CLAMP * hi_y)
    J = torch.zeros(N, 2, 3, dtype=means.dtype, device=means.device)
    J[:, 0, 0] = fx / z
    J[:, 0, 2] = -fx * tx / z**2
    J[:, 1, 1] = fy / z
    J[:, 1, 2] = -fy * ty / z**2
    eye = torch.eye(2, dtype=means.dtype, device=means.device)
    cov2d = J @ cov_cam @ J.transpose(1, 2) + settings.screen_dilation * eye
    conic = torch.linalg.inv(cov2d)  # [N, 2, 2]
    K = torch.tensor([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=means.dtype, device=means.device)
    uv = (p / z[:, None]) @ K.T  # [N, 3]
    vv, uu = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    grid = torch.stack([uu.reshape(-1), vv.reshape(-1)], dim=1).to(means)  # [HW, 2]
    d = grid[None, :, :] - uv[:, None, :2]  # [N, HW, 2]
    maha = torch.einsum("nhi,nij,nhj->nh", d, conic, d)
    alpha = torch.clamp(opacities[:, None] * torch.exp(-0.5 * maha), max=settings.max_alpha)
    front = (z > settings.near_plane) & (z < settings.far_plane)
    valid = (maha <= settings.sigma_cutoff**2) & (alpha >= settings.min_alpha) & front[:, None]
    alpha = torch.where(valid, alpha, torch.zeros_like(alpha))
    order = torch.argsort(torch.where(front, z, torch.full_like(z, float("inf"))).detach())
    alpha = alpha[order]
    survive = torch.cumprod(1 - alpha, dim=0)  # transmittance after each Gaussian
    trans = torch.cat([torch.ones_like(survive[:1]), survive[:-1]], dim=0)
    w = alpha * trans * (survive >= settings.min_transmittance)
    cost = (w * costs[order][:, None]).sum(0)
    acc = w.sum(0)
    depth = (w * z[order][:, None]).sum(0)
    visible = torch.zeros(N, dtype=torch.bool, device=means.device)
    visible[order] = (w > 0).any(dim=1)
    n_pairs = int((w > 0).sum())
    return RenderOutput(cost.reshape(H, W), acc.reshape(H, W), depth.reshape(H, W), visible, n_pairs)
