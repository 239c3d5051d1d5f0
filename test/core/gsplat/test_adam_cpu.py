"""Issue #22: ``GaussianMap.adam_step_rows`` through the numba kernels (adam_cpu.py) leaves the same bits as
the torch code it replaced (``_ref_adam_step_rows``, verbatim): every parameter, both moments and the
step counts, signed zeros included (compared as integer bit patterns; NaN where the reference has
NaN, its sign aside: ``_assert_same``), on a map spawned from simulator S4 scans after a real render
and backward, whole optimisation calls on it, and random maps with random rows and gradients of
every magnitude (zeros of both signs, subnormals, huge values, NaN and inf among them) over several
steps."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig
from splatblox_ros.core.gsplat.adam_cpu import TORCH_FUSES, adam_rows_ok
from splatblox_ros.core.gsplat.gaussians import PARAMS, GaussianMap
from test.core.gsplat.synthetic import s4_frames

LRS = {"means": 1e-3, "log_scales": 5e-3, "quats": 1e-3, "opacity_logits": 5e-2, "costs": 2.5e-2}  # GSplatConfig's


@torch.no_grad()
def _ref_adam_step_rows(self, rows, lrs, beta1, beta2, eps):
    """The torch code of ``adam_step_rows`` before the kernel (verbatim)."""
    if rows.numel() == 0:
        return
    step = self.adam_step.index_select(0, rows) + 1
    self.adam_step.index_copy_(0, rows, step)
    bc1 = 1.0 - beta1 ** step.to(torch.float32)
    bc2 = 1.0 - beta2 ** step.to(torch.float32)
    for k in PARAMS:
        p = getattr(self, k)
        if p.grad is None or lrs[k] == 0:
            continue
        g = p.grad.index_select(0, rows)
        m = self.exp_avg[k].index_select(0, rows).mul_(beta1).add_(g, alpha=1 - beta1)
        v = self.exp_avg_sq[k].index_select(0, rows).mul_(beta2).addcmul_(g, g, value=1 - beta2)
        self.exp_avg[k].index_copy_(0, rows, m)
        self.exp_avg_sq[k].index_copy_(0, rows, v)
        shape = (-1,) + (1,) * (g.dim() - 1)
        denom = (v / bc2.view(shape)).sqrt_().add_(eps)
        p.index_copy_(0, rows, p.index_select(0, rows) - lrs[k] * (m / bc1.view(shape)) / denom)


def _bits(t: torch.Tensor) -> torch.Tensor:
    return t.detach().contiguous().view(torch.int32) if t.dtype == torch.float32 else t.detach()


def _state(g: GaussianMap) -> dict:
    s = {k: _bits(getattr(g, k)).clone() for k in PARAMS + ("adam_step",)}
    s.update({f"m.{k}": _bits(g.exp_avg[k]).clone() for k in PARAMS})
    s.update({f"v.{k}": _bits(g.exp_avg_sq[k]).clone() for k in PARAMS})
    return s


def _assert_same(a: GaussianMap, b: GaussianMap) -> None:
    """The same bits in every tensor, except that a NaN may differ from the reference's NaN in its sign
    bit (NaN where and only where the reference has one): where two NaNs meet in one operation (a
    parameter already NaN less a NaN step), which one x86 passes on depends on the order of the
    operands in the instruction, which the compiler chooses."""
    sa, sb = _state(a), _state(b)
    for k in sa:
        x, y = sa[k], sb[k]
        if k != "adam_step":
            nan = torch.isnan(getattr(b, k) if k in PARAMS else (b.exp_avg if k[0] == "m" else b.exp_avg_sq)[k[2:]])
            nan = nan.detach()
            assert torch.equal(torch.isnan(x.view(torch.float32)), nan), k
            x, y = x[~nan], y[~nan]
        assert torch.equal(x, y), k


def _step_both(g: GaussianMap, rows, lrs, betas=(0.9, 0.999), eps=1e-15) -> tuple[GaussianMap, GaussianMap]:
    new, ref = copy.deepcopy(g), copy.deepcopy(g)
    for k in PARAMS:  # deepcopy keeps .grad of leaves; make sure both have the same gradients
        getattr(new, k).grad = getattr(g, k).grad.clone() if getattr(g, k).grad is not None else None
        getattr(ref, k).grad = getattr(g, k).grad.clone() if getattr(g, k).grad is not None else None
    GaussianMap.adam_step_rows(new, rows, lrs, betas[0], betas[1], eps)
    _ref_adam_step_rows(ref, rows, lrs, betas[0], betas[1], eps)
    return new, ref


pytestmark = pytest.mark.skipif(not TORCH_FUSES, reason="torch's CPU kernels here are not the fused AVX2/AVX-512 "
                                "ones: the map keeps the torch code (test_kernel_unused_without_fused_torch)")


def test_kernel_serves_the_map_tensors():
    g = GaussianMap("cpu")
    g.append(**_random_rows(5, np.random.default_rng(0)))
    for k in PARAMS:
        p = getattr(g, k)
        assert adam_rows_ok(p, torch.zeros_like(p), g.exp_avg[k], g.exp_avg_sq[k]), k


def _random_rows(n: int, rng: np.random.Generator) -> dict:
    t = lambda a: torch.from_numpy(np.asarray(a, dtype=np.float32))  # noqa: E731
    means = t(rng.normal(0, 20, (n, 3)))
    costs = t(rng.uniform(0, 1, n))
    return dict(means=means, log_scales=t(rng.normal(-3, 1, (n, 3))), quats=t(rng.normal(0, 1, (n, 4))),
                opacity_logits=t(rng.normal(0, 3, n)), costs=costs, anchors=means.clone(), cost_anchors=costs.clone(),
                voxel_keys=torch.from_numpy(rng.permutation(10 * n)[:n].astype(np.int64)),
                created_ns=torch.zeros(n, dtype=torch.int64), last_seen_ns=torch.zeros(n, dtype=torch.int64),
                obs_count=torch.ones(n, dtype=torch.int64))


def _wild(shape, rng: np.random.Generator) -> torch.Tensor:
    """Gradients of every magnitude: normal at scales 1e-30..1e30, exact zeros of both signs, subnormals, NaN, inf."""
    g = rng.normal(0, 1, shape) * 10.0 ** rng.integers(-30, 31, shape)
    flat = g.reshape(-1)
    pick = rng.random(flat.shape)
    flat[pick < 0.03] = 0.0
    flat[(pick >= 0.03) & (pick < 0.06)] = -0.0
    flat[(pick >= 0.06) & (pick < 0.08)] = 1e-42  # float32 subnormal
    flat[(pick >= 0.08) & (pick < 0.085)] = np.nan
    flat[(pick >= 0.085) & (pick < 0.09)] = np.inf
    flat[(pick >= 0.09) & (pick < 0.095)] = -np.inf
    with np.errstate(over="ignore"):
        return torch.from_numpy(g.astype(np.float32))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_maps_rows_and_gradients(one_thread, seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(50, 5000))
    g = GaussianMap("cpu")
    g.append(**_random_rows(n, rng))
    lrs = dict(LRS) if seed else {**LRS, "quats": 0.0}  # a zero learning rate skips its parameter
    for step in range(4):  # moments and step counts grow unevenly: each step takes another random subset
        rows = torch.from_numpy(rng.permutation(n)[: int(rng.integers(1, n + 1))].astype(np.int64))
        for k in PARAMS:
            p = getattr(g, k)
            p.grad = _wild(p.shape, rng) if step % 2 == 0 else torch.from_numpy(
                rng.normal(0, 1e-3, p.shape).astype(np.float32))
        if seed == 2 and step == 1:
            g.costs.grad = None  # a parameter without a gradient is skipped
        new, ref = _step_both(g, rows, lrs, betas=(0.9, 0.999) if seed != 1 else (0.8, 0.99), eps=1e-15 if seed else 1e-8)
        _assert_same(new, ref)
        g = new


def test_empty_rows_leave_the_map(one_thread):
    g = GaussianMap("cpu")
    g.append(**_random_rows(10, np.random.default_rng(3)))
    for k in PARAMS:
        getattr(g, k).grad = torch.ones_like(getattr(g, k))
    new, ref = _step_both(g, torch.zeros(0, dtype=torch.int64), LRS)
    _assert_same(new, ref)
    _assert_same(new, g)


def test_rows_out_of_range_raise_before_any_write(one_thread):
    g = GaussianMap("cpu")
    g.append(**_random_rows(10, np.random.default_rng(4)))
    for k in PARAMS:
        getattr(g, k).grad = torch.ones_like(getattr(g, k))
    before = _state(g)
    with pytest.raises(IndexError):
        g.adam_step_rows(torch.tensor([3, 10]), LRS, 0.9, 0.999, 1e-15)
    for k, v in _state(g).items():
        assert torch.equal(v, before[k]), k


def test_sim_map_after_a_render_and_backward(one_thread):
    """The S4 simulator map (spawned by the shipped code), gradients of the optimisation's loss on its
    keyframes, two steps on the visible rows (the second with non-zero moments)."""
    m = GaussianMapper(GSplatConfig(max_gaussians=8000, spawn_resolution=0.1))
    for k, (pts, cost, cam, T) in enumerate(s4_frames(4, seed=11)):
        m.integrate(pts, k, cost, cam, T)
    for kf in m.keyframes[:3]:
        m.map.zero_grad()
        out = m._render(kf.T_cam_odom, kf.intrinsics)
        m._loss(out, kf.target, kf.valid, kf.support)[0].backward()
        rows = torch.nonzero(out.visible).squeeze(1)
        assert rows.numel() > 100
        g = m.map
        for _ in range(2):
            new, ref = _step_both(g, rows, LRS)
            _assert_same(new, ref)
            g = new
        m.map = g


def test_the_mapper_step_is_unchanged(one_thread, monkeypatch):
    """Whole optimisation calls on the S4 map: the kernel and the torch code give the same map."""
    maps = []
    for kernel in (True, False):
        if not kernel:
            monkeypatch.setattr(GaussianMap, "adam_step_rows", _ref_adam_step_rows)
        m = GaussianMapper(GSplatConfig(max_gaussians=8000, spawn_resolution=0.1, max_iterations=3))
        for k, (pts, cost, cam, T) in enumerate(s4_frames(4, seed=12)):
            m.integrate(pts, k, cost, cam, T)
            m.optimise(budget_s=1e9)
        maps.append(m.map)
    _assert_same(*maps)
