"""Numba CPU kernels of ``rasterize``'s compositing, forward and backward (issue #22).

``rasterize`` projects the Gaussians in torch (differentiable, the same code on every device); on
CPU tensors it hands the projected footprints to :func:`composite`, which replaces the torch pair
enumeration, sort, segmented cumulative sums and scatter-adds by two single-threaded loops:

1. Forward (``_forward``): the footprints in depth order (front to back), each footprint row by
   row over the pixels inside its ``sigma_cutoff`` ellipse (the same float arithmetic as the torch
   path's scanline enumeration, so the same pixels), ``alpha = min(max_alpha, o g)`` from the
   same per-row polynomial, pairs below ``min_alpha`` skipped. Each pixel keeps its transmittance
   as a float64 product of ``1 - alpha`` (the torch path sums ``log(1 - alpha)`` in float64: the
   same to ~1e-15, without a log and an exp per pair) and stops before the Gaussian that would take
   it below ``min_transmittance``; cost, alpha and depth accumulate ``alpha T`` weights (``T``
   rounded to the render dtype) in front-to-back order, as the torch path's ``index_add`` does.
2. Backward (``_backward``), as in 3DGS: the footprints back to front; each pixel starts from its
   saved final transmittance and the index of the Gaussian that terminated it, recovers ``T_i`` by
   dividing by ``1 - alpha_i`` (float64), and carries the sum of the weighted output gradients of
   the Gaussians behind, which gives ``dL/dalpha_i = T_i f_i - S_i / (1 - alpha_i)``. The kernel
   returns the gradients w.r.t. the per-Gaussian 2D inputs (mean, conic, opacity, cost, depth);
   torch autograd carries them through the projection to the parameters.

Values equal the torch path's up to float rounding: exp comes from another library (1 ulp), the
transmittance sums and the gradient sums run in another order (per pixel and per Gaussian in
float64 here, global cumulative sums and float32 ``index_add`` there). Float32 and float64 inputs
both work (a kernel is compiled per dtype, on first use, and cached on disk).
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit
from torch import Tensor

from .rasterize import RasterSettings


@njit(cache=True, nogil=True, inline="always")
def _row_span(j, r, coords, mu_u, mu_v, con_a, con_b, con_c, log_op, r2, half_c, zero, wm1):
    """Footprint ``j`` on image row ``r``: (first pixel, last pixel, q0, q1, q2, dy) with log alpha = q0 + q1 dx + q2 dx^2.

    The arithmetic of ``rasterize``'s scanlines, operation by operation in the render dtype.
    """
    ca, cb, cc = con_a[j], con_b[j], con_c[j]
    dy = coords[r] - mu_v[j]
    half = np.sqrt(max(cb * cb * dy * dy - ca * (cc * dy * dy - r2[j]), zero)) / ca
    mid = -cb * dy / ca
    ru0 = max(np.ceil(mu_u[j] + mid - half), zero)
    ru1 = min(np.floor(mu_u[j] + mid + half), wm1)
    return ru0, ru1, log_op[j] - half_c * cc * dy * dy, -cb * dy, -half_c * ca, dy


@njit(cache=True, nogil=True)
def _forward(mu_u, mu_v, con_a, con_b, con_c, log_op, r2, row0, row1, cost, z, coords, W, H,
             min_alpha, max_alpha, min_t, half_c, zero,
             cost_img, alpha_img, depth_img, trans, n_end, hit):
    """Composite the footprints (front to back, [n]) into the [H * W] images; returns (pairs, candidates).

    ``trans`` [H * W] float64 (ones in) ends as each pixel's final transmittance, ``n_end``
    [H * W] (``n`` in) as the index of the Gaussian that terminated it, ``hit`` [n] marks the
    Gaussians with a composited pair.
    """
    n = mu_u.shape[0]
    wm1 = coords[W - 1]
    t_buf = np.empty_like(coords[:1])  # rounds a float64 transmittance to the render dtype
    n_pairs = 0
    n_cand = 0
    for j in range(n):
        c_j, z_j = cost[j], z[j]
        r_lo = int(max(row0[j], zero))
        r_hi = int(min(row1[j], coords[H - 1]))
        for r in range(r_lo, r_hi + 1):
            ru0, ru1, q0, q1, q2, _ = _row_span(j, r, coords, mu_u, mu_v, con_a, con_b, con_c, log_op, r2, half_c,
                                                zero, wm1)
            if not ru1 >= ru0:
                continue
            u_lo, u_hi = int(ru0), int(ru1)
            n_cand += u_hi - u_lo + 1
            mu = mu_u[j]
            base = r * W
            for iu in range(u_lo, u_hi + 1):
                p = base + iu
                if n_end[p] < n:
                    continue  # terminated
                dx = coords[iu] - mu
                alpha = min(np.exp(q0 + dx * (q1 + dx * q2)), max_alpha)
                if alpha < min_alpha:
                    continue
                t = trans[p]
                t_next = t * (1.0 - np.float64(alpha))
                if t_next < min_t:
                    n_end[p] = j
                    continue
                t_buf[0] = t
                w = alpha * t_buf[0]
                cost_img[p] += w * c_j
                alpha_img[p] += w
                depth_img[p] += w * z_j
                trans[p] = t_next
                hit[j] = True
                n_pairs += 1
    return n_pairs, n_cand


@njit(cache=True, nogil=True)
def _backward(mu_u, mu_v, con_a, con_b, con_c, log_op, r2, row0, row1, cost, z, coords, W, H,
              min_alpha, max_alpha, half_c, zero, op, trans, n_end, opacity_in_cost,
              g_cost, g_cost_alpha, g_alpha, g_depth, grads):
    """Gradients of the images' loss w.r.t. the footprints' inputs, back to front.

    ``trans`` (consumed) and ``n_end`` are ``_forward``'s; ``g_*`` [H * W] the images' gradients
    (``g_cost_alpha``: of the cost's alpha image, composited with the opacities detached when
    ``opacity_in_cost`` is False). ``grads`` [8, n] float64 (zeros in) gets d/d (mu_u, mu_v, con_a,
    con_b, con_c, opacity, cost, z).
    """
    n = mu_u.shape[0]
    n_pix = W * H
    wm1 = coords[W - 1]
    s_a = np.zeros(n_pix)  # per pixel: sum over the pairs behind of weight * (output gradient), opacity-carrying
    s_c = np.zeros(n_pix)  # the same for the outputs composited with detached opacities
    t_buf = np.empty_like(coords[:1])
    for j in range(n - 1, -1, -1):
        c_j, z_j = cost[j], z[j]
        op_j = np.float64(op[j])
        ca, cb, cc = con_a[j], con_b[j], con_c[j]
        r_lo = int(max(row0[j], zero))
        r_hi = int(min(row1[j], coords[H - 1]))
        d_mu_u = d_mu_v = d_ca = d_cb = d_cc = d_op = d_c = d_z = 0.0
        for r in range(r_hi, r_lo - 1, -1):
            ru0, ru1, q0, q1, q2, dy = _row_span(j, r, coords, mu_u, mu_v, con_a, con_b, con_c, log_op, r2, half_c,
                                                 zero, wm1)
            if not ru1 >= ru0:
                continue
            mu = mu_u[j]
            base = r * W
            for iu in range(int(ru1), int(ru0) - 1, -1):
                p = base + iu
                if n_end[p] <= j:
                    continue  # at or behind the Gaussian that terminated the pixel
                dx = coords[iu] - mu
                raw = np.exp(q0 + dx * (q1 + dx * q2))
                alpha = min(raw, max_alpha)
                if alpha < min_alpha:
                    continue
                a64 = np.float64(alpha)
                t = trans[p] / (1.0 - a64)  # transmittance in front of j
                trans[p] = t
                t_buf[0] = t
                w = a64 * np.float64(t_buf[0])  # the forward's weight (transmittance rounded to the dtype)
                gc, gd = np.float64(g_cost[p]), np.float64(g_depth[p])
                f_c = gc * c_j + g_cost_alpha[p]
                f_a = g_alpha[p] + gd * z_j
                if opacity_in_cost:
                    f_a += f_c
                    f_c = 0.0
                da_a = t * f_a - s_a[p] / (1.0 - a64)
                da_c = t * f_c - s_c[p] / (1.0 - a64)
                s_a[p] += w * f_a
                s_c[p] += w * f_c
                d_c += w * gc
                d_z += w * gd
                if raw <= max_alpha:  # the clamp passes no gradient above max_alpha
                    raw64 = np.float64(raw)
                    d_op += da_a * raw64 / op_j
                    d_pow = (da_a + da_c) * raw64
                    dx64, dy64 = np.float64(dx), np.float64(dy)
                    d_mu_u += d_pow * (ca * dx64 + cb * dy64)
                    d_mu_v += d_pow * (cc * dy64 + cb * dx64)
                    d_ca -= 0.5 * d_pow * dx64 * dx64
                    d_cb -= d_pow * dx64 * dy64
                    d_cc -= 0.5 * d_pow * dy64 * dy64
        grads[0, j] = d_mu_u
        grads[1, j] = d_mu_v
        grads[2, j] = d_ca
        grads[3, j] = d_cb
        grads[4, j] = d_cc
        grads[5, j] = d_op
        grads[6, j] = d_c
        grads[7, j] = d_z


class _Composite(torch.autograd.Function):
    """Images [H, W] (cost, cost's alpha, alpha, depth) of footprints in depth order; numba forward and backward."""

    @staticmethod
    def forward(ctx, mu_u, mu_v, con_a, con_b, con_c, op, cost, z, aux: dict):  # noqa: D102
        W, H, s = aux["width"], aux["height"], aux["settings"]
        dt = mu_u.dtype
        np_dt = np.float32 if dt == torch.float32 else np.float64
        arrays = tuple(np.ascontiguousarray(t.detach().numpy()) for t in (mu_u, mu_v, con_a, con_b, con_c)) + (
            aux["log_op"], aux["r2"], aux["row0"], aux["row1"],
            np.ascontiguousarray(cost.detach().numpy()), np.ascontiguousarray(z.detach().numpy()),
            np.arange(max(W, H), dtype=np_dt),
        )
        consts = (np_dt(s.min_alpha), np_dt(s.max_alpha))
        half_c, zero = np_dt(0.5), np_dt(0.0)
        n_pix, n = W * H, mu_u.shape[0]
        imgs = [np.zeros(n_pix, dtype=np_dt) for _ in range(3)]
        trans = np.ones(n_pix)
        n_end = np.full(n_pix, n, dtype=np.int64)
        hit = np.zeros(n, dtype=np.bool_)
        n_pairs, n_cand = _forward(*arrays, W, H, *consts, float(s.min_transmittance), half_c, zero,
                                   imgs[0], imgs[1], imgs[2], trans, n_end, hit)
        aux["hit"], aux["n_pairs"], aux["n_candidates"] = torch.from_numpy(hit), int(n_pairs), int(n_cand)
        op_np = np.ascontiguousarray(op.detach().numpy())
        ctx.state = (arrays, consts, half_c, zero, op_np, trans, n_end, W, H, bool(aux["opacity_in_cost"]))
        cost_img, alpha_img, depth_img = (torch.from_numpy(imgs[k]).reshape(H, W) for k in range(3))
        return cost_img, alpha_img.clone(), alpha_img, depth_img

    @staticmethod
    def backward(ctx, g_cost, g_cost_alpha, g_alpha, g_depth):  # noqa: D102
        arrays, consts, half_c, zero, op_np, trans, n_end, W, H, opacity_in_cost = ctx.state
        n = arrays[0].shape[0]
        dt = arrays[0].dtype

        def flat(g):
            if g is None:
                return np.zeros(W * H, dtype=dt)
            return np.ascontiguousarray(g.detach().reshape(-1).numpy())

        grads = np.zeros((8, n))
        _backward(*arrays, W, H, *consts, half_c, zero, op_np, trans.copy(), n_end, opacity_in_cost,
                  flat(g_cost), flat(g_cost_alpha), flat(g_alpha), flat(g_depth), grads)
        out = torch.from_numpy(grads.astype(dt))
        return (*out.unbind(0), None)


def composite(
    mu_u: Tensor,  # [m] projected means [px] of the composited footprints, front to back
    mu_v: Tensor,
    con_a: Tensor,  # [m] conics (inverse 2D covariances) (a b; b c) [1/px^2]
    con_b: Tensor,
    con_c: Tensor,
    op: Tensor,  # [m] opacities
    cost: Tensor,  # [m] costs
    z: Tensor,  # [m] camera depths [m]
    r2: Tensor,  # [m] squared Mahalanobis radius of each footprint (no gradient)
    rows: tuple[Tensor, Tensor],  # ([m], [m]) first and last image row of each footprint's box (unclamped)
    width: int,
    height: int,
    settings: RasterSettings,
    opacity_in_cost: bool,
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, int, int]:
    """(cost, cost_alpha, alpha, depth [H, W], hit [m] bool, pairs, candidates) of ``rasterize``'s compositing.

    Differentiable w.r.t. the first eight arguments; ``cost_alpha`` is the alpha image once more,
    with the opacities' gradient cut when ``opacity_in_cost`` is False (then ``cost`` too).
    """
    with torch.no_grad():
        log_op = torch.log(op)  # as the torch path takes it (the same rounding)
    dt = mu_u.dtype
    aux = {
        "width": int(width), "height": int(height), "settings": settings, "opacity_in_cost": opacity_in_cost,
        "log_op": np.ascontiguousarray(log_op.detach().numpy()),
        "r2": np.ascontiguousarray(r2.detach().to(dt).numpy()),
        "row0": np.ascontiguousarray(rows[0].detach().to(dt).numpy()),
        "row1": np.ascontiguousarray(rows[1].detach().to(dt).numpy()),
    }
    cost_img, cost_alpha, alpha_img, depth_img = _Composite.apply(mu_u, mu_v, con_a, con_b, con_c, op, cost, z, aux)
    return cost_img, cost_alpha, alpha_img, depth_img, aux["hit"], aux["n_pairs"], aux["n_candidates"]
