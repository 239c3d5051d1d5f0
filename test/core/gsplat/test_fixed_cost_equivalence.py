"""Issue #22: the optimisation's per-render fixed costs cut without changing a bit.

- ``loss._blur_matrix`` keeps the SSIM window matrices per size, dtype and device instead of
  building them on every call: ``ssim_map`` and ``cost_loss`` values and gradients equal those with
  the matrices made afresh (``_ref_blur_matrix``, the replaced code verbatim), on renders of a map
  spawned from simulator scans (S4, ``splatblox_ros.sim``) at the optimisation's window sizes and on
  random images, float32 and float64.
- ``rasterize_cpu._ProjectRows.backward`` runs the projection's backward kernel on the rows with a
  non-zero output gradient only (in a window most culled Gaussians get none): every parameter
  gradient equals the replaced code's (``_RefProjectRows``, verbatim) in value (``torch.equal``) and
  bit for bit wherever it is non-zero; a zero is +0.0 where the kernel's products of zeros could
  give -0.0 (the only difference; Adam steps and the map come out the same, as the mapper tests
  check).
- ``GaussianMapper._choose_window`` reads the summed-area table through numpy instead of tensor
  indexing: the same window and pairs as the replaced code (``_ref_choose_window``, verbatim) for
  the same random draws, on the work tables of the simulator keyframes.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import splatblox_ros.core.gsplat.loss as loss_mod
from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig
from splatblox_ros.core.gsplat.loss import SSIM_SIGMA, SSIM_WINDOW, cost_loss, ssim_map
from test.core.gsplat.synthetic import s4_frames

pytest.importorskip("numba")
from splatblox_ros.core.gsplat import rasterize, rasterize_cpu  # noqa: E402
from splatblox_ros.core.gsplat.rasterize_cpu import _project_rows, _project_rows_backward, _view_arrays  # noqa: E402


# ------------------------------------------------------------------ the replaced code (verbatim)
def _ref_blur_matrix(n: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """[n, n] banded matrix of the normalised Gaussian window with zero padding ('same' size)."""
    x = torch.arange(SSIM_WINDOW, dtype=dtype, device=device) - (SSIM_WINDOW - 1) / 2
    k = torch.exp(-0.5 * (x / SSIM_SIGMA) ** 2)
    k = k / k.sum()
    i = torch.arange(n, device=device)
    d = i[None, :] - i[:, None] + SSIM_WINDOW // 2  # tap index of column j for output row i
    inside = (d >= 0) & (d < SSIM_WINDOW)
    return torch.where(inside, k[d.clamp(0, SSIM_WINDOW - 1)], torch.zeros((), dtype=dtype, device=device))


def _ref_choose_window(self, table, allowance: float, smallest_only: bool = False):
    W, H = self.cfg.render_width, self.cfg.render_height
    sat, centres = table
    if centres.numel() == 0:
        return None
    c = int(centres[int(self._rng.integers(centres.numel()))])
    cu, cv = c % W, c // W
    sizes = self._window_sizes()
    for w, h in sizes[-1:] if smallest_only else sizes:
        u0 = int(np.clip(cu - w // 2, 0, W - w))
        v0 = int(np.clip(cv - h // 2, 0, H - h))
        pairs = float(sat[v0 + h, u0 + w] - sat[v0, u0 + w] - sat[v0 + h, u0] + sat[v0, u0])
        if pairs <= allowance:
            return (None if (w, h) == (W, H) else (u0, v0, w, h)), pairs
    return None


class _RefProjectRows(torch.autograd.Function):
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
        _project_rows_backward(m, q, s, rw, pc, idx, g, g_means, g_quats, g_scales)
        return torch.from_numpy(g_means), torch.from_numpy(g_quats), torch.from_numpy(g_scales), None


# ------------------------------------------------------------------ inputs
@pytest.fixture(scope="module")
def sim_mapper():
    frames = s4_frames(4, seed=5)
    m = GaussianMapper(GSplatConfig(max_gaussians=8000, spawn_resolution=0.1))
    for k, (pts, cost, cam, T) in enumerate(frames):
        m.integrate(pts, k, cost, cam, T)
    assert len(m.keyframes) >= 2
    return m


def _loss_and_grads(rendered, target, valid, alpha):
    r = rendered.detach().clone().requires_grad_(True)
    a = alpha.detach().clone().requires_grad_(True)
    loss, l1, ssim = cost_loss(r, target, valid, a)
    loss.backward()
    return (loss.detach(), l1.detach(), ssim.detach()), (r.grad, a.grad)


def _both(monkeypatch, fn):
    """fn() with the shipped (cached) blur matrices, twice (the second from the cache), and with the reference."""
    loss_mod._BLUR_CACHE.clear()
    first, second = fn(), fn()
    with monkeypatch.context() as mp:
        mp.setattr(loss_mod, "_blur_matrix", _ref_blur_matrix)
        ref = fn()
    return first, second, ref


def _assert_equal(a, b):
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, b)
    else:
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _assert_equal(x, y)


# ------------------------------------------------------------------ equivalence
def test_cost_loss_on_sim_renders_bit_for_bit(one_thread, monkeypatch, sim_mapper):
    m = sim_mapper
    sizes = m._window_sizes()
    n_with_grad = 0
    for kf in m.keyframes:
        for w, h in sizes + [sizes[0], (37, 23)]:  # the optimisation's windows (one again), and another size
            u0, v0 = (m.cfg.render_width - w) // 2, (m.cfg.render_height - h) // 2
            window = None if (w, h) == sizes[0] else (u0, v0, w, h)
            with torch.no_grad():
                out = m._render(kf.T_cam_odom, kf.intrinsics, window)
            crop = (slice(v0, v0 + h), slice(u0, u0 + w)) if window else (slice(None), slice(None))
            target, valid = kf.target[crop], kf.valid[crop]
            first, second, ref = _both(monkeypatch, lambda o=out, t=target, v=valid: _loss_and_grads(o.cost, t, v, o.alpha))
            n_with_grad += int(float(ref[1][0].abs().max()) > 0)
            _assert_equal(first, ref)
            _assert_equal(second, ref)
    assert n_with_grad > len(m.keyframes) * len(sizes) // 2


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_ssim_map_random_images_bit_for_bit(monkeypatch, dtype):
    g = torch.Generator().manual_seed(3)
    for h, w in [(120, 160), (16, 16), (85, 113), (120, 160), (7, 30)]:
        img = torch.rand(h, w, generator=g, dtype=dtype)
        ref_img = torch.rand(h, w, generator=g, dtype=dtype)

        def run(img=img, ref_img=ref_img):
            x = img.clone().requires_grad_(True)
            s = ssim_map(x, ref_img)
            (s * ref_img).sum().backward()
            return s.detach(), x.grad

        first, second, ref = _both(monkeypatch, run)
        _assert_equal(first, ref)
        _assert_equal(second, ref)
    for G in loss_mod._BLUR_CACHE.values():  # nothing wrote into the kept matrices
        assert not G.requires_grad
        assert torch.equal(G, _ref_blur_matrix(G.shape[0], G.dtype, G.device))


def test_choose_window_unchanged(one_thread, sim_mapper):
    m = sim_mapper
    for kf in m.keyframes:
        table = m._work_table(kf)
        full = float(table[0][-1, -1])
        assert full > 0
        for allowance in [-1.0, 0.0, 1.0, 0.01 * full, 0.1 * full, 0.3 * full, full, float("inf")]:
            for smallest_only in (False, True):
                state = m._rng.bit_generator.state
                new = m._choose_window(table, allowance, smallest_only)
                after = m._rng.bit_generator.state
                m._rng.bit_generator.state = state
                ref = _ref_choose_window(m, table, allowance, smallest_only)
                assert new == ref
                assert m._rng.bit_generator.state == after
    empty = (torch.zeros(m.cfg.render_height + 1, m.cfg.render_width + 1, dtype=torch.float64),
             torch.zeros(0, dtype=torch.int64))
    assert m._choose_window(empty, float("inf")) is None


def _param_grads(m, kf, window, opacity_in_cost):
    g = m.map
    prm = [p.detach().clone().requires_grad_(True) for p in (g.means, g.quats, g.log_scales, g.opacity_logits, g.costs)]
    out = rasterize(prm[0], prm[1], prm[2].exp(), torch.sigmoid(prm[3]), prm[4], kf.T_cam_odom, kf.intrinsics, m.raster,
                    window, opacity_in_cost=opacity_in_cost)
    crop = (slice(None), slice(None)) if window is None else (slice(window[1], window[1] + window[3]),
                                                              slice(window[0], window[0] + window[2]))
    loss, *_ = m._loss(out, kf.target[crop], kf.valid[crop], kf.support[crop])
    (loss + 0.01 * out.depth.mean()).backward()
    return [p.grad for p in prm]


@pytest.mark.parametrize("window", [None, (60, 45, 40, 30), (0, 0, 57, 42), (70, 52, 21, 16)])
@pytest.mark.parametrize("opacity_in_cost", [False, True])
def test_projection_backward_on_live_rows_only(one_thread, monkeypatch, sim_mapper, window, opacity_in_cost):
    m = sim_mapper
    n_live = 0
    for kf in m.keyframes:
        new = _param_grads(m, kf, window, opacity_in_cost)
        with monkeypatch.context() as mp:
            mp.setattr(rasterize_cpu, "_ProjectRows", _RefProjectRows)
            ref = _param_grads(m, kf, window, opacity_in_cost)
        n_live += all(float(b.abs().max()) > 0 for b in ref)
        for a, b in zip(new, ref):
            assert torch.equal(a, b)  # the same values
            ai, bi = a.view(torch.int32), b.view(torch.int32)
            assert bool(((ai == bi) | (b == 0)).all())  # the same bits wherever non-zero
            assert bool((ai[a == 0] == 0).all())  # zeros are +0.0
    assert n_live >= 2  # views with gradients to every parameter
