"""The compositing kernels of issue #22's second step against the ones they replaced, bit for bit.

``rasterize_cpu._forward`` now skips a row's terminated pixels by a skip list and records the
pairs it composites, and ``_backward`` walks those pairs in reverse instead of enumerating every
footprint's pixels again (and re-evaluating their exp). ``_ref_forward``, ``_ref_backward`` and
``_RefComposite`` below are the replaced code, copied verbatim (only renamed, and not cached); each
test renders the same inputs through ``rasterize`` with the shipped ``_Composite`` and with the
reference in its place and asks for the same bits (``torch.equal``) of every image, the visible set,
the pair counts and every parameter gradient. Inputs the code did not make: maps a mapper spawned
from simulator scans of S4 (``splatblox_ros.sim``) from the frames' camera poses, the benchmark's
100k-Gaussian map, and random Gaussians with opaque stacks that terminate pixels early, in float32
and float64, full views and windows, opacities in the cost or not.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from splatblox_ros.benchmarks.gsplat import _camera_and_cost, _filled_mapper, _T_odom_cam
from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig, RasterSettings, rasterize
from splatblox_ros.core.gsplat.keyframes import render_intrinsics
from splatblox_ros.core.transforms import invert
from test.core.gsplat.synthetic import random_gaussians, s4_frames

pytest.importorskip("numba")
from numba import njit  # noqa: E402

from splatblox_ros.core.gsplat import rasterize_cpu  # noqa: E402
from splatblox_ros.core.gsplat.rasterize_cpu import _row_span  # noqa: E402

F32, F64 = torch.float32, torch.float64


# ------------------------------------------------------------------ the replaced code (verbatim)
@njit(cache=False, nogil=True)
def _ref_forward(mu_u, mu_v, con_a, con_b, con_c, log_op, r2, row0, row1, cost, z, coords, W, H,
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


@njit(cache=False, nogil=True)
def _ref_backward(mu_u, mu_v, con_a, con_b, con_c, log_op, r2, row0, row1, cost, z, coords, W, H,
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


class _RefComposite(torch.autograd.Function):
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
        n_pairs, n_cand = _ref_forward(*arrays, W, H, *consts, float(s.min_transmittance), half_c, zero,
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
        _ref_backward(*arrays, W, H, *consts, half_c, zero, op_np, trans.copy(), n_end, opacity_in_cost,
                  flat(g_cost), flat(g_cost_alpha), flat(g_alpha), flat(g_depth), grads)
        out = torch.from_numpy(grads.astype(dt))
        return (*out.unbind(0), None)


# ------------------------------------------------------------------ inputs
@pytest.fixture(scope="module")
def sim_mapper():
    """A mapper with four S4 frames integrated (the shipped spawn) and the frames."""
    frames = s4_frames(4, seed=11)
    m = GaussianMapper(GSplatConfig(max_gaussians=8000, spawn_resolution=0.1))
    for k, (pts, cost, cam, T) in enumerate(frames):
        m.integrate(pts, k, cost, cam, T)
    return m, frames


def _loss(out, seed: int):
    """A random weighting of all four images (so every image gradient of the backward is non-zero)."""
    g = torch.Generator().manual_seed(seed)
    shape, dt = out.cost.shape, out.cost.dtype
    w = [torch.rand(shape, generator=g, dtype=dt) - 0.3 for _ in range(4)]
    return (w[0] * out.cost).sum() + (w[1] * out.alpha).sum() + (w[2] * out.depth).sum() + (w[3] * out.cost_alpha).sum()


def _render(monkeypatch, composite_cls, leaves, T, intr, settings, window, opacity_in_cost, seed, transforms=True):
    """(RenderOutput, gradients of ``leaves``) with ``composite_cls`` as ``rasterize_cpu._Composite``."""
    with monkeypatch.context() as mp:
        mp.setattr(rasterize_cpu, "_Composite", composite_cls)
        prm = [p.detach().clone().requires_grad_(True) for p in leaves]
        if transforms:  # the mapper's parameters (log-scales, opacity logits) through the transforms it renders with
            args = (prm[0], prm[1], prm[2].exp(), torch.sigmoid(prm[3]), prm[4])
        else:
            args = tuple(prm)
        out = rasterize(*args, T, intr, dataclasses.replace(settings, rasterizer="numba"), window,
                        opacity_in_cost=opacity_in_cost)
        _loss(out, seed).backward()
        return out, [p.grad for p in prm]


def _assert_same(monkeypatch, leaves, T, intr, settings, window=None, opacity_in_cost=False, seed=0, transforms=True,
                 min_pairs=1):
    new, g_new = _render(monkeypatch, rasterize_cpu._Composite, leaves, T, intr, settings, window, opacity_in_cost, seed,
                         transforms)
    ref, g_ref = _render(monkeypatch, _RefComposite, leaves, T, intr, settings, window, opacity_in_cost, seed, transforms)
    assert ref.n_pairs >= min_pairs
    assert (new.n_pairs, new.n_candidates) == (ref.n_pairs, ref.n_candidates)
    assert torch.equal(new.visible, ref.visible)
    for name in ("cost", "alpha", "cost_alpha", "depth"):
        assert torch.equal(getattr(new, name), getattr(ref, name)), name
    for k, (a, b) in enumerate(zip(g_new, g_ref)):
        assert b is not None and float(b.abs().max()) > 0, k
        assert torch.equal(a, b), k


# ------------------------------------------------------------------ equivalence
@pytest.mark.parametrize("window", [None, (40, 30, 80, 60), (0, 70, 57, 50)])
@pytest.mark.parametrize("opacity_in_cost", [False, True])
def test_sim_map_renders_and_gradients_bit_for_bit(one_thread, monkeypatch, sim_mapper, window, opacity_in_cost):
    m, frames = sim_mapper
    g = m.map
    intr = render_intrinsics(frames[0][2], m.cfg.render_width, m.cfg.render_height)
    for k, (_, _, _, T_odom_cam) in enumerate(frames):
        T = torch.from_numpy(invert(T_odom_cam).astype(np.float32))
        _assert_same(monkeypatch, [g.means, g.quats, g.log_scales, g.opacity_logits, g.costs], T, intr, m.raster, window,
                     opacity_in_cost, seed=k, min_pairs=10_000)


def test_benchmark_map_bit_for_bit(one_thread, monkeypatch):
    """The benchmark's 100k-Gaussian ground map from its camera: the full 160 x 120 view."""
    m = _filled_mapper()
    g = m.map
    T = torch.from_numpy(invert(_T_odom_cam(0.0)).astype(np.float32))
    intr = render_intrinsics(_camera_and_cost()[0], 160, 120)
    _assert_same(monkeypatch, [g.means, g.quats, g.log_scales, g.opacity_logits, g.costs], T, intr, m.raster,
                 min_pairs=200_000)


@pytest.mark.parametrize("dtype", [F32, F64])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_gaussians_with_early_termination_bit_for_bit(one_thread, monkeypatch, dtype, seed):
    params = random_gaussians(300, seed, dtype, stack=40)
    intr = (60.0, 60.0, 31.5, 23.5)
    for s in (RasterSettings(64, 48), RasterSettings(64, 48, min_alpha=0.0), RasterSettings(64, 48, max_alpha=0.6),
              RasterSettings(64, 48, sigma_cutoff=4.0, screen_dilation=0.0, min_transmittance=1e-2)):
        _assert_same(monkeypatch, params, np.eye(4), intr, s, opacity_in_cost=bool(seed % 2), seed=seed,
                     transforms=False, min_pairs=1000)
    _assert_same(monkeypatch, params, np.eye(4), intr, RasterSettings(64, 48), (10, 5, 33, 30), seed=seed,
                 transforms=False)


def test_pair_buffer_growth_and_repeated_backward(one_thread, monkeypatch):
    """A render with more pairs than the buffers hold runs its forward again with room for them (the same
    bits), and the capacity grows; a graph kept for a second backward gives the same gradients twice."""
    params = random_gaussians(300, 4, F32, stack=40)
    monkeypatch.setattr(rasterize_cpu, "_PAIR_CAPACITY", [64])
    _assert_same(monkeypatch, params, np.eye(4), (60.0, 60.0, 31.5, 23.5), RasterSettings(64, 48), transforms=False,
                 min_pairs=1000)
    assert rasterize_cpu._PAIR_CAPACITY[0] > 1000
    prm = [p.detach().clone().requires_grad_(True) for p in params]
    out = rasterize(*prm, np.eye(4), (60.0, 60.0, 31.5, 23.5), RasterSettings(64, 48, rasterizer="numba"))
    loss = _loss(out, 0)
    first = torch.autograd.grad(loss, prm, retain_graph=True)
    second = torch.autograd.grad(loss, prm)
    assert all(torch.equal(a, b) for a, b in zip(first, second))


def test_plain_renders_record_nothing(one_thread, monkeypatch):
    """Without gradients no pair is recorded (and the images are the reference's)."""
    params = random_gaussians(300, 5, F32, stack=40)
    calls = []
    run = rasterize_cpu._run_forward

    def spy(*a):
        calls.append(a[-1])
        return run(*a)

    monkeypatch.setattr(rasterize_cpu, "_run_forward", spy)
    with torch.no_grad():
        new = rasterize(*params, np.eye(4), (60.0, 60.0, 31.5, 23.5), RasterSettings(64, 48, rasterizer="numba"))
        monkeypatch.setattr(rasterize_cpu, "_Composite", _RefComposite)
        ref = rasterize(*params, np.eye(4), (60.0, 60.0, 31.5, 23.5), RasterSettings(64, 48, rasterizer="numba"))
    assert calls == [False]
    for name in ("cost", "alpha", "cost_alpha", "depth"):
        assert torch.equal(getattr(new, name), getattr(ref, name)), name
