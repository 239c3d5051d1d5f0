"""Rasterizer: analytic single Gaussian, fast vs dense reference, gradients vs finite differences, depth order."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from splatblox_ros.core.gsplat import RasterSettings, rasterize, rasterize_reference
from splatblox_ros.core.gsplat.rasterize import footprint_density
from test.core.gsplat.synthetic import random_gaussians

F64 = torch.float64


def _identity_quats(n: int) -> torch.Tensor:
    return torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=F64).repeat(n, 1)


def _random_scene(n: int, seed: int, dtype=F64):
    return random_gaussians(n, seed, dtype)


@pytest.mark.parametrize("dilation", [0.0, 0.3])
def test_single_isotropic_gaussian_is_the_analytic_2d_gaussian(dilation):
    fx = fy = 40.0
    W, H = 41, 31
    cx, cy = 20.0, 15.0  # the mean projects onto a pixel centre
    s, z, o, c = 0.2, 4.0, 0.7, 0.6
    settings = RasterSettings(W, H, screen_dilation=dilation, min_alpha=0.0, min_transmittance=0.0, sigma_cutoff=4.0)
    out = rasterize(
        torch.tensor([[0.0, 0.0, z]], dtype=F64), _identity_quats(1), torch.full((1, 3), s, dtype=F64),
        torch.tensor([o], dtype=F64), torch.tensor([c], dtype=F64), np.eye(4), (fx, fy, cx, cy), settings,
    )
    sigma2 = (fx * s / z) ** 2 + dilation  # px^2, = 4 + dilation
    img = out.cost.numpy()
    # Peak within 1 %.
    assert img[15, 20] == pytest.approx(c * o, rel=0.01)
    assert out.alpha.numpy()[15, 20] == pytest.approx(o, rel=0.01)
    # Width within 1 %: the falloff along both axes gives back sigma.
    for d in (1, 2, 3):
        for val in (img[15, 20 + d], img[15 + d, 20], img[15, 20 - d]):
            sigma_est = math.sqrt(-(d * d) / (2 * math.log(val / img[15, 20])))
            assert sigma_est == pytest.approx(math.sqrt(sigma2), rel=0.01)
    # The whole image inside the cutoff is the analytic Gaussian.
    v, u = np.mgrid[0:H, 0:W]
    r2 = (u - cx) ** 2 + (v - cy) ** 2
    analytic = c * o * np.exp(-0.5 * r2 / sigma2)
    inside = r2 <= 16 * sigma2
    np.testing.assert_allclose(img[inside], analytic[inside], rtol=1e-9, atol=1e-12)
    assert np.all(img[~inside] == 0)
    # Depth is accumulated: depth / alpha is the Gaussian's depth.
    np.testing.assert_allclose((out.depth / out.alpha).numpy()[inside], z, rtol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_rasterizer_matches_dense_reference(seed):
    means, quats, scales, opac, costs = _random_scene(80, seed)
    settings = RasterSettings(36, 27)
    intr = (22.0, 21.0, 17.3, 13.1)
    T = np.eye(4)
    T[:3, 3] = [0.1, -0.2, 0.3]
    a = rasterize(means, quats, scales, opac, costs, T, intr, settings)
    b = rasterize_reference(means, quats, scales, opac, costs, T, intr, settings)
    for name in ("cost", "alpha", "depth"):
        np.testing.assert_allclose(getattr(a, name).numpy(), getattr(b, name).numpy(), rtol=1e-9, atol=1e-11)
    assert torch.equal(a.visible, b.visible)
    assert a.n_pairs == b.n_pairs > 0
    assert float(a.alpha.max()) > 0.5  # the scene is not trivially empty


def test_fast_and_reference_gradients_agree():
    params = [p.requires_grad_(True) for p in _random_scene(40, 7)]
    settings = RasterSettings(24, 18)
    intr = (15.0, 15.0, 11.5, 8.5)
    w = torch.rand(3, 18, 24, generator=torch.Generator().manual_seed(3), dtype=F64)

    def grads(fn):
        out = fn(*params, np.eye(4), intr, settings)
        loss = (w[0] * out.cost).sum() + (w[1] * out.alpha).sum() + (w[2] * out.depth).sum()
        return torch.autograd.grad(loss, params)

    for ga, gb in zip(grads(rasterize), grads(rasterize_reference)):
        np.testing.assert_allclose(ga.numpy(), gb.numpy(), rtol=1e-7, atol=1e-9)


def test_opacity_out_of_the_cost_image_keeps_values_and_other_gradients():
    """``opacity_in_cost=False`` (what the optimisation renders): same images; the cost image and its
    alpha give the opacities no gradient and the other parameters the same one; alpha keeps its."""
    params = [p.requires_grad_(True) for p in _random_scene(40, 11)]
    settings = RasterSettings(24, 18)
    intr = (15.0, 15.0, 11.5, 8.5)
    w = torch.rand(2, 18, 24, generator=torch.Generator().manual_seed(4), dtype=F64)
    full = rasterize(*params, np.eye(4), intr, settings)
    cut = rasterize(*params, np.eye(4), intr, settings, opacity_in_cost=False)
    for a, b in ((full.cost, cut.cost), (full.alpha, cut.alpha), (full.alpha, cut.cost_alpha)):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
    g_full = torch.autograd.grad((w[0] * full.cost).sum(), params)
    g_cut = torch.autograd.grad((w[0] * cut.cost).sum() + (w[1] * cut.cost_alpha).sum(), params, retain_graph=True,
                                allow_unused=True)
    assert float(g_full[3].abs().max()) > 1e-3  # the premise: the full cost image moves opacities
    assert g_cut[3] is None or float(g_cut[3].abs().max()) == 0.0
    g_cost = torch.autograd.grad((w[0] * cut.cost).sum(), [params[k] for k in (0, 1, 2, 4)], retain_graph=True)
    for ga, gb in zip(g_cost, (g_full[0], g_full[1], g_full[2], g_full[4])):  # means, quats, scales, costs
        np.testing.assert_allclose(ga.numpy(), gb.numpy(), rtol=1e-9, atol=1e-12)
    g_alpha = torch.autograd.grad((w[1] * cut.alpha).sum(), params[3])[0]
    assert float(g_alpha.min()) >= 0.0 and float(g_alpha.max()) > 1e-3  # alpha only grows with an opacity


def test_gradients_match_finite_differences():
    """Gradients w.r.t. means, log-scales, rotations, opacity logits and costs on a tiny scene."""
    means = torch.tensor([[0.1, -0.05, 2.0], [-0.15, 0.1, 2.6], [0.2, 0.15, 3.1]], dtype=F64)
    quats = torch.tensor([[0.1, 0.2, -0.1, 0.95], [0.3, -0.1, 0.2, 0.9], [-0.2, 0.1, 0.4, 0.85]], dtype=F64)
    log_scales = torch.log(torch.tensor([[0.15, 0.1, 0.05], [0.2, 0.12, 0.08], [0.1, 0.18, 0.1]], dtype=F64))
    logits = torch.tensor([0.5, 1.0, 0.2], dtype=F64)
    costs = torch.tensor([0.2, 0.9, 0.5], dtype=F64)
    settings = RasterSettings(12, 10, sigma_cutoff=5.0, min_alpha=1e-6)
    intr = (8.0, 8.0, 5.5, 4.5)

    def f(m, q, ls, lo, c):
        out = rasterize(m, q, ls.exp(), torch.sigmoid(lo), c, np.eye(4), intr, settings)
        return torch.cat([out.cost.reshape(-1), out.alpha.reshape(-1), out.depth.reshape(-1)])

    inputs = tuple(t.clone().requires_grad_(True) for t in (means, quats, log_scales, logits, costs))
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-6, rtol=1e-4)


def test_overlapping_gaussians_composite_in_depth_order():
    """Two Gaussians on the same ray: C = c_f a_f + c_b a_b (1 - a_f), and swapping depths changes it so."""
    intr = (20.0, 20.0, 10.0, 10.0)
    settings = RasterSettings(21, 21, min_transmittance=0.0)
    o1, o2, c1, c2 = 0.6, 0.8, 1.0, 0.2
    scales = torch.full((2, 3), 0.1, dtype=F64)
    args = (_identity_quats(2), scales, torch.tensor([o1, o2], dtype=F64), torch.tensor([c1, c2], dtype=F64))

    def centre(z1, z2):
        out = rasterize(torch.tensor([[0, 0, z1], [0, 0, z2]], dtype=F64), *args, np.eye(4), intr, settings)
        ref = rasterize_reference(torch.tensor([[0, 0, z1], [0, 0, z2]], dtype=F64), *args, np.eye(4), intr, settings)
        assert float(out.cost[10, 10]) == pytest.approx(float(ref.cost[10, 10]), rel=1e-12)
        return float(out.cost[10, 10]), float(out.alpha[10, 10]), float(out.depth[10, 10])

    c_a, a_a, d_a = centre(2.0, 3.0)  # Gaussian 1 in front
    c_b, a_b, d_b = centre(3.0, 2.0)  # Gaussian 2 in front
    assert c_a == pytest.approx(c1 * o1 + c2 * o2 * (1 - o1), rel=1e-9)
    assert c_b == pytest.approx(c2 * o2 + c1 * o1 * (1 - o2), rel=1e-9)
    assert abs(c_a - c_b) > 0.1
    # Accumulated alpha does not depend on the order; depth does.
    assert a_a == pytest.approx(a_b, rel=1e-12) == pytest.approx(1 - (1 - o1) * (1 - o2))
    assert d_a == pytest.approx(2.0 * o1 + 3.0 * o2 * (1 - o1), rel=1e-9)
    assert d_b == pytest.approx(2.0 * o2 + 3.0 * o1 * (1 - o2), rel=1e-9)


def test_early_termination_drops_gaussians_behind_an_opaque_front():
    intr = (20.0, 20.0, 10.0, 10.0)
    settings = RasterSettings(21, 21, min_transmittance=1e-3)
    n = 3
    means = torch.tensor([[0, 0, 2.0], [0, 0, 2.5], [0, 0, 3.0]], dtype=F64)
    out = rasterize(
        means, _identity_quats(n), torch.full((n, 3), 0.1, dtype=F64), torch.full((n,), 0.999, dtype=F64),
        torch.tensor([0.5, 1.0, 1.0], dtype=F64), np.eye(4), intr, settings,
    )
    # alpha clamps to 0.99; after the first Gaussian T = 0.01; the second would take it to 1e-4 < 1e-3: stop.
    assert float(out.cost[10, 10]) == pytest.approx(0.5 * 0.99, rel=1e-9)
    assert float(out.alpha[10, 10]) == pytest.approx(0.99, rel=1e-9)


def test_gaussians_behind_or_outside_the_camera_render_nothing():
    settings = RasterSettings(16, 12)
    means = torch.tensor([[0.0, 0.0, -2.0], [50.0, 0.0, 2.0], [0.0, 0.0, 0.05]], dtype=F64)
    out = rasterize(
        means, _identity_quats(3), torch.full((3, 3), 0.1, dtype=F64), torch.full((3,), 0.9, dtype=F64),
        torch.ones(3, dtype=F64), np.eye(4), (10.0, 10.0, 7.5, 5.5), settings,
    )
    assert float(out.alpha.abs().sum()) == 0.0
    assert not out.visible.any()
    empty = rasterize(*(t[:0] for t in _random_scene(1, 0)), np.eye(4), (10.0, 10.0, 7.5, 5.5), settings)
    assert empty.cost.shape == (12, 16) and float(empty.cost.sum()) == 0.0


@pytest.mark.parametrize("window", [(5, 7, 20, 13), (0, 0, 36, 4), (30, 20, 6, 7), (17, 11, 1, 1)])
def test_a_window_renders_exactly_its_crop_of_the_full_view(window):
    """Values, gradients and the visible set of a window equal the full rendering's crop (the optimiser
    renders windows of keyframe views when a full view does not fit its time budget)."""
    params = [p.requires_grad_(True) for p in _random_scene(120, 3)]
    settings = RasterSettings(36, 27)
    intr = (22.0, 21.0, 17.3, 13.1)
    T = np.eye(4)
    T[:3, 3] = [0.1, -0.2, 0.3]
    u0, v0, w, h = window
    full = rasterize(*params, T, intr, settings)
    win = rasterize(*params, T, intr, settings, window=window)
    assert win.cost.shape == (h, w)
    for name in ("cost", "alpha", "depth"):
        np.testing.assert_allclose(getattr(win, name).detach().numpy(),
                                   getattr(full, name).detach().numpy()[v0 : v0 + h, u0 : u0 + w], rtol=1e-9, atol=1e-11)
    crop = full.cost[v0 : v0 + h, u0 : u0 + w]
    weights = torch.rand(h, w, generator=torch.Generator().manual_seed(0), dtype=F64)
    g_full = torch.autograd.grad((crop * weights).sum(), params)
    g_win = torch.autograd.grad((win.cost * weights).sum(), params)
    for a, b in zip(g_full, g_win):
        np.testing.assert_allclose(b.numpy(), a.numpy(), rtol=1e-8, atol=1e-11)
    # Visible in the window = has a surviving pair there; a subset of the full view's.
    assert bool((win.visible <= full.visible).all()) and win.n_pairs <= full.n_pairs
    with pytest.raises(ValueError, match="window"):
        rasterize(*params, T, intr, settings, window=(30, 0, 10, 5))


def test_footprint_density_bounds_the_pairs_of_every_window():
    """The per-pixel count of footprint boxes: exactly one Gaussian's box, and over any window at least
    the pairs the rasterizer enumerates there (the optimiser's time prediction rests on it)."""
    settings = RasterSettings(41, 31, min_alpha=0.0, sigma_cutoff=3.0, screen_dilation=0.0)
    one = (torch.tensor([[0.0, 0.0, 4.0]], dtype=F64), _identity_quats(1), torch.full((1, 3), 0.2, dtype=F64),
           torch.tensor([0.7], dtype=F64))
    dens = footprint_density(*one, np.eye(4), (40.0, 40.0, 20.0, 15.0), settings).numpy()
    # sigma = 40 * 0.2 / 4 = 2 px, footprint radius 3 sigma = 6 px around (20, 15): box [14, 26] x [9, 21].
    expected = np.zeros((31, 41))
    expected[9:22, 14:27] = 1.0
    np.testing.assert_array_equal(dens, expected)
    scene = _random_scene(150, 5)
    settings = RasterSettings(36, 27)
    intr = (22.0, 21.0, 17.3, 13.1)
    dens = footprint_density(scene[0], scene[1], scene[2], scene[3], np.eye(4), intr, settings)
    full = rasterize(*scene, np.eye(4), intr, settings)
    # Boxes hold their ellipses: 4/pi of the area for axis-aligned ones, more for tilted elongated ones.
    assert full.n_candidates <= float(dens.sum()) <= 2.0 * full.n_candidates
    for u0, v0, w, h in [(0, 0, 36, 27), (3, 4, 10, 8), (20, 10, 16, 17), (35, 26, 1, 1)]:
        win = rasterize(*scene, np.eye(4), intr, settings, window=(u0, v0, w, h))
        assert win.n_candidates <= float(dens[v0 : v0 + h, u0 : u0 + w].sum())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_cuda_matches_cpu():
    scene = _random_scene(200, 4, dtype=torch.float32)
    settings = RasterSettings(64, 48)
    intr = (40.0, 40.0, 31.5, 23.5)
    a = rasterize(*scene, np.eye(4), intr, settings)
    b = rasterize(*(t.cuda() for t in scene), np.eye(4), intr, settings)
    np.testing.assert_allclose(a.cost.numpy(), b.cost.cpu().numpy(), atol=1e-4)
