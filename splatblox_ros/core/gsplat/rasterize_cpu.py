"""Numba CPU kernels of ``rasterize``'s projection and compositing, forward and backward (issue #22).

Projection (:func:`project`, :func:`cull`, :func:`density`): ``rasterize._project``'s culling and
entry-by-entry formulas per Gaussian in one loop over the map, the same float operations in the same
order in the render dtype (so the same values, bit for bit: the same culled set and footprints), and
a hand-written backward in float64 (``_project_rows_backward``) for the mean, quaternion and scale
gradients; ``footprint_density``'s boxes likewise, without the per-Gaussian temporaries.

Compositing: on CPU tensors ``rasterize`` hands the projected footprints to :func:`composite`, which replaces the torch pair
enumeration, sort, segmented cumulative sums and scatter-adds by two single-threaded loops:

1. Forward (``_forward``): the footprints in depth order (front to back), each footprint row by
   row over the pixels inside its ``sigma_cutoff`` ellipse (the same float arithmetic as the torch
   path's scanline enumeration, so the same pixels), ``alpha = min(max_alpha, o g)`` from the
   same per-row polynomial, pairs below ``min_alpha`` skipped. Each pixel keeps its transmittance
   as a float64 product of ``1 - alpha`` (the torch path sums ``log(1 - alpha)`` in float64: the
   same to ~1e-15, without a log and an exp per pair) and stops before the Gaussian that would take
   it below ``min_transmittance``; cost, alpha and depth accumulate ``alpha T`` weights (``T``
   rounded to the render dtype) in front-to-back order, as the torch path's ``index_add`` does.
   A terminated pixel is skipped through a per-row skip list (most of a full view's candidate
   pixels lie behind terminated ones), and when gradients are wanted each composited pair is
   recorded (pixel, unclamped ``o g``) in order.
2. Backward (``_backward``), as in 3DGS: the recorded pairs in reverse (footprints back to front,
   rows bottom up, pixels right to left: what re-enumerating the footprints back to front visited,
   without their terminated pixels and exps); each pixel starts from its saved final
   transmittance, recovers ``T_i`` by dividing by ``1 - alpha_i`` (float64), and carries the sum
   of the weighted output gradients of the Gaussians behind, which gives
   ``dL/dalpha_i = T_i f_i - S_i / (1 - alpha_i)``. The kernel returns the gradients w.r.t. the
   per-Gaussian 2D inputs (mean, conic, opacity, cost, depth); torch autograd carries them through
   the projection to the parameters. (Before the pair record the backward enumerated every
   footprint's pixels again; the same bits, test_composite_pairs.py.)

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


@njit(cache=True, nogil=True, inline="always")
def _alive(nxt, q):
    """The first pixel at or after slot ``q`` of its row that is not terminated (``nxt``: a skip list over
    the rows' slots, ``W + 1`` per row, the last a sentinel that never terminates), halving the path."""
    while nxt[q] != q:
        nxt[q] = nxt[nxt[q]]
        q = nxt[q]
    return q


@njit(cache=True, nogil=True)
def _forward(mu_u, mu_v, con_a, con_b, con_c, log_op, r2, row0, row1, cost, z, coords, W, H,
             min_alpha, max_alpha, min_t, half_c, zero,
             cost_img, alpha_img, depth_img, trans, n_end, hit, nxt, pair_u, pair_v, pair_raw, start):
    """Composite the footprints (front to back, [n]) into the [H * W] images; returns (pairs, candidates).

    ``trans`` [H * W] float64 (ones in) ends as each pixel's final transmittance, ``n_end``
    [H * W] (``n`` in) as the index of the Gaussian that terminated it, ``hit`` [n] marks the
    Gaussians with a composited pair. ``nxt`` [H * (W + 1)] (``arange`` in) skips the terminated
    pixels of a row (they take no pair, so visiting only the others composites the same pairs in
    the same order). The first ``len(pair_u)`` composited pairs are recorded for ``_backward``, in
    order: pixel column and row, and the unclamped ``o g`` of the pair; ``start`` [n + 1] gets the
    index of each footprint's first pair (the pairs of footprint j are ``start[j]:start[j + 1]``).
    """
    n = mu_u.shape[0]
    wm1 = coords[W - 1]
    t_buf = np.empty_like(coords[:1])  # rounds a float64 transmittance to the render dtype
    cap = pair_u.shape[0]
    n_pairs = 0
    n_cand = 0
    for j in range(n):
        start[j] = n_pairs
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
            slot0 = r * (W + 1)
            iu = _alive(nxt, slot0 + u_lo) - slot0
            while iu <= u_hi:
                p = base + iu
                dx = coords[iu] - mu
                raw = np.exp(q0 + dx * (q1 + dx * q2))
                alpha = min(raw, max_alpha)
                if alpha >= min_alpha:
                    t = trans[p]
                    t_next = t * (1.0 - np.float64(alpha))
                    if t_next < min_t:
                        n_end[p] = j
                        nxt[slot0 + iu] = slot0 + iu + 1  # terminated: skipped from now on
                    else:
                        t_buf[0] = t
                        w = alpha * t_buf[0]
                        cost_img[p] += w * c_j
                        alpha_img[p] += w
                        depth_img[p] += w * z_j
                        trans[p] = t_next
                        hit[j] = True
                        if n_pairs < cap:
                            pair_u[n_pairs] = iu
                            pair_v[n_pairs] = r
                            pair_raw[n_pairs] = raw
                        n_pairs += 1
                iu = _alive(nxt, slot0 + iu + 1) - slot0
    start[n] = n_pairs
    return n_pairs, n_cand


@njit(cache=True, nogil=True)
def _backward(mu_u, mu_v, con_a, con_b, con_c, cost, z, coords, W, H, max_alpha, op, trans, opacity_in_cost,
              pair_u, pair_v, pair_raw, start, g_cost, g_cost_alpha, g_alpha, g_depth, grads):
    """Gradients of the images' loss w.r.t. the footprints' inputs, back to front.

    ``trans`` (consumed) is ``_forward``'s, ``pair_*`` and ``start`` the pairs it composited
    (all of them), which are walked in reverse: footprints back to front, each one's rows bottom
    up and pixels right to left, each pixel's pairs back to front (the pairs behind the one that
    terminated a pixel, and those below ``min_alpha``, were never composited, so they are not
    there). ``g_*`` [H * W] the images' gradients (``g_cost_alpha``: of the cost's alpha image,
    composited with the opacities detached when ``opacity_in_cost`` is False). ``grads`` [8, n]
    float64 (zeros in) gets d/d (mu_u, mu_v, con_a, con_b, con_c, opacity, cost, z).
    """
    n = mu_u.shape[0]
    n_pix = W * H
    s_a = np.zeros(n_pix)  # per pixel: sum over the pairs behind of weight * (output gradient), opacity-carrying
    s_c = np.zeros(n_pix)  # the same for the outputs composited with detached opacities
    t_buf = np.empty_like(coords[:1])
    for j in range(n - 1, -1, -1):
        k0, k1 = start[j], start[j + 1]
        if k1 == k0:
            continue  # no pair: zero gradients
        c_j, z_j = cost[j], z[j]
        op_j = np.float64(op[j])
        ca, cb, cc = con_a[j], con_b[j], con_c[j]
        mu, mv = mu_u[j], mu_v[j]
        d_mu_u = d_mu_v = d_ca = d_cb = d_cc = d_op = d_c = d_z = 0.0
        for k in range(k1 - 1, k0 - 1, -1):
            iu, r = np.int64(pair_u[k]), np.int64(pair_v[k])
            p = r * W + iu
            dx = coords[iu] - mu
            dy = coords[r] - mv
            raw = pair_raw[k]
            a64 = np.float64(min(raw, max_alpha))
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


#: pairs a recording forward makes room for: the most any render of this process composited (x 1.25), at
#: least this many to start with; a render with more runs its forward once more with room for them all
_PAIR_CAPACITY = [1 << 20]


def _run_forward(arrays, W: int, H: int, consts, min_t: float, half_c, zero, n: int, record: bool):
    """``_forward`` on fresh images: (images [3], trans, n_end, hit, start, pairs (u, v, raw) or None, n_pairs, n_cand).

    With ``record`` every composited pair is kept for the backward (the buffers are sized from
    ``_PAIR_CAPACITY``; a render that composites more runs again, with room for all of them).
    """
    np_dt = arrays[0].dtype
    n_pix = W * H
    coord_dt = np.int16 if max(W, H) <= np.iinfo(np.int16).max else np.int32
    while True:
        cap = _PAIR_CAPACITY[0] if record else 0
        pairs = (np.empty(cap, dtype=coord_dt), np.empty(cap, dtype=coord_dt), np.empty(cap, dtype=np_dt))
        imgs = [np.zeros(n_pix, dtype=np_dt) for _ in range(3)]
        trans = np.ones(n_pix)
        n_end = np.full(n_pix, n, dtype=np.int64)
        hit = np.zeros(n, dtype=np.bool_)
        nxt = np.arange(H * (W + 1), dtype=np.int64)
        start = np.empty(n + 1, dtype=np.int64)
        n_pairs, n_cand = _forward(*arrays, W, H, *consts, min_t, half_c, zero, imgs[0], imgs[1], imgs[2], trans,
                                   n_end, hit, nxt, *pairs, start)
        if not record or n_pairs <= cap:
            return imgs, trans, n_end, hit, start, (pairs if record else None), int(n_pairs), int(n_cand)
        _PAIR_CAPACITY[0] = int(1.25 * n_pairs) + 1024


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
        n = mu_u.shape[0]
        imgs, trans, _, hit, start, pairs, n_pairs, n_cand = _run_forward(
            arrays, W, H, consts, float(s.min_transmittance), half_c, zero, n, bool(aux["record"]))
        aux["hit"], aux["n_pairs"], aux["n_candidates"] = torch.from_numpy(hit), n_pairs, n_cand
        if pairs is not None:
            op_np = np.ascontiguousarray(op.detach().numpy())
            ctx.state = (arrays, consts[1], op_np, trans, pairs, start, W, H, bool(aux["opacity_in_cost"]))
        cost_img, alpha_img, depth_img = (torch.from_numpy(imgs[k]).reshape(H, W) for k in range(3))
        return cost_img, alpha_img.clone(), alpha_img, depth_img

    @staticmethod
    def backward(ctx, g_cost, g_cost_alpha, g_alpha, g_depth):  # noqa: D102
        arrays, max_alpha, op_np, trans, pairs, start, W, H, opacity_in_cost = ctx.state
        mu_u, mu_v, con_a, con_b, con_c, cost, z, coords = (arrays[k] for k in (0, 1, 2, 3, 4, 9, 10, 11))
        n = mu_u.shape[0]
        dt = mu_u.dtype

        def flat(g):
            if g is None:
                return np.zeros(W * H, dtype=dt)
            return np.ascontiguousarray(g.detach().reshape(-1).numpy())

        grads = np.zeros((8, n))
        _backward(mu_u, mu_v, con_a, con_b, con_c, cost, z, coords, W, H, max_alpha, op_np, trans.copy(),
                  opacity_in_cost, *pairs, start, flat(g_cost), flat(g_cost_alpha), flat(g_alpha), flat(g_depth), grads)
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
    record = torch.is_grad_enabled() and any(t.requires_grad for t in (mu_u, mu_v, con_a, con_b, con_c, op, cost, z))
    aux = {
        "width": int(width), "height": int(height), "settings": settings, "opacity_in_cost": opacity_in_cost,
        "record": record,  # keep the composited pairs for the backward
        "log_op": np.ascontiguousarray(log_op.detach().numpy()),
        "r2": np.ascontiguousarray(r2.detach().to(dt).numpy()),
        "row0": np.ascontiguousarray(rows[0].detach().to(dt).numpy()),
        "row1": np.ascontiguousarray(rows[1].detach().to(dt).numpy()),
    }
    cost_img, cost_alpha, alpha_img, depth_img = _Composite.apply(mu_u, mu_v, con_a, con_b, con_c, op, cost, z, aux)
    return cost_img, cost_alpha, alpha_img, depth_img, aux["hit"], aux["n_pairs"], aux["n_candidates"]


# ------------------------------------------------------------------ projection (no gradients)
@njit(cache=True, nogil=True, inline="always")
def _camera_xyz(means, i, rw):
    """Camera-frame position of mean ``i``: ``means @ R^T`` (left to right, as torch's matmul sums
    it), then ``+ t`` (``rw`` [12]: R row-major, t)."""
    mx, my, mz = means[i, 0], means[i, 1], means[i, 2]
    x = ((mx * rw[0] + my * rw[1]) + mz * rw[2]) + rw[9]
    y = ((mx * rw[3] + my * rw[4]) + mz * rw[5]) + rw[10]
    z = ((mx * rw[6] + my * rw[7]) + mz * rw[8]) + rw[11]
    return x, y, z


@njit(cache=True, nogil=True, inline="always")
def _in_frustum(x, y, z, scales, i, cc):
    """``_project``'s conservative culling of Gaussian ``i`` (``cc``: ``_cull_constants``)."""
    s_max = max(max(scales[i, 0], scales[i, 1]), scales[i, 2])
    r = cc[10] * s_max + cc[11] * abs(z) / cc[12]
    return ((z > cc[0]) and (z < cc[1]) and (x - cc[2] * z) <= r * cc[6] and (cc[3] * z - x) <= r * cc[7]
            and (y - cc[4] * z) <= r * cc[8] and (cc[5] * z - y) <= r * cc[9])


@njit(cache=True, nogil=True)
def _cull(means, scales, rw, cc, idx):
    """Indices (ascending) of the Gaussians that survive the culling into ``idx`` [N]; returns their count."""
    n = 0
    for i in range(means.shape[0]):
        x, y, z = _camera_xyz(means, i, rw)
        if _in_frustum(x, y, z, scales, i, cc):
            idx[n] = i
            n += 1
    return n


@njit(cache=True, nogil=True, inline="always")
def _project_one(means, quats, scales, i, rw, pc):
    """``_project``'s entry-by-entry formulas for Gaussian ``i``, operation by operation in the render
    dtype: (x, y, z, mu_u, mu_v, cov_a, cov_b, cov_c).

    ``pc``: fx, fy, cx, cy (of the window), the Jacobian clamp's four tangents (x low, x high, y low,
    y high), dilation, cutoff^2, min_alpha, 1e-30, 1e-12, 2, 1 (``rasterize._projection_constants``).
    """
    fx, fy, cx, cy = pc[0], pc[1], pc[2], pc[3]
    dil, eps, two, one = pc[8], pc[12], pc[13], pc[14]
    x, y, z = _camera_xyz(means, i, rw)
    # geometry.rotmat_entries: the quaternion over its norm (summed left to right), row-major entries
    qx, qy, qz, qw = quats[i, 0], quats[i, 1], quats[i, 2], quats[i, 3]
    nrm = max(np.sqrt(((qx * qx + qy * qy) + qz * qz) + qw * qw), eps)
    qx, qy, qz, qw = qx / nrm, qy / nrm, qz / nrm, qw / nrm
    s0, s1, s2 = scales[i, 0], scales[i, 1], scales[i, 2]
    S0 = (one - two * (qy * qy + qz * qz)) * s0
    S1 = (two * (qx * qy - qz * qw)) * s1
    S2 = (two * (qx * qz + qy * qw)) * s2
    S3 = (two * (qx * qy + qz * qw)) * s0
    S4 = (one - two * (qx * qx + qz * qz)) * s1
    S5 = (two * (qy * qz - qx * qw)) * s2
    S6 = (two * (qx * qz - qy * qw)) * s0
    S7 = (two * (qy * qz + qx * qw)) * s1
    S8 = (one - two * (qx * qx + qy * qy)) * s2
    M0 = (rw[0] * S0 + rw[1] * S3) + rw[2] * S6
    M1 = (rw[0] * S1 + rw[1] * S4) + rw[2] * S7
    M2 = (rw[0] * S2 + rw[1] * S5) + rw[2] * S8
    M3 = (rw[3] * S0 + rw[4] * S3) + rw[5] * S6
    M4 = (rw[3] * S1 + rw[4] * S4) + rw[5] * S7
    M5 = (rw[3] * S2 + rw[4] * S5) + rw[5] * S8
    M6 = (rw[6] * S0 + rw[7] * S3) + rw[8] * S6
    M7 = (rw[6] * S1 + rw[7] * S4) + rw[8] * S7
    M8 = (rw[6] * S2 + rw[7] * S5) + rw[8] * S8
    tx = z * min(max(x / z, pc[4]), pc[5])
    ty = z * min(max(y / z, pc[6]), pc[7])
    jx, jxz = (one / z) * fx, fx * tx / (z * z)  # (torch's ``fx / z`` is ``z.reciprocal() * fx``)
    jy, jyz = (one / z) * fy, fy * ty / (z * z)
    a0, a1, a2 = jx * M0 - jxz * M6, jx * M1 - jxz * M7, jx * M2 - jxz * M8
    b0, b1, b2 = jy * M3 - jyz * M6, jy * M4 - jyz * M7, jy * M5 - jyz * M8
    cov_a = ((a0 * a0 + a1 * a1) + a2 * a2) + dil
    cov_b = (a0 * b0 + a1 * b1) + a2 * b2
    cov_c = ((b0 * b0 + b1 * b1) + b2 * b2) + dil
    mu_u = fx * x / z + cx
    mu_v = fy * y / z + cy
    return x, y, z, mu_u, mu_v, cov_a, cov_b, cov_c


@njit(cache=True, nogil=True)
def _density(means, quats, scales, opac, rw, cc, pc, W, H, diff):
    """``footprint_density``'s difference array: +-1 at the corners of each footprint box, into ``diff``
    [(H + 1) * (W + 1)] float64 (zeros in); the culling and ``_project_one`` per Gaussian, then the box.
    """
    c2, min_a, tiny, two = pc[9], pc[10], pc[11], pc[13]
    zero = pc[14] - pc[14]
    for i in range(means.shape[0]):
        x, y, z = _camera_xyz(means, i, rw)
        if not _in_frustum(x, y, z, scales, i, cc):
            continue
        _, _, _, mu_u, mu_v, cov_a, cov_b, cov_c = _project_one(means, quats, scales, i, rw, pc)
        det = cov_a * cov_c - cov_b * cov_b
        r2 = c2
        if min_a > zero:
            r2 = min(r2, max(two * np.log(max(opac[i], tiny) / min_a), zero))
        ex = np.sqrt(r2 * cov_a)
        ey = np.sqrt(r2 * cov_c)
        u0, u1 = np.ceil(mu_u - ex), np.floor(mu_u + ex)
        v0, v1 = np.ceil(mu_v - ey), np.floor(mu_v + ey)
        if not (det > zero and u1 >= zero and u0 <= W - 1 and u0 <= u1 and v1 >= zero and v0 <= H - 1 and v0 <= v1):
            continue
        iu0, iv0 = int(max(u0, zero)), int(max(v0, zero))
        iu1, iv1 = int(min(u1, W - 1)) + 1, int(min(v1, H - 1)) + 1
        diff[iv0 * (W + 1) + iu0] += 1.0
        diff[iv0 * (W + 1) + iu1] -= 1.0
        diff[iv1 * (W + 1) + iu0] -= 1.0
        diff[iv1 * (W + 1) + iu1] += 1.0


@njit(cache=True, nogil=True)
def _project_rows(means, quats, scales, rw, pc, idx, z, mu_u, mu_v, cov_a, cov_b, cov_c):
    """``_project_one`` for the Gaussians ``idx`` [n] into the [n] outputs."""
    for k in range(idx.shape[0]):
        _, _, zk, uk, vk, ak, bk, ck = _project_one(means, quats, scales, idx[k], rw, pc)
        z[k], mu_u[k], mu_v[k], cov_a[k], cov_b[k], cov_c[k] = zk, uk, vk, ak, bk, ck


@njit(cache=True, nogil=True)
def _project_rows_backward(means, quats, scales, rw, pc, idx, g, g_means, g_quats, g_scales):
    """Gradients of ``_project_rows``' outputs' loss (``g`` [6, n] float64: d/d z, mu_u, mu_v, cov_a, cov_b,
    cov_c) w.r.t. the rows ``idx`` of means, quats and scales (the other rows untouched), in float64.

    The chain rule of ``_project_one`` by hand: covariance rows A0, A1 of J W R S, then J (through the
    Jacobian clamp, which passes no gradient outside its range, as torch's clamp), W R S and S, the
    rotation of the normalised quaternion and its normalisation (``clamp_min(1e-12)``: no gradient
    through a norm below it), and the camera-frame mean.
    """
    R = np.empty(9)
    for a in range(9):
        R[a] = rw[a]
    fx, fy = np.float64(pc[0]), np.float64(pc[1])
    eps = np.float64(pc[12])
    Mr = np.empty(9)
    Rq = np.empty(9)
    gM = np.empty(9)
    gR = np.empty(9)
    for k in range(idx.shape[0]):
        i = idx[k]
        xd, yd, zd = _camera_xyz(means, i, rw)  # the render dtype: the clamp's decision as torch takes it
        in_u = pc[4] <= xd / zd <= pc[5]
        in_v = pc[6] <= yd / zd <= pc[7]
        m0, m1, m2 = np.float64(means[i, 0]), np.float64(means[i, 1]), np.float64(means[i, 2])
        x = (m0 * R[0] + m1 * R[1]) + m2 * R[2] + np.float64(rw[9])
        y = (m0 * R[3] + m1 * R[4]) + m2 * R[5] + np.float64(rw[10])
        z = (m0 * R[6] + m1 * R[7]) + m2 * R[8] + np.float64(rw[11])
        q0, q1, q2, q3 = (np.float64(quats[i, 0]), np.float64(quats[i, 1]), np.float64(quats[i, 2]),
                          np.float64(quats[i, 3]))
        n = np.sqrt(((q0 * q0 + q1 * q1) + q2 * q2) + q3 * q3)
        nn = max(n, eps)
        qx, qy, qz, qw = q0 / nn, q1 / nn, q2 / nn, q3 / nn
        Rq[0], Rq[1], Rq[2] = 1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)
        Rq[3], Rq[4], Rq[5] = 2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)
        Rq[6], Rq[7], Rq[8] = 2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)
        s = (np.float64(scales[i, 0]), np.float64(scales[i, 1]), np.float64(scales[i, 2]))
        for r in range(3):
            for c in range(3):
                Mr[3 * r + c] = (R[3 * r] * Rq[c] + R[3 * r + 1] * Rq[3 + c] + R[3 * r + 2] * Rq[6 + c]) * s[c]
        u, v = x / z, y / z
        uc = min(max(u, np.float64(pc[4])), np.float64(pc[5]))
        vc = min(max(v, np.float64(pc[6])), np.float64(pc[7]))
        tx, ty = z * uc, z * vc
        iz = 1.0 / z
        jx, jxz = fx * iz, fx * tx * iz * iz
        jy, jyz = fy * iz, fy * ty * iz * iz
        g_z, g_u, g_v, g_a, g_b, g_c = g[0, k], g[1, k], g[2, k], g[3, k], g[4, k], g[5, k]
        gjx = gjxz = gjy = gjyz = 0.0
        for c in range(3):
            A0 = jx * Mr[c] - jxz * Mr[6 + c]
            A1 = jy * Mr[3 + c] - jyz * Mr[6 + c]
            gA0 = 2.0 * g_a * A0 + g_b * A1
            gA1 = 2.0 * g_c * A1 + g_b * A0
            gjx += gA0 * Mr[c]
            gjxz -= gA0 * Mr[6 + c]
            gjy += gA1 * Mr[3 + c]
            gjyz -= gA1 * Mr[6 + c]
            gM[c] = jx * gA0
            gM[3 + c] = jy * gA1
            gM[6 + c] = -(jxz * gA0 + jyz * gA1)
        # W R S: d/d S = W^T gM, then d/d s and d/d R(q)
        for c in range(3):
            gs = 0.0
            for a in range(3):
                gS = (R[a] * gM[c] + R[3 + a] * gM[3 + c]) + R[6 + a] * gM[6 + c]
                gs += gS * Rq[3 * a + c]
                gR[3 * a + c] = gS * s[c]
            g_scales[i, c] = gs
        gqx = 2.0 * (qy * (gR[1] + gR[3]) + qz * (gR[2] + gR[6]) + qw * (gR[7] - gR[5])) - 4.0 * qx * (gR[4] + gR[8])
        gqy = 2.0 * (qx * (gR[1] + gR[3]) + qw * (gR[2] - gR[6]) + qz * (gR[5] + gR[7])) - 4.0 * qy * (gR[0] + gR[8])
        gqz = 2.0 * (qw * (gR[3] - gR[1]) + qx * (gR[2] + gR[6]) + qy * (gR[5] + gR[7])) - 4.0 * qz * (gR[0] + gR[4])
        gqw = 2.0 * (qz * (gR[3] - gR[1]) + qy * (gR[2] - gR[6]) + qx * (gR[7] - gR[5]))
        if n > eps:
            dot = qx * gqx + qy * gqy + qz * gqz + qw * gqw
            g_quats[i, 0] = (gqx - qx * dot) / n
            g_quats[i, 1] = (gqy - qy * dot) / n
            g_quats[i, 2] = (gqz - qz * dot) / n
            g_quats[i, 3] = (gqw - qw * dot) / n
        else:
            g_quats[i, 0], g_quats[i, 1], g_quats[i, 2], g_quats[i, 3] = gqx / eps, gqy / eps, gqz / eps, gqw / eps
        # J: jx = fx / z, jxz = fx tx / z^2 (tx = z clamp(x / z)), and the same in y
        gtx, gty = gjxz * fx * iz * iz, gjyz * fy * iz * iz
        gz = g_z - (gjx * fx + gjy * fy) * iz * iz - 2.0 * (gjxz * fx * tx + gjyz * fy * ty) * iz * iz * iz
        gz += gtx * uc + gty * vc
        gx = gy = 0.0
        if in_u:
            gx += gtx
            gz -= gtx * u
        if in_v:
            gy += gty
            gz -= gty * v
        # mu = f x / z + c
        gx += g_u * fx * iz
        gy += g_v * fy * iz
        gz -= (g_u * fx * x + g_v * fy * y) * iz * iz
        for a in range(3):
            g_means[i, a] = (R[a] * gx + R[3 + a] * gy) + R[6 + a] * gz


def _view_arrays(means: Tensor, scales: Tensor, T_cam_world: Tensor, cc: list[float]):
    """(means, scales, rw [12], cc) as contiguous arrays of the render dtype for the projection loops."""
    np_dt = np.float32 if means.dtype == torch.float32 else np.float64
    T = T_cam_world.detach().to(means.dtype)
    rw = np.concatenate([T[:3, :3].reshape(-1).numpy(), T[:3, 3].numpy()]).astype(np_dt)
    return (np.ascontiguousarray(means.detach().numpy()), np.ascontiguousarray(scales.detach().numpy()), rw,
            np.asarray(cc, dtype=np_dt))


def cull(means: Tensor, scales: Tensor, T_cam_world: Tensor, cc: list[float]) -> Tensor:
    """[n] int64 ascending: the Gaussians (means [N, 3], scales [N, 3]) that ``_project``'s culling keeps
    (``cc``: ``rasterize._cull_constants``), in one loop over the map."""
    m, s, rw, cca = _view_arrays(means, scales, T_cam_world, cc)
    idx = np.empty(m.shape[0], dtype=np.int64)
    n = _cull(m, s, rw, cca, idx)
    return torch.from_numpy(idx[:n].copy())


def density(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, T_cam_world: Tensor, cc: list[float],
            pc: list[float], width: int, height: int) -> Tensor:
    """[(H + 1) * (W + 1)] float64: ``footprint_density``'s difference array of the footprint boxes, in one loop."""
    m, s, rw, cca = _view_arrays(means, scales, T_cam_world, cc)
    diff = np.zeros((height + 1) * (width + 1))
    _density(m, np.ascontiguousarray(quats.detach().numpy()), s, np.ascontiguousarray(opacities.detach().numpy()),
             rw, cca, np.asarray(pc, dtype=cca.dtype), int(width), int(height), diff)
    return torch.from_numpy(diff)


class _ProjectRows(torch.autograd.Function):
    """(z, mu_u, mu_v, cov_a, cov_b, cov_c) [n] of the Gaussians ``idx``: numba forward and backward."""

    @staticmethod
    def forward(ctx, means, quats, scales, aux: dict):  # noqa: D102
        m, s, rw, _ = _view_arrays(means, scales, aux["T"], [])
        q = np.ascontiguousarray(quats.detach().numpy())
        pc = np.asarray(aux["pc"], dtype=m.dtype)
        idx = aux["idx"]
        outs = [np.empty(idx.shape[0], dtype=m.dtype) for _ in range(6)]
        _project_rows(m, q, s, rw, pc, idx, *outs)
        ctx.state = (m, q, s, rw, pc, idx)
        return tuple(torch.from_numpy(o) for o in outs)

    @staticmethod
    def backward(ctx, *grads):  # noqa: D102
        m, q, s, rw, pc, idx = ctx.state
        g = np.zeros((6, idx.shape[0]))
        for k, gk in enumerate(grads):
            if gk is not None:
                g[k] = gk.detach().numpy()
        g_means, g_quats, g_scales = np.zeros_like(m), np.zeros_like(q), np.zeros_like(s)
        # Only the rows with a non-zero output gradient (in a window most culled Gaussians are behind
        # terminated pixels or outside it): the chain rule of a zero gradient is zero, which the
        # zeroed outputs already hold (+0.0 where the kernel's products of zeros could give -0.0).
        live = np.flatnonzero((g != 0.0).any(axis=0))  # (a NaN gradient is kept, as before)
        if live.shape[0] < idx.shape[0]:
            idx, g = idx[live], np.ascontiguousarray(g[:, live])
        _project_rows_backward(m, q, s, rw, pc, idx, g, g_means, g_quats, g_scales)
        return torch.from_numpy(g_means), torch.from_numpy(g_quats), torch.from_numpy(g_scales), None


def project(means: Tensor, quats: Tensor, scales: Tensor, T_cam_world: Tensor, cc: list[float], pc: list[float],
            ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]:
    """``_project``'s culling and projection: (idx [n] int64, z, mu_u, mu_v, cov_a, cov_b, cov_c [n]).

    The culled Gaussians as :func:`cull` finds them; their projection with ``_project``'s
    entry-by-entry formulas (the same values), differentiable w.r.t. means [N, 3], quats [N, 4] and
    scales [N, 3] by a numba backward (float64; the gradient rows of the Gaussians not culled are 0).
    ``cc``, ``pc``: ``rasterize._cull_constants`` and ``rasterize._projection_constants``.
    """
    idx = cull(means, scales, T_cam_world, cc)
    aux = {"T": T_cam_world, "pc": pc, "idx": idx.numpy()}
    return (idx, *_ProjectRows.apply(means, quats, scales, aux))
