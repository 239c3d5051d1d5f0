"""The numba compositing (rasterize_cpu.py) against the torch compositing of ``rasterize`` (issue #22).

Inputs the code did not make for itself: the Gaussians a mapper spawned from simulator scans of
scenario S4 (``splatblox_ros.sim``) seen from the simulator's camera poses, the benchmark's 100k
ground Gaussians (``benchmarks/gsplat.py``), and random Gaussians, with stacks of opaque ones that
terminate their pixels early. Same footprints, pixels and pairs (``n_pairs``, ``n_candidates`` and
``visible`` equal); images and gradients equal up to float rounding:

- images: the kernel takes exp from another library (1 ulp) and evaluates alpha from the
  scanline polynomial the torch path uses to select pairs (the torch path's differentiable pass
  re-evaluates it in the expanded form, another few ulps); the transmittance sums (float64) run
  per pixel here and as global cumulative sums there. Float32: |difference| <= 1e-5 for cost and
  alpha (in [0, 1]) and 1e-5 x the largest depth; float64: 1e-10.
- gradients: the torch path adds each Gaussian's per-pixel terms in float32 in pixel order
  (``index_add``), the kernel in float64 back to front, so the torch side carries float32
  accumulation error (relative ~1e-6 of the terms summed, which can cancel): per element
  |difference| <= 1e-4 |g| + 1e-5 max|g| of each parameter tensor in float32, 1e-9 in float64.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from splatblox_ros.benchmarks.gsplat import _camera_and_cost, _filled_mapper, _T_odom_cam
from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig, RasterSettings, rasterize
from splatblox_ros.core.gsplat.keyframes import make_keyframe, render_intrinsics
from splatblox_ros.core.gsplat.rasterize import _numba_kernels
from splatblox_ros.core.transforms import invert
from test.core.gsplat.synthetic import random_gaussians, s4_frames

pytest.importorskip("numba")

F32, F64 = torch.float32, torch.float64


# ------------------------------------------------------------------ inputs
@pytest.fixture(scope="module")
def sim_scene():
    """A mapper with four S4 frames integrated (the shipped spawn) and the frames' (camera, T_odom_cam)."""
    return s4_frames(4, seed=3)


def _sim_mapper(frames, **overrides) -> GaussianMapper:
    m = GaussianMapper(GSplatConfig(max_gaussians=8000, spawn_resolution=0.1, **overrides))
    for k, (pts, cost, cam, T) in enumerate(frames):
        m.integrate(pts, k, cost, cam, T)
    return m


def _loss(out, seed: int):
    """L1 of the cost to a random target, an alpha term, a depth term and the cost's alpha (all four outputs)."""
    g = torch.Generator().manual_seed(seed)
    shape = out.cost.shape
    dt = out.cost.dtype
    target = torch.rand(shape, generator=g, dtype=dt)
    return ((out.cost - target).abs().mean() + (out.alpha * torch.rand(shape, generator=g, dtype=dt)).mean()
            + 0.01 * out.depth.mean() - 0.3 * out.cost_alpha.mean())


def _render_both(params, T, intr, settings, window=None, opacity_in_cost=True, grad=True, seed=0):
    """{backend: (RenderOutput, gradients)} of the torch and the numba compositing on the same inputs."""
    res = {}
    for backend in ("torch", "numba"):
        s = dataclasses.replace(settings, rasterizer=backend)
        prm = [p.detach().clone().requires_grad_(grad) for p in params]
        out = rasterize(*prm, T, intr, s, window, opacity_in_cost=opacity_in_cost)
        grads = None
        if grad:
            _loss(out, seed).backward()
            grads = [p.grad for p in prm]
        res[backend] = (out, grads)
    return res


def _assert_match(res, dtype):
    (a, ga), (b, gb) = res["torch"], res["numba"]
    assert b.n_candidates == a.n_candidates
    assert b.n_pairs == a.n_pairs
    assert torch.equal(b.visible, a.visible)
    atol = 1e-5 if dtype == F32 else 1e-10
    for name in ("cost", "alpha", "cost_alpha", "depth"):
        x, y = getattr(a, name).detach(), getattr(b, name).detach()
        assert y.shape == x.shape and y.dtype == x.dtype
        scale = max(1.0, float(x.abs().max())) if name == "depth" else 1.0
        np.testing.assert_allclose(y.numpy(), x.numpy(), rtol=0, atol=atol * scale, err_msg=name)
    if ga is None:
        return
    rel, frac = (1e-4, 1e-5) if dtype == F32 else (1e-9, 1e-9)
    for name, x, y in zip(("means", "quats", "scales", "opacities", "costs"), ga, gb):
        assert y.dtype == x.dtype
        x, y = x.numpy(), y.numpy()
        assert np.abs(x).max() > 0, name
        np.testing.assert_allclose(y, x, rtol=rel, atol=frac * np.abs(x).max(), err_msg=name)


# ------------------------------------------------------------------ equivalence
@pytest.mark.parametrize("window", [None, (40, 30, 80, 60), (0, 70, 57, 50)])
@pytest.mark.parametrize("opacity_in_cost", [False, True])
def test_sim_map_images_and_gradients_match_torch(one_thread, sim_scene, window, opacity_in_cost):
    """The spawned S4 map from each frame's camera pose: pairs, images and parameter gradients."""
    m = _sim_mapper(sim_scene)
    g = m.map
    intr = render_intrinsics(sim_scene[0][2], m.cfg.render_width, m.cfg.render_height)
    settings = m.raster
    for k, (_, _, _, T_odom_cam) in enumerate(sim_scene):
        T = torch.from_numpy(invert(T_odom_cam).astype(np.float32))
        # The mapper's parameters (log-scales, opacity logits) through the same transforms it renders with.
        leaves = [g.means, g.quats, g.log_scales, g.opacity_logits, g.costs]
        res = {}
        for backend in ("torch", "numba"):
            prm = [p.detach().clone().requires_grad_(True) for p in leaves]
            out = rasterize(prm[0], prm[1], prm[2].exp(), torch.sigmoid(prm[3]), prm[4], T, intr,
                            dataclasses.replace(settings, rasterizer=backend), window, opacity_in_cost=opacity_in_cost)
            _loss(out, k).backward()
            res[backend] = (out, [p.grad for p in prm])
        assert res["torch"][0].n_pairs > 10_000
        _assert_match(res, F32)


def test_benchmark_map_matches_torch(one_thread):
    """The 100k ground Gaussians of the benchmark from its camera: the full 160 x 120 view, values and gradients."""
    m = _filled_mapper()
    g = m.map
    T = torch.from_numpy(invert(_T_odom_cam(0.0)).astype(np.float32))
    intr = render_intrinsics(_camera_and_cost()[0], 160, 120)
    res = _render_both([g.means, g.quats, g.scales, g.opacities, g.costs], T, intr, m.raster, opacity_in_cost=False)
    assert res["torch"][0].n_pairs > 200_000
    _assert_match(res, F32)


@pytest.mark.parametrize("dtype", [F32, F64])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_gaussians_with_early_termination_match_torch(one_thread, dtype, seed):
    """Random Gaussians and an opaque stack on the axis: the stack terminates its pixels (fewer pairs than
    without early termination)."""
    params = random_gaussians(300, seed, dtype, stack=40)
    intr = (60.0, 60.0, 31.5, 23.5)
    settings = RasterSettings(64, 48)
    T = np.eye(4)
    res = _render_both(params, T, intr, settings, opacity_in_cost=bool(seed % 2), seed=seed)
    _assert_match(res, dtype)
    no_stop = _render_both(params, T, intr, dataclasses.replace(settings, min_transmittance=0.0), grad=False)
    _assert_match(no_stop, dtype)
    assert no_stop["torch"][0].n_pairs > res["torch"][0].n_pairs + 1000  # early termination took effect
    # Plain renders (no gradients) too.
    _assert_match(_render_both(params, T, intr, settings, grad=False), dtype)


@pytest.mark.parametrize("dtype", [F32, F64])
def test_other_compositing_constants_match_torch(one_thread, dtype):
    """No min_alpha skip; a low max_alpha (most pairs clamped, where no gradient passes); a wider cutoff."""
    params = random_gaussians(120, 5, dtype, stack=10)
    intr = (60.0, 60.0, 31.5, 23.5)
    for s in (RasterSettings(64, 48, min_alpha=0.0), RasterSettings(64, 48, max_alpha=0.6),
              RasterSettings(64, 48, sigma_cutoff=4.0, screen_dilation=0.0, min_transmittance=1e-2)):
        _assert_match(_render_both(params, np.eye(4), intr, s), dtype)


def test_empty_renders_match_torch(one_thread):
    params = random_gaussians(120, 5, F64)
    intr = (60.0, 60.0, 31.5, 23.5)
    behind = np.diag([1.0, 1.0, -1.0, 1.0])  # every Gaussian behind the camera
    res = _render_both(params, behind, intr, RasterSettings(64, 48), grad=False)
    assert res["numba"][0].n_pairs == 0 and float(res["numba"][0].alpha.abs().max()) == 0.0
    _assert_match(res, F64)
    empty = [t[:0] for t in params]
    res = _render_both(empty, np.eye(4), intr, RasterSettings(64, 48), grad=False)
    assert res["numba"][0].n_pairs == 0
    _assert_match(res, F64)


def test_mapper_optimisation_gives_the_same_parameters(one_thread):
    """Three optimisation iterations (two keyframes each, the probe window first) of two copies of the
    benchmark's 100k-Gaussian map, one per compositing: the same windows, visible sets and losses, the
    same parameters up to float rounding.

    (The benchmark map, not the S4 one: its costs are random, so the L1 term is nowhere at its kink.
    The spawned S4 Gaussians carry their class's cost, which is the target's, so ``|cost / alpha -
    target|`` sits at 0 and float rounding picks the sign of its gradient, on either path.)
    """
    def mapper(backend: str) -> GaussianMapper:
        m = _filled_mapper(rasterizer=backend, max_iterations=3, keyframes_per_iteration=2)
        cam, cost = _camera_and_cost()
        for k, x in enumerate((0.0, 0.4, 0.8)):
            m.keyframes.append(make_keyframe(m._resampler(cost, cam), _T_odom_cam(x), render_intrinsics(cam, 160, 120),
                                             k, m.device))
        return m

    maps = {b: mapper(b) for b in ("torch", "numba")}
    assert maps["numba"].raster.rasterizer == "numba"
    stats = {b: m.optimise(budget_s=1e9) for b, m in maps.items()}
    assert stats["torch"].iterations == stats["numba"].iterations == 3
    assert stats["torch"].n_updated == stats["numba"].n_updated > 5000
    assert stats["torch"].pixels == stats["numba"].pixels
    np.testing.assert_allclose(stats["numba"].loss_first, stats["torch"].loss_first, rtol=1e-6)
    np.testing.assert_allclose(stats["numba"].loss_last, stats["torch"].loss_last, rtol=1e-6)
    before = _filled_mapper().map
    cfg = maps["torch"].cfg
    lrs = {"means": cfg.lr_means, "quats": cfg.lr_quats, "log_scales": cfg.lr_log_scales,
           "opacity_logits": cfg.lr_opacity, "costs": cfg.lr_cost}
    a, b = maps["torch"].map, maps["numba"].map
    for name, lr in lrs.items():
        x, y = getattr(a, name).detach().numpy(), getattr(b, name).detach().numpy()
        if name != "opacity_logits":  # (no coverage term without LiDAR support: the opacities stay)
            assert np.abs(x - getattr(before, name).detach().numpy()).max() > 0.5 * lr, name
        # Adam's steps are lr * m / (sqrt(v) + eps): a gradient that is ~0 up to rounding can get a step of
        # either sign, up to lr. So: all but 1e-4 of the entries within 1e-6, those within 2 lr per step.
        far = np.abs(y - x) > 1e-6 + 1e-5 * np.abs(x)
        assert far.mean() <= 1e-4, (name, int(far.sum()))
        assert np.abs(y - x).max() <= 3 * 2 * lr, name


# ------------------------------------------------------------------ dispatch
def test_dispatch_rule():
    cpu32, cpu64 = torch.zeros(1), torch.zeros(1, dtype=F64)
    assert _numba_kernels(RasterSettings(8, 8, rasterizer="auto"), cpu32) is not None
    assert _numba_kernels(RasterSettings(8, 8, rasterizer="numba"), cpu64) is not None
    assert _numba_kernels(RasterSettings(8, 8, rasterizer="torch"), cpu32) is None
    # Tensors on another device (CUDA; "meta" stands in for it here) never go to numba.
    assert _numba_kernels(RasterSettings(8, 8, rasterizer="numba"), torch.zeros(1, device="meta")) is None
    with pytest.raises(ValueError, match="rasterizer"):
        RasterSettings(8, 8, rasterizer="fast")
    with pytest.raises(ValueError, match="rasterizer"):
        GSplatConfig(rasterizer="numba ")
    assert GaussianMapper(GSplatConfig(rasterizer="torch")).raster.rasterizer == "torch"
