"""The numba projection (rasterize_cpu.project, cull, density) against ``_project``'s torch formulas (issue #22).

Inputs the code did not make for itself: the Gaussians a mapper spawned from simulator scans of
scenario S4 (``splatblox_ros.sim``) seen from the simulator's camera poses (full views and windows),
the benchmark's 100k ground Gaussians, and random Gaussians spread wider than the view (so the
Jacobian clamp and the culling both act).

- Values: the culled set and every projected value (depth, mean, 2D covariance, determinant,
  footprint radius and box) are bit-identical (``torch.equal``) to the torch entry-by-entry
  formulas: the kernel does the same float operations in the same order, in the render dtype
  (numba contracts no multiply-adds without ``fastmath``); so are the footprint densities.
- Gradients: the kernel's hand-written backward (float64) against torch autograd of the same
  formulas. Float64 inputs: relative 1e-9 of each tensor's largest gradient. Float32 inputs: against
  torch autograd in float64 on the same values (the kernel's backward runs in float64, so it follows
  the float64 chain up to the final rounding): relative 1e-5 per element plus 1e-6 of the largest;
  and no farther from that float64 reference than torch's own float32 backward is (plus 1e-6 of the
  largest), which carries float32 cancellation (e.g. the quaternion normalisation's projection).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from splatblox_ros.benchmarks.gsplat import _camera_and_cost, _filled_mapper, _T_odom_cam
from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig, RasterSettings
from splatblox_ros.core.gsplat.keyframes import render_intrinsics
from splatblox_ros.core.gsplat.rasterize import (
    _cull_constants,
    _project,
    _projection_constants,
    _tangent_limits,
    footprint_density,
)
from splatblox_ros.core.transforms import invert
from test.core.gsplat.synthetic import s4_frames

rasterize_cpu = pytest.importorskip("splatblox_ros.core.gsplat.rasterize_cpu")

F32, F64 = torch.float32, torch.float64
FIELDS = ("idx", "z", "mu_u", "mu_v", "cov_a", "cov_b", "cov_c", "det", "op", "r2", "ok")
OUTPUTS = ("z", "mu_u", "mu_v", "cov_a", "cov_b", "cov_c")


@pytest.fixture(scope="module")
def sim_views():
    """(Gaussians [means, quats, scales, opacities], [(T_cam_odom, intrinsics)], settings) of a mapper
    with four S4 frames integrated (the shipped spawn)."""
    frames = s4_frames(4, seed=3)
    m = GaussianMapper(GSplatConfig(max_gaussians=8000, spawn_resolution=0.1))
    for k, (pts, cost, cam, T) in enumerate(frames):
        m.integrate(pts, k, cost, cam, T)
    g = m.map
    params = [g.means.detach(), g.quats.detach(), g.scales.detach(), g.opacities.detach()]
    views = [(torch.from_numpy(invert(T).astype(np.float32)), render_intrinsics(cam, m.cfg.render_width, m.cfg.render_height))
             for _, _, cam, T in frames]
    return params, views, m.raster


def _random_gaussians(n: int, seed: int, dtype):
    """Random Gaussians around the camera's axis, many outside the view (culled or clamped)."""
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g, dtype=dtype) * torch.tensor([3.0, 2.0, 1.5], dtype=dtype)
    means[:, 2] += 4.0
    quats = torch.randn(n, 4, generator=g, dtype=dtype)
    scales = torch.rand(n, 3, generator=g, dtype=dtype) * 0.3 + 0.02
    opac = torch.rand(n, generator=g, dtype=dtype) * 0.95 + 0.004
    return [means, quats, scales, opac]


def _assert_same_projection(params, T, intr, settings, window):
    ref = _project(*params, T, intr, settings, window, entrywise=True)
    new = _project(*params, T, intr, settings, window, kernels=rasterize_cpu)
    for name in FIELDS:
        assert torch.equal(getattr(new, name), getattr(ref, name)), name
    for a, b in zip(new.box, ref.box):
        assert torch.equal(a, b)
    return ref


@pytest.mark.parametrize("window", [None, (40, 30, 80, 60), (0, 70, 57, 50), (143, 104, 17, 16)])
def test_sim_map_projection_is_bit_identical(one_thread, sim_views, window):
    params, views, settings = sim_views
    n_ok = 0
    for T, intr in views:
        n_ok += int(_assert_same_projection(params, T, intr, settings, window).ok.sum())
    assert n_ok > 100


@pytest.mark.parametrize("dtype", [F32, F64])
@pytest.mark.parametrize("seed", [0, 1])
def test_random_projection_is_bit_identical(one_thread, dtype, seed):
    params = _random_gaussians(3000, seed, dtype)
    settings = RasterSettings(64, 48)
    intr = (60.0, 55.0, 31.5, 23.5)
    for window in (None, (10, 5, 30, 20)):
        pr = _assert_same_projection(params, np.eye(4), intr, settings, window)
        assert 100 < pr.idx.numel() < 3000  # some culled


def test_footprint_density_is_bit_identical(one_thread, sim_views):
    params, views, settings = sim_views
    bench = _filled_mapper()
    g = bench.map
    cases = [(params, T, intr, settings) for T, intr in views]
    cases.append(([g.means.detach(), g.quats.detach(), g.scales.detach(), g.opacities.detach()],
                  torch.from_numpy(invert(_T_odom_cam(0.0)).astype(np.float32)),
                  render_intrinsics(_camera_and_cost()[0], 160, 120), bench.raster))
    cases.append((_random_gaussians(3000, 4, F32), np.eye(4), (60.0, 55.0, 31.5, 23.5), RasterSettings(64, 48)))
    torch_settings = [RasterSettings(**{**s.__dict__, "rasterizer": "torch"}) for *_, s in cases]
    for (prm, T, intr, s), ts in zip(cases, torch_settings):
        new = footprint_density(*prm, T, intr, s)
        ref = footprint_density(*prm, T, intr, ts)
        assert ref.sum() > 0 and torch.equal(new, ref)


def _torch_outputs(params, T, intr, settings, window):
    pr = _project(*params, T, intr, settings, window, entrywise=True)
    return pr.idx, [getattr(pr, n) for n in OUTPUTS]


def _grads(fn, params, weights):
    prm = [p.detach().clone().requires_grad_(i < 3) for i, p in enumerate(params)]
    idx, outs = fn(prm)
    loss = sum((w[: o.numel()].to(o.dtype) * o).sum() for w, o in zip(weights, outs))
    loss.backward()
    return idx, [p.grad for p in prm[:3]]


def _check_gradients(params, T, intr, settings, window, seed):
    g = torch.Generator().manual_seed(seed)
    weights = [torch.randn(params[0].shape[0], generator=g, dtype=F64) * s for s in (0.5, 2.0, 2.0, 0.1, 0.3, 0.1)]
    Tt = torch.as_tensor(np.asarray(T), dtype=params[0].dtype)

    def numba(prm):
        W_full, H_full = settings.width, settings.height
        wu0, wv0, W, H = (0, 0, W_full, H_full) if window is None else window
        fx, fy, cx, cy = intr
        clo_x, chi_x, clo_y, chi_y = _tangent_limits(intr, W_full, H_full)
        cx, cy = cx - wu0, cy - wv0
        lo_x, hi_x, lo_y, hi_y = _tangent_limits((fx, fy, cx, cy), W, H)
        idx, *outs = rasterize_cpu.project(prm[0], prm[1], prm[2], Tt, _cull_constants(settings, fx, fy, lo_x, hi_x, lo_y, hi_y),
                                           _projection_constants(settings, fx, fy, cx, cy, clo_x, chi_x, clo_y, chi_y))
        return idx, outs

    idx_n, g_n = _grads(numba, params, weights)
    idx_t, g_t = _grads(lambda prm: _torch_outputs(prm, Tt, intr, settings, window), params, weights)
    assert torch.equal(idx_n, idx_t) and idx_n.numel() > 0
    if params[0].dtype == F64:
        for name, a, b in zip(("means", "quats", "scales"), g_n, g_t):
            assert a.dtype == F64
            np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=0, atol=1e-9 * float(b.abs().max()), err_msg=name)
        return
    p64 = [p.double() for p in params]
    _, g_64 = _grads(lambda prm: _torch_outputs(prm, Tt.double(), intr, settings, window), p64, weights)
    for name, a, b, ref in zip(("means", "quats", "scales"), g_n, g_t, g_64):
        assert a.dtype == F32
        a, b, ref = a.double().numpy(), b.double().numpy(), ref.numpy()
        top = np.abs(ref).max()
        assert top > 0, name
        np.testing.assert_allclose(a, ref, rtol=1e-5, atol=1e-6 * top, err_msg=name)
        assert np.all(np.abs(a - ref) <= np.abs(b - ref) + 1e-6 * top), name


@pytest.mark.parametrize("window", [None, (40, 30, 80, 60)])
def test_sim_map_projection_gradients_match_autograd(one_thread, sim_views, window):
    params, views, settings = sim_views
    for k, (T, intr) in enumerate(views):
        _check_gradients(params, T, intr, settings, window, k)


@pytest.mark.parametrize("dtype", [F32, F64])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_projection_gradients_match_autograd(one_thread, dtype, seed):
    """Random Gaussians, many beyond the view's edges (the Jacobian clamp passes no gradient there)."""
    params = _random_gaussians(2000, seed, dtype)
    for window in (None, (10, 5, 30, 20)):
        _check_gradients(params, np.eye(4), (60.0, 55.0, 31.5, 23.5), RasterSettings(64, 48), window, seed)
