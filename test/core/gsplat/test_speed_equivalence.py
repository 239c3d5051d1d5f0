"""Issue #22's speed-ups of the splat core give the outputs of the code they replaced.

Each ``_ref_*`` below is the replaced implementation, copied here verbatim (it ships nowhere else);
each test runs it and the shipped code on inputs the code did not make for itself: simulator scans
and cost images of scenario S4 (``splatblox_ros.sim``) and random Gaussians, and asks for the same
bits (``torch.equal`` / ``np.array_equal``) unless a comment says why a tolerance is needed.
"""

from __future__ import annotations

import importlib
import time

import numpy as np
import pytest
import torch
from torch import Tensor

import splatblox_ros.core.gsplat.mapper as mapper_mod
from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig
from splatblox_ros.core.gsplat.geometry import quat_to_rotmat
from splatblox_ros.core.gsplat.rasterize import (
    JACOBIAN_CLAMP,
    RasterSettings,
    RenderOutput,
    _as_tensor,
    _Projected,
    _segment_exclusive_cumsum,
    _tangent_limits,
    footprint_density,
    rasterize,
)
from test.core.gsplat.synthetic import s4_frames

rasterize_module = importlib.import_module("splatblox_ros.core.gsplat.rasterize")  # the package exports a function of that name


# ------------------------------------------------------------------ inputs
@pytest.fixture(scope="module")
def sim_frames():
    """Five S4 frames at poses around the start: (points_odom [N, 3] float32, cost image, camera, T_odom_cam)."""
    return s4_frames(5, seed=7)


def _random_map(m: GaussianMapper, n: int, seed: int) -> None:
    """Fill ``m`` with ``n`` random Gaussians (means far from the origin, unnormalised quaternions)."""
    g = torch.Generator().manual_seed(seed)
    means = 50.0 * torch.randn(n, 3, generator=g) + torch.tensor([1e3, -2e3, 5.0])
    costs = torch.rand(n, generator=g)
    m.map.append(
        means=means, log_scales=torch.log(0.01 + 0.3 * torch.rand(n, 3, generator=g)),
        quats=torch.randn(n, 4, generator=g) * (0.2 + 3.0 * torch.rand(n, 1, generator=g)),
        opacity_logits=4.0 * torch.randn(n, generator=g), costs=costs, anchors=means.clone(), cost_anchors=costs.clone(),
        voxel_keys=torch.randperm(10 * n, generator=g)[:n], created_ns=torch.zeros(n, dtype=torch.int64),
        last_seen_ns=torch.randint(0, 50, (n,), generator=g), obs_count=torch.ones(n, dtype=torch.int64),
    )


@pytest.fixture(scope="module")
def sim_mapper(sim_frames):
    """A mapper with the S4 frames integrated (the shipped spawn) and one optimisation call."""
    # rasterizer "torch": the renders here are compared bit for bit with the replaced torch code (the numba
    # compositing agrees with it within test_rasterize_cpu's tolerances, not to the bit)
    m = GaussianMapper(GSplatConfig(max_gaussians=6000, spawn_resolution=0.1, max_iterations=2, rasterizer="torch"))
    for k, (pts, cost, cam, T) in enumerate(sim_frames):
        m.integrate(pts, k, cost, cam, T)
    m.optimise(budget_s=1e9)
    return m


# ------------------------------------------------------------------ references (the replaced code)
def _ref_quat_to_rotmat(quats):
    q = quats / quats.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    x, y, z, w = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(q.shape[:-1] + (3, 3))


@torch.no_grad()
def _ref_sample_points(m: GaussianMapper, sample_fraction: float, gen: torch.Generator):
    g = m.map
    k = int(round(float(sample_fraction) * m.cfg.samples_per_gaussian))
    means = g.means.detach()
    costs = g.costs.detach()
    opac = torch.sigmoid(g.opacity_logits.detach())
    if k == 0:
        xyz = means
    else:
        M = _ref_quat_to_rotmat(g.quats.detach()) * g.log_scales.detach().exp()[:, None, :]  # [N, 3, 3]
        eps = torch.randn(len(g), k, 3, generator=gen, device=m.device, dtype=means.dtype)
        xyz = means[:, None, :] + (
            eps[:, :, 0:1] * M[:, None, :, 0] + eps[:, :, 1:2] * M[:, None, :, 1] + eps[:, :, 2:3] * M[:, None, :, 2]
        )
        xyz = xyz.reshape(-1, 3)
        costs = costs.repeat_interleave(k)
        opac = opac.repeat_interleave(k)
    return xyz.float().cpu().numpy(), costs.float().cpu().numpy(), opac.float().cpu().numpy()


def _ref_project(means, quats, scales, opacities, T_cam_world, intrinsics, settings, window):
    W_full, H_full = settings.width, settings.height
    wu0, wv0, W, H = (0, 0, W_full, H_full) if window is None else (int(v) for v in window)
    if not (0 <= wu0 and 0 <= wv0 and W >= 1 and H >= 1 and wu0 + W <= W_full and wv0 + H <= H_full):
        raise ValueError(f"window {window} must lie inside the {W_full}x{H_full} image")
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    T = _as_tensor(T_cam_world, means)
    R, t = T[:3, :3], T[:3, 3]
    cutoff = settings.sigma_cutoff
    clo_x, chi_x, clo_y, chi_y = _tangent_limits(intrinsics, W_full, H_full)
    cx, cy = cx - wu0, cy - wv0
    lo_x, hi_x, lo_y, hi_y = _tangent_limits((fx, fy, cx, cy), W, H)

    p_all = means @ R.T + t  # [N, 3] camera frame
    with torch.no_grad():
        z = p_all[:, 2]
        x, y = p_all[:, 0], p_all[:, 1]
        r = 2.0 * cutoff * scales.max(dim=1).values + (cutoff * settings.screen_dilation**0.5 + 1.0) * z.abs() / min(fx, fy)
        cand = (z > settings.near_plane) & (z < settings.far_plane)
        cand &= (x - hi_x * z) <= r * (1 + hi_x**2) ** 0.5
        cand &= (lo_x * z - x) <= r * (1 + lo_x**2) ** 0.5
        cand &= (y - hi_y * z) <= r * (1 + hi_y**2) ** 0.5
        cand &= (lo_y * z - y) <= r * (1 + lo_y**2) ** 0.5
        idx = torch.nonzero(cand).squeeze(1)

    p = p_all[idx]
    x, y, z = p.unbind(1)
    M = R @ (_ref_quat_to_rotmat(quats[idx]) * scales[idx][:, None, :])  # [n, 3, 3]: W R_i S_i
    tx = z * (x / z).clamp(JACOBIAN_CLAMP * clo_x, JACOBIAN_CLAMP * chi_x)
    ty = z * (y / z).clamp(JACOBIAN_CLAMP * clo_y, JACOBIAN_CLAMP * chi_y)
    A0 = (fx / z)[:, None] * M[:, 0, :] - (fx * tx / (z * z))[:, None] * M[:, 2, :]  # row 0 of J W R S
    A1 = (fy / z)[:, None] * M[:, 1, :] - (fy * ty / (z * z))[:, None] * M[:, 2, :]
    cov_a = (A0 * A0).sum(1) + settings.screen_dilation
    cov_b = (A0 * A1).sum(1)
    cov_c = (A1 * A1).sum(1) + settings.screen_dilation
    det = cov_a * cov_c - cov_b * cov_b
    mu_u = fx * x / z + cx
    mu_v = fy * y / z + cy

    op = opacities[idx]
    with torch.no_grad():
        r2 = torch.full_like(op, cutoff * cutoff)
        if settings.min_alpha > 0:
            r2 = torch.minimum(r2, 2.0 * torch.log(op.clamp_min(1e-30) / settings.min_alpha).clamp_min(0.0))
        ex = (r2 * cov_a).sqrt()
        ey = (r2 * cov_c).sqrt()
        u0, u1 = torch.ceil(mu_u - ex), torch.floor(mu_u + ex)
        v0, v1 = torch.ceil(mu_v - ey), torch.floor(mu_v + ey)
        ok = (det > 0) & (u1 >= 0) & (u0 <= W - 1) & (u0 <= u1) & (v1 >= 0) & (v0 <= H - 1) & (v0 <= v1)
    return _Projected(W, H, idx, z, mu_u, mu_v, cov_a, cov_b, cov_c, det, op, r2, (u0, u1, v0, v1), ok)


def _ref_rasterize(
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
    pr = _ref_project(means, quats, scales, opacities, T_cam_world, intrinsics, settings, window)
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
        sel = sel[torch.argsort(z[sel])]  # front to back
        v0s = v0[sel].clamp(0, H - 1)
        bh = (v1[sel].clamp(0, H - 1) - v0s).long() + 1
        # Scanlines: one row per (Gaussian, image row) inside its ellipse, Gaussians in depth order.
        n_rows = int(bh.sum())
        jr = torch.repeat_interleave(torch.arange(sel.numel(), device=dev), bh, output_size=n_rows)
        row_v = v0s[jr] + (torch.arange(n_rows, device=dev) - (torch.cumsum(bh, 0) - bh)[jr]).to(dtype)
        gs = sel[jr]
        ca, cb, cc, mu = con_a[gs], con_b[gs], con_c[gs], mu_u[gs]
        dy = row_v - mu_v[gs]
        # Ellipse a dx^2 + 2 b dx dy + c dy^2 <= r2 on this row: an interval of dx.
        half = (cb * cb * dy * dy - ca * (cc * dy * dy - r2[gs])).clamp_min(0.0).sqrt() / ca
        mid = -cb * dy / ca
        ru0 = torch.ceil(mu + mid - half).clamp_min(0)
        ru1 = torch.floor(mu + mid + half).clamp_max(W - 1)
        row_n = (ru1 - ru0 + 1).clamp_min(0).long()
        # log alpha on the row = q0 + q1 dx + q2 dx^2 with dx = u - mu_u.
        q0 = torch.log(op[gs]) - 0.5 * cc * dy * dy
        row_table = torch.stack([ru0, row_v * W, mu, q0, -cb * dy, -0.5 * ca], dim=1)
        del ca, cb, cc, dy, half, mid, ru1, q0, gs
        n_cand = int(row_n.sum())
        jp = torch.repeat_interleave(torch.arange(n_rows, device=dev), row_n, output_size=n_cand)
        local = (torch.arange(n_cand, device=dev) - (torch.cumsum(row_n, 0) - row_n)[jp]).to(dtype)
        tab = row_table[jp]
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
        tab = torch.stack([mu_u, mu_v, con_a, con_b, con_c, op], dim=1)[g]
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
    cost_img = zero.index_add(0, pix, weight_c * costs[idx][g])
    alpha_img = zero.index_add(0, pix, weight)
    cost_alpha = alpha_img if weight_c is weight else zero.index_add(0, pix, weight_c)
    depth_img = zero.index_add(0, pix, weight * z[g])
    visible = torch.zeros(N, dtype=torch.bool, device=dev)
    visible[idx[torch.unique(g)]] = True
    return RenderOutput(
        cost_img.reshape(H, W), alpha_img.reshape(H, W), depth_img.reshape(H, W), visible, int(pix.numel()), n_cand,
        cost_alpha.reshape(H, W),
    )


def _views(sim_frames, m: GaussianMapper):
    """(T_cam_odom [4, 4] float32 tensor, intrinsics) of the sim frames' cameras at the render size."""
    from splatblox_ros.core.gsplat.keyframes import render_intrinsics

    return [(torch.from_numpy(np.linalg.inv(T).astype(np.float32)), render_intrinsics(cam, m.cfg.render_width, m.cfg.render_height))
            for _, _, cam, T in sim_frames]


def _render_and_grads(render, params, T, intr, settings, window, opacity_in_cost, grad=True):
    leaves = [p.detach().clone().requires_grad_(grad) for p in params]
    means, quats, log_scales, logits, costs = leaves
    with torch.set_grad_enabled(grad):
        out = render(means, quats, log_scales.exp(), torch.sigmoid(logits), costs, T, intr, settings, window,
                     opacity_in_cost=opacity_in_cost)
    if not grad:
        return out, []
    w = torch.linspace(0.3, 1.7, out.cost.numel()).reshape(out.cost.shape)
    ((out.cost * w).sum() + (out.alpha * w.flip(0)).sum() + 0.1 * (out.depth * w).sum()).backward()
    return out, [p.grad for p in leaves]


def _ref_voxel_stats(points, resolution):
    from splatblox_ros.core.gsplat.spawn import _SYM_I, _SYM_J, VoxelStats, voxel_keys

    keys_all = voxel_keys(points, resolution)
    keys, inverse = torch.unique(keys_all, return_inverse=True)
    V = keys.numel()
    count = torch.bincount(inverse, minlength=V)
    centre = (torch.floor(points.double() / resolution) + 0.5) * resolution
    q64 = points.double() - centre
    q = q64.float()
    s1 = torch.zeros(V, 3, dtype=torch.float32, device=points.device).index_add_(0, inverse, q)
    outer = q[:, list(_SYM_I)] * q[:, list(_SYM_J)]
    s2 = torch.zeros(V, 6, dtype=torch.float32, device=points.device).index_add_(0, inverse, outer)
    vox_centre = torch.zeros(V, 3, dtype=torch.float64, device=points.device)
    vox_centre[inverse] = centre
    centroid = vox_centre + s1.double() / count[:, None].double()
    return VoxelStats(keys, inverse, count, centroid, s1, s2, float(resolution))


def _ref_neighbourhood(self, voxels):
    from splatblox_ros.core.gsplat.spawn import _SYM_FULL, NEIGHBOUR_OFFSETS, lookup

    dev = self.keys.device
    K = voxels.numel()
    offsets = torch.tensor(NEIGHBOUR_OFFSETS, dtype=torch.int64, device=dev)
    queries = (self.keys[voxels][:, None] + offsets[None, :]).reshape(-1)  # [K * 27]
    pos, found = lookup(self.keys, queries)
    pos = torch.where(found, pos, torch.full_like(pos, self.keys.numel()))  # missing -> the zero row
    table = torch.cat([self.count[:, None].to(self.s1.dtype), self.s1, self.s2], dim=1)  # [V, 10]
    table = torch.cat([table, table.new_zeros(1, 10)])
    nb = table[pos].reshape(K, 27, 10)
    delta = torch.tensor(
        [[dx, dy, dz] for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)], dtype=torch.float64, device=dev
    ) * self.resolution  # [27, 3]
    n27 = nb[..., 0].double()  # [K, 27]
    s1_27 = nb[..., 1:4].double()  # [K, 27, 3]
    n = n27.sum(1)
    s1 = s1_27.sum(1) + n27 @ delta
    A = s1_27.transpose(1, 2) @ delta  # [K, 3, 3]: sum of s1 delta^T
    dd = (delta[:, :, None] * delta[:, None, :]).reshape(27, 9)
    s2 = nb[..., 4:].double().sum(1)[:, list(_SYM_FULL)].reshape(K, 3, 3)
    s2 = s2 + A + A.transpose(1, 2) + (n27 @ dd).reshape(K, 3, 3)
    nn = n.clamp_min(1)
    mean = s1 / nn[:, None]
    cov = s2 / nn[:, None, None] - mean[:, :, None] * mean[:, None, :]
    return n.long(), cov


def _ref_evict(self, n_evict, T_cam_odom, intrinsics, stable=False):
    """The eviction before issue #22; ``stable=True``: with the tie order the shipped code chose (rows of equal
    distance in ascending row order), else the full unstable sort's own order among ties."""
    from splatblox_ros.core.transforms import invert

    gmap = self.map
    view = self.in_view(T_cam_odom, intrinsics)
    centre = torch.from_numpy(invert(T_cam_odom)[:3, 3].astype(np.float32)).to(self.device)
    dist = (gmap.means.detach() - centre).norm(dim=1)
    out_idx = torch.nonzero(~view).squeeze(1)
    in_idx = torch.nonzero(view).squeeze(1)
    out_idx = out_idx[torch.argsort(dist[out_idx], descending=True, stable=stable)]
    in_idx = in_idx[torch.argsort(gmap.last_seen_ns[in_idx], stable=True)]
    order = torch.cat([out_idx, in_idx])
    return order[:n_evict]


@torch.no_grad()
def _ref_replace(self, slots, **rows):
    from splatblox_ros.core.gsplat.gaussians import BOOK, PARAMS

    rows = dict(rows)
    rows["adam_step"] = torch.zeros(slots.numel(), dtype=torch.int64, device=self.device)
    self._fill_optional(rows, slots.numel())
    for k in PARAMS + BOOK:
        t = getattr(self, k)
        t[slots] = rows[k].to(t.dtype).to(self.device)
    for k in PARAMS:
        self.exp_avg[k][slots] = 0.0
        self.exp_avg_sq[k][slots] = 0.0
    self._sorted_keys = None


@torch.no_grad()
def _ref_adam_step_rows(self, rows, lrs, beta1, beta2, eps):
    from splatblox_ros.core.gsplat.gaussians import PARAMS

    if rows.numel() == 0:
        return
    step = self.adam_step[rows] + 1
    self.adam_step[rows] = step
    bc1 = 1.0 - beta1 ** step.to(torch.float32)
    bc2 = 1.0 - beta2 ** step.to(torch.float32)
    for k in PARAMS:
        p = getattr(self, k)
        if p.grad is None or lrs[k] == 0:
            continue
        g = p.grad[rows]
        m = self.exp_avg[k][rows].mul_(beta1).add_(g, alpha=1 - beta1)
        v = self.exp_avg_sq[k][rows].mul_(beta2).addcmul_(g, g, value=1 - beta2)
        self.exp_avg[k][rows] = m
        self.exp_avg_sq[k][rows] = v
        shape = (-1,) + (1,) * (g.dim() - 1)
        denom = (v / bc2.view(shape)).sqrt_().add_(eps)
        p[rows] = p[rows] - lrs[k] * (m / bc1.view(shape)) / denom


@torch.no_grad()
def _ref_constrain(self, rows):
    cfg, g = self.cfg, self.map
    if rows.numel() == 0:
        return
    _ref_clamp_costs(self, rows)
    g.log_scales[rows] = g.log_scales[rows].clamp(float(np.log(cfg.min_scale)), float(np.log(cfg.max_scale)))
    a = g.anchors[rows]
    g.means[rows] = torch.maximum(torch.minimum(g.means[rows], a + cfg.max_mean_shift), a - cfg.max_mean_shift)
    q = g.quats[rows]
    g.quats[rows] = q / q.norm(dim=1, keepdim=True).clamp_min(1e-12)


@torch.no_grad()
def _ref_clamp_costs(self, rows):
    g, d = self.map, self.cfg.max_cost_shift
    a = g.cost_anchors[rows]
    lo = torch.maximum((a - d).clamp_min(0.0), g.cost_lo[rows].clamp_max(a))
    hi = torch.minimum((a + d).clamp_max(1.0), g.cost_hi[rows].clamp_min(a))
    g.costs[rows] = torch.maximum(torch.minimum(g.costs[rows], hi), lo)


def _use_reference_spawn(monkeypatch):
    """Swap the replaced code (voxel stats, neighbourhoods, eviction, row replacement, projection, Adam step,
    constraints) back in."""
    from splatblox_ros.core.gsplat import gaussians, mapper, spawn

    monkeypatch.setattr(mapper, "voxel_stats", _ref_voxel_stats)
    monkeypatch.setattr(spawn.VoxelStats, "neighbourhood", _ref_neighbourhood)
    # (the eviction with the shipped tie order: test_evict_order_unchanged shows it is the old one but among ties)
    monkeypatch.setattr(mapper.GaussianMapper, "_evict", lambda self, n, T, intr: _ref_evict(self, n, T, intr, stable=True))
    monkeypatch.setattr(mapper, "pca_gaussians", _ref_pca_gaussians)
    monkeypatch.setattr(gaussians.GaussianMap, "replace", _ref_replace)
    monkeypatch.setattr(rasterize_module, "_project", _ref_project)
    monkeypatch.setattr(mapper, "rasterize", _ref_rasterize)
    monkeypatch.setattr(gaussians.GaussianMap, "adam_step_rows", _ref_adam_step_rows)
    monkeypatch.setattr(mapper.GaussianMapper, "_constrain", _ref_constrain)
    monkeypatch.setattr(mapper.GaussianMapper, "_clamp_costs", _ref_clamp_costs)


def _map_state(m: GaussianMapper) -> dict:
    from splatblox_ros.core.gsplat.gaussians import BOOK, PARAMS

    g = m.map
    state = {k: getattr(g, k).detach().clone() for k in PARAMS + BOOK}
    state.update({f"exp_avg.{k}": g.exp_avg[k].clone() for k in PARAMS})
    state.update({f"exp_avg_sq.{k}": g.exp_avg_sq[k].clone() for k in PARAMS})
    return state


def _ref_pca_gaussians(cov, nb_count, min_scale, max_scale, min_points, isotropic_scale):
    from splatblox_ros.core.gsplat.geometry import rotmat_to_quat

    V = cov.shape[0]
    few = nb_count < min_points
    sym = 0.5 * (cov + cov.transpose(1, 2))
    sym = torch.where(few[:, None, None], torch.eye(3, dtype=sym.dtype, device=sym.device).expand(V, 3, 3), sym)
    evals, evecs = torch.linalg.eigh(sym)
    scales = evals.clamp_min(0.0).sqrt().clamp(min_scale, max_scale)
    scales = torch.where(few[:, None], torch.full_like(scales, isotropic_scale), scales)
    det = torch.linalg.det(evecs)
    evecs = torch.cat([evecs[:, :, :2], evecs[:, :, 2:] * torch.sign(det + 0.5)[:, None, None]], dim=2)
    return scales, rotmat_to_quat(evecs)


def _clouds(sim_frames):
    """Point clouds [N, 3] float64 odom: the sim scans, a random cloud far from the origin, one with a voxel
    at the key packing's edges (neighbour keys wrap), a single point."""
    rng = np.random.default_rng(11)
    out = [f[0].astype(np.float64) for f in sim_frames]
    out.append(rng.normal([3e3, -1e3, 2.0], [4.0, 4.0, 1.0], (40_000, 3)))
    edge = 0.1 * (1 << 20)
    out.append(np.concatenate([rng.uniform(-0.5, 0.5, (3000, 3)), rng.uniform(edge - 0.3, edge + 0.3, (3000, 3)),
                               rng.uniform(-edge - 0.3, -edge + 0.3, (3000, 3))]))
    out.append(np.array([[0.05, 0.05, 0.05]]))
    return out


# ------------------------------------------------------------------ tests
def test_quat_to_rotmat_values_and_gradients_unchanged(one_thread):
    g = torch.Generator().manual_seed(3)
    for shape in ((1,), (7,), (5000,), (3, 11)):
        q = (torch.randn(*shape, 4, generator=g) * 10.0 ** torch.randn(*shape, 1, generator=g)).requires_grad_(True)
        q_ref = q.detach().clone().requires_grad_(True)
        R, R_ref = quat_to_rotmat(q), _ref_quat_to_rotmat(q_ref)
        assert torch.equal(R, R_ref)
        w = torch.randn(R.shape, generator=g)
        (R * w).sum().backward()
        (R_ref * w).sum().backward()
        assert torch.equal(q.grad, q_ref.grad)


@pytest.mark.parametrize("fraction", [0.0, 0.5, 1.0])
def test_sample_points_unchanged_random_map(one_thread, fraction):
    m = GaussianMapper(GSplatConfig())
    _random_map(m, 20_011, seed=int(10 * fraction))
    gen = torch.Generator()
    gen.set_state(m._gen.get_state())
    new = m.sample_points(fraction)
    ref = _ref_sample_points(m, fraction, gen)
    for a, b in zip(new, ref):
        assert a.dtype == b.dtype and np.array_equal(a, b)


def test_sample_points_empty_map():
    m = GaussianMapper(GSplatConfig())
    for fraction in (0.0, 1.0):
        xyz, cost, opacity = m.sample_points(fraction)
        assert xyz.shape == (0, 3) and cost.shape == (0,) and opacity.shape == (0,)


def test_sample_points_unchanged_sim_map(one_thread, sim_mapper):
    gen = torch.Generator()
    gen.set_state(sim_mapper._gen.get_state())
    new = sim_mapper.sample_points(1.0)
    ref = _ref_sample_points(sim_mapper, 1.0, gen)
    assert len(sim_mapper) > 1000
    for a, b in zip(new, ref):
        assert np.array_equal(a, b)


def _random_view_params(n: int, seed: int):
    """Random Gaussians in front of an identity camera (means, quats, log_scales, opacity logits, costs), float32."""
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g) * torch.tensor([3.0, 2.0, 1.5])
    means[:, 2] += 6.0
    return [means, torch.randn(n, 4, generator=g), torch.log(0.02 + 0.4 * torch.rand(n, 3, generator=g)),
            2.0 * torch.randn(n, generator=g), torch.rand(n, generator=g)]


@pytest.mark.parametrize("grad", [True, False])
@pytest.mark.parametrize("window", [None, (17, 9, 64, 48)])
def test_rasterize_values_and_gradients_unchanged(one_thread, sim_frames, sim_mapper, window, grad):
    m = sim_mapper
    settings = m.raster
    T0 = torch.eye(4)
    intr0 = (80.0, 80.0, 79.5, 59.5)
    g = m.map
    cases = [(_random_view_params(3000, seed), T0, intr0, oc) for seed, oc in ((1, True), (2, False))]
    params = [g.means, g.quats, g.log_scales, g.opacity_logits, g.costs]
    cases += [(params, T, intr, False) for T, intr in _views(sim_frames, m)]
    n_pairs = 0
    for prm, T, intr, oc in cases:
        out, grads = _render_and_grads(rasterize, prm, T, intr, settings, window, oc, grad)
        ref, ref_grads = _render_and_grads(_ref_rasterize, prm, T, intr, settings, window, oc, grad)
        for name in ("cost", "alpha", "depth", "visible", "cost_alpha"):
            assert torch.equal(getattr(out, name), getattr(ref, name)), name
        assert (out.n_pairs, out.n_candidates) == (ref.n_pairs, ref.n_candidates)
        for a, b in zip(grads, ref_grads):
            assert torch.equal(a, b)
        n_pairs += out.n_pairs
    assert n_pairs > 10_000  # the views saw something


def test_footprint_density_unchanged(one_thread, monkeypatch, sim_frames, sim_mapper):
    m, g = sim_mapper, sim_mapper.map
    views = [(torch.eye(4), (80.0, 80.0, 79.5, 59.5), _random_view_params(5000, 4))]
    views += [(T, intr, [g.means, g.quats, g.log_scales, g.opacity_logits, g.costs]) for T, intr in _views(sim_frames, m)]
    for T, intr, (means, quats, log_scales, logits, _) in views:
        args = (means.detach(), quats.detach(), log_scales.detach().exp(), torch.sigmoid(logits.detach()), T, intr, m.raster)
        new = footprint_density(*args)
        monkeypatch.setattr(rasterize_module, "_project", _ref_project)
        ref = footprint_density(*args)
        monkeypatch.undo()
        assert torch.equal(new, ref) and ref.sum() > 0


@pytest.mark.parametrize("resolution", [0.1, 0.03])
def test_voxel_stats_and_neighbourhood_unchanged(one_thread, sim_frames, resolution):
    from splatblox_ros.core.gsplat.spawn import pca_gaussians, voxel_stats

    for pts in _clouds(sim_frames):
        p = torch.from_numpy(pts)
        vs, ref = voxel_stats(p, resolution), _ref_voxel_stats(p, resolution)
        for name in ("keys", "inverse", "count", "centroid", "s1", "s2"):
            assert torch.equal(getattr(vs, name), getattr(ref, name)), name
        for voxels in (torch.arange(vs.keys.numel()), torch.arange(0, vs.keys.numel(), 3)):
            n, cov = vs.neighbourhood(voxels)
            n_ref, cov_ref = _ref_neighbourhood(vs, voxels)
            assert torch.equal(n, n_ref) and torch.equal(cov, cov_ref)
            for a, b in zip(pca_gaussians(cov, n, 0.01, 0.3, 4, 0.05), _ref_pca_gaussians(cov, n, 0.01, 0.3, 4, 0.05)):
                assert torch.equal(a, b)


def _torch_path(monkeypatch) -> None:
    """Switch spawn_cpu's numba kernels off: CPU tensors take the device-generic torch code (as CUDA ones do)."""
    from splatblox_ros.core.gsplat import spawn_cpu

    monkeypatch.setattr(spawn_cpu, "ENABLED", False)


@pytest.mark.parametrize("resolution", [0.1, 0.03])
def test_numba_voxel_stats_and_neighbourhood_equal_the_torch_path(one_thread, monkeypatch, sim_frames, resolution):
    """spawn_cpu's voxel statistics and neighbour blocks against the torch code that CUDA tensors take, on the sim
    scans (also shuffled: voxels in another point order), the far, edge and single-point clouds; neighbourhoods of
    all voxels, every third, a shuffled subset (unsorted voxels take the binary searches) and none."""
    from splatblox_ros.core.gsplat.spawn import voxel_stats

    clouds = _clouds(sim_frames)
    clouds.append(clouds[0][np.random.default_rng(2).permutation(len(clouds[0]))])
    g = torch.Generator().manual_seed(13)
    for pts in clouds:
        p = torch.from_numpy(pts)
        new = voxel_stats(p, resolution)
        V = new.keys.numel()
        subsets = [torch.arange(V), torch.arange(0, V, 3), torch.randperm(V, generator=g)[: max(1, V // 2)],
                   torch.zeros(0, dtype=torch.int64)]
        nbs = [new.neighbourhood(v) for v in subsets]
        with monkeypatch.context() as mp:
            _torch_path(mp)
            ref = voxel_stats(p, resolution)
            ref_nbs = [ref.neighbourhood(v) for v in subsets]
        for name in ("keys", "inverse", "count", "centroid", "s1", "s2"):
            a, b = getattr(new, name), getattr(ref, name)
            assert a.dtype == b.dtype and torch.equal(_bits(a) if a.is_floating_point() else a,
                                                      _bits(b) if b.is_floating_point() else b), name
        for (n, cov), (n_ref, cov_ref) in zip(nbs, ref_nbs):
            assert torch.equal(n, n_ref) and torch.equal(_bits(cov), _bits(cov_ref))


def test_numba_sum27_is_torchs_summation_order(one_thread):
    """The neighbour kernel sums the 27 neighbours' moments in the order of torch's reduction of a [K, 27, w]
    float64 block over dim 1 (w = 3, 6): random values over 16 decades, so that any other order shows."""
    from numba import njit

    from splatblox_ros.core.gsplat.spawn_cpu import _sum27

    @njit
    def sums(x):
        out = np.empty((x.shape[0], x.shape[2]))
        for k in range(x.shape[0]):
            for a in range(x.shape[2]):
                out[k, a] = _sum27(np.ascontiguousarray(x[k, :, a]))
        return out

    g = torch.Generator().manual_seed(27)
    for K in (1, 2, 7, 4186):
        for w in (3, 6):
            x = torch.randn(K, 27, w, generator=g, dtype=torch.float64) * 10.0 ** torch.randint(-8, 8, (K, 27, w), generator=g)
            x[x.abs() < 1e-6] = 0.0  # zeros, as empty neighbours give
            assert np.array_equal(sums(x.numpy()).view(np.int64), x.sum(1).numpy().view(np.int64))


def test_numba_neighbour_product_is_torchs_bmm(one_thread):
    """The neighbour kernel's ``s1_27^T @ delta`` is torch's batched product to the bit (products added in order, no
    fused multiply-adds): random first moments over 8 decades, the neighbour offsets at two resolutions."""
    from splatblox_ros.core.gsplat.spawn import NEIGHBOUR_OFFSETS
    from splatblox_ros.core.gsplat.spawn_cpu import neighbour_blocks_cpu

    g = torch.Generator().manual_seed(28)
    cols = NEIGHBOUR_OFFSETS[::3]
    for res in (0.1, 0.03):
        delta = torch.tensor([[dx, dy, dz] for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)],
                             dtype=torch.float64) * res
        for K in (1, 3, 4186):
            # K voxels whose 27 neighbours are all present and distinct: key k's block of 27, spaced apart
            base = torch.arange(K, dtype=torch.int64) * (1 << 50) + (1 << 43) + (1 << 22) + 1
            keys = torch.sort((base[:, None] + torch.tensor(NEIGHBOUR_OFFSETS)[None, :]).reshape(-1)).values
            s1 = (torch.randn(keys.numel(), 3, generator=g) * 10.0 ** torch.randint(-6, 2, (keys.numel(), 3), generator=g))
            voxels = torch.searchsorted(keys, base)
            s2 = torch.zeros(keys.numel(), 6)
            _, _, _, _, A = neighbour_blocks_cpu(keys, voxels, cols, torch.ones(keys.numel(), dtype=torch.int64), s1, s2, delta)
            pos = torch.searchsorted(keys, (base[:, None] + torch.tensor(NEIGHBOUR_OFFSETS)[None, :]).reshape(-1))
            s1_27 = s1.double()[pos].reshape(K, 27, 3)
            assert np.array_equal(A.numpy().view(np.int64), (s1_27.transpose(1, 2) @ delta).numpy().view(np.int64))


@pytest.mark.parametrize("fraction", [0.5, 1.0])
def test_numba_sample_points_equal_the_torch_path(one_thread, monkeypatch, sim_mapper, fraction):
    """The numba sampling kernel (its draws into a buffer kept between calls) and the blocked torch code (CUDA's
    path, a fresh randn), the same random state: the same bits over two consecutive calls (the buffer reused), on
    the sim map and on a random map of more than one SAMPLE_BLOCK."""
    m = GaussianMapper(GSplatConfig())
    _random_map(m, 2 * mapper_mod.SAMPLE_BLOCK + 17, seed=31)
    for mm in (sim_mapper, m):
        state = mm._gen.get_state()
        new = [mm.sample_points(fraction) for _ in range(2)]
        mm._gen.set_state(state)
        with monkeypatch.context() as mp:
            _torch_path(mp)
            ref = [mm.sample_points(fraction) for _ in range(2)]
        assert not np.array_equal(new[0][0], new[1][0])  # two draws
        for got, exp in zip(new, ref):
            for a, b in zip(got, exp):
                assert a.dtype == b.dtype and np.array_equal(a.view(np.int32), b.view(np.int32))


def _pca_cases(sim_frames) -> list[tuple[Tensor, Tensor]]:
    """(covariance [V, 3, 3] float64, neighbourhood count [V]): sim and random-cloud neighbourhoods, random
    ill-conditioned, zero, identity and NaN covariances, small batches (torch's sqrt is exact on small tensors)."""
    from splatblox_ros.core.gsplat.spawn import voxel_stats

    cases = []
    for pts in _clouds(sim_frames)[:4]:
        vs = voxel_stats(torch.from_numpy(pts), 0.1)
        n, cov = vs.neighbourhood(torch.arange(vs.keys.numel()))
        cases.append((cov, n))
    g = torch.Generator().manual_seed(8)
    A = torch.randn(20_000, 3, 3, generator=g, dtype=torch.float64) * 10.0 ** torch.randint(-4, 2, (20_000, 1, 3), generator=g)
    cov = A @ A.transpose(1, 2)
    cov[:100] = 0.0
    cov[100:200] = torch.eye(3, dtype=torch.float64)
    cov[100, 0, 0] = cov[101, 1, 2] = cov[101, 2, 1] = float("nan")
    n = torch.randint(0, 30, (20_000,), generator=g)
    n[100:102] = 10
    cases += [(cov, n), (cov[:1], n[:1]), (cov[95:105], n[95:105]), (cov[:300], n[:300]), (cov[:0], n[:0])]
    return cases


def test_numba_pca_equals_the_torch_path(monkeypatch, sim_frames):
    """spawn_cpu's PCA shapes and rotations against the torch code (CUDA's path): the same bits, NaN included."""
    from splatblox_ros.core.gsplat.spawn import pca_gaussians

    for cov, n in _pca_cases(sim_frames):
        for min_points in (4, 7):
            new = pca_gaussians(cov, n, 0.01, 0.3, min_points, 0.05)
            with monkeypatch.context() as mp:
                _torch_path(mp)
                ref = pca_gaussians(cov, n, 0.01, 0.3, min_points, 0.05)
            for a, b in zip(new, ref):
                assert a.dtype == b.dtype and torch.equal(_bits(a), _bits(b))


def test_sorted_keys_merged_on_replace_equal_the_sort(one_thread):
    """After replace (evict-and-spawn), the spatial hash merged on CPU equals a sort of all keys; a key that
    repeats leaves it to the sort (the cache is dropped)."""
    m = GaussianMapper(GSplatConfig())
    _random_map(m, 30_000, seed=17)
    g, gen = m.map, torch.Generator().manual_seed(18)
    merged = 0
    for step in range(12):
        g.sorted_keys()
        k = int(torch.randint(1, 5000, (1,), generator=gen))
        slots = torch.randperm(len(g), generator=gen)[:k]
        keys = torch.randint(-10**9, 10**9, (k,), generator=gen) * 977 + 10 * len(g)  # fresh keys, far from the others
        if step % 4 == 3:
            keys[0] = g.voxel_keys[int(slots[-1]) if step % 8 == 3 else int(torch.randint(0, len(g), (1,), generator=gen))]
        rows = {name: getattr(g, name).detach().index_select(0, slots).clone() for name in
                ("means", "log_scales", "quats", "opacity_logits", "costs", "anchors", "cost_anchors", "created_ns",
                 "last_seen_ns", "obs_count")}
        g.replace(slots, voxel_keys=keys, **rows)
        merged += g._sorted_keys is not None
        got = g.sorted_keys()
        ref = torch.sort(g.voxel_keys)
        assert torch.equal(got[0], ref.values) and torch.equal(got[1], ref.indices)
    assert 6 <= merged < 12


def test_numba_replace_equals_the_torch_path(one_thread, monkeypatch, sim_mapper):
    """Row replacement by spawn_cpu's loops and by index_copy_ / index_fill_ (CUDA's path) on two copies of the sim
    map: the same bits in every tensor and Adam moment; autograd's version counters move; bad slots write nothing."""
    import copy

    g = torch.Generator().manual_seed(23)
    new, ref = copy.deepcopy(sim_mapper), copy.deepcopy(sim_mapper)
    n = len(new)
    donor = GaussianMapper(GSplatConfig())
    _random_map(donor, 700, seed=24)
    rows = {k: getattr(donor.map, k).detach() for k in ("means", "log_scales", "quats", "opacity_logits", "costs",
                                                         "anchors", "cost_anchors", "voxel_keys", "created_ns",
                                                         "last_seen_ns", "obs_count", "votes", "vote_sums")}
    for m in (new, ref):  # non-zero moments, so that zeroing the replaced rows shows
        for k in m.map.exp_avg:
            m.map.exp_avg[k].uniform_(0.5, 1.0, generator=torch.Generator().manual_seed(25))
            m.map.exp_avg_sq[k].uniform_(0.5, 1.0, generator=torch.Generator().manual_seed(26))
    slots = torch.randperm(n, generator=g)[:700]
    version = new.map.means._version
    new.map.replace(slots, **rows)
    with monkeypatch.context() as mp:
        _torch_path(mp)
        ref.map.replace(slots, **rows)
    assert new.map.means._version > version
    ns, rs = _map_state(new), _map_state(ref)
    for k in rs:
        a, b = ns[k], rs[k]
        assert torch.equal(_bits(a) if a.is_floating_point() else a, _bits(b) if b.is_floating_point() else b), k
    before = _map_state(new)
    bad = slots[:700].clone()
    bad[-1] = n
    with pytest.raises(IndexError):
        new.map.replace(bad, **rows)
    after = _map_state(new)
    assert all(torch.equal(before[k], after[k]) for k in before)


@pytest.mark.parametrize("descending", [False, True])
def test_first_of_stable_sort_is_the_full_sort(descending):
    from splatblox_ros.core.gsplat.mapper import _first_of_stable_sort

    g = torch.Generator().manual_seed(5)
    cases = [torch.rand(5000, generator=g), torch.randint(0, 40, (5000,), generator=g),  # ties everywhere
             torch.randint(0, 4000, (5000,), generator=g).float(), torch.rand(3, generator=g), torch.zeros(0)]
    nan = torch.rand(2000, generator=g)
    nan[::97] = float("nan")
    cases.append(nan)
    signed = torch.randint(-3, 4, (5000,), generator=g).float()
    signed[signed == 0] = torch.tensor([0.0, -0.0]).repeat(2500)[: int((signed == 0).sum())]  # -0 ties +0
    cases.append(signed)
    for v in cases:
        for k in (0, 1, 7, 100, 1249, 1251, 4999, 6000):
            assert torch.equal(_first_of_stable_sort(v, k, descending), torch.argsort(v, descending=descending, stable=True)[:k])


def _eviction_distances(m: GaussianMapper, T_cam_odom) -> Tensor:
    centre = torch.from_numpy(np.linalg.inv(T_cam_odom)[:3, 3].astype(np.float32))
    return (m.map.means.detach() - centre).norm(dim=1)


def test_evict_order_unchanged(one_thread, sim_frames, sim_mapper):
    """The shipped eviction = the old one with ties (equal distances) in ascending row order: the same distances
    evicted in the same order as the old full unstable sort, the same rows wherever distances are distinct."""
    from splatblox_ros.core.gsplat.keyframes import render_intrinsics

    m = GaussianMapper(GSplatConfig())
    _random_map(m, 30_000, seed=9)
    ties = 0
    for mapper in (sim_mapper, m):
        for _, _, cam, T in sim_frames[:3]:
            T_cam_odom = np.linalg.inv(T)
            intr = render_intrinsics(cam, mapper.cfg.render_width, mapper.cfg.render_height)
            n_out = int((~mapper.in_view(T_cam_odom, intr)).sum())
            d = _eviction_distances(mapper, T_cam_odom)
            for n in sorted({1, 10, 500, max(n_out - 3, 1), n_out, n_out + 1, n_out + 700, len(mapper)}):
                got = mapper._evict(n, T_cam_odom, intr)
                assert torch.equal(got, _ref_evict(mapper, n, T_cam_odom, intr, stable=True)), n
                old = _ref_evict(mapper, n, T_cam_odom, intr)
                assert torch.equal(d[got], d[old])
                same_rows = torch.equal(got, old)
                ties += not same_rows
                assert same_rows or bool((d[got][:-1] == d[got][1:]).any())  # rows differ only where distances tie
    assert ties > 0  # the sim map's voxel centroids tie: the tie order is exercised
    # ties in the distance (duplicated means) go in ascending row order
    dup = GaussianMapper(GSplatConfig())
    _random_map(dup, 4000, seed=2)
    with torch.no_grad():
        dup.map.means[2000:] = dup.map.means[:2000]
    T = np.eye(4)
    for n in (5, 300, 3000):
        got = dup._evict(n, T, (80.0, 80.0, 79.5, 59.5))
        assert torch.equal(got, _ref_evict(dup, n, T, (80.0, 80.0, 79.5, 59.5), stable=True))
        d = _eviction_distances(dup, T)
        assert torch.equal(d[got], d[_ref_evict(dup, n, T, (80.0, 80.0, 79.5, 59.5))])


@pytest.mark.parametrize("estimator", ["votes", "mean"])
def test_integrate_and_optimise_unchanged(one_thread, monkeypatch, sim_frames, estimator):
    """The whole spawn (with eviction at the cap, weights, both estimators) and optimisation, shipped vs replaced code."""
    cfg = GSplatConfig(max_gaussians=5000, spawn_resolution=0.08, cost_estimator=estimator, max_iterations=2,
                       rasterizer="torch")  # (the optimisation's renders bit for bit: the torch compositing)
    weights = np.random.default_rng(3).uniform(0.0, 1.0, sim_frames[0][1].shape).astype(np.float32)

    def run():
        m = GaussianMapper(cfg)
        stats = []
        for k, (pts, cost, cam, T) in enumerate(sim_frames * 2):
            stats.append(m.integrate(pts + np.float32(0.011 * (k // len(sim_frames))), k, cost, cam, T,
                                     weight_image=weights if k % 3 == 1 else None))
            m.optimise(budget_s=1e9)
        return m, stats

    new, new_stats = run()
    _use_reference_spawn(monkeypatch)
    ref, ref_stats = run()
    monkeypatch.undo()
    assert sum(s.n_evicted for s in new_stats) > 1000 and sum(s.n_updated for s in new_stats) > 1000
    for a, b in zip(new_stats, ref_stats):
        assert (a.n_spawned, a.n_updated, a.n_evicted, a.n_gaussians) == (b.n_spawned, b.n_updated, b.n_evicted, b.n_gaussians)
    ns, rs = _map_state(new), _map_state(ref)
    for k in rs:
        assert torch.equal(ns[k], rs[k]), k
    for a, b in zip(new.sample_points(1.0), ref.sample_points(1.0)):
        assert np.array_equal(a, b)


def test_pca_handedness_unchanged():
    """Random covariances (ill-conditioned, degenerate, and a NaN one) give the old scales and rotations."""
    from splatblox_ros.core.gsplat.spawn import pca_gaussians

    g = torch.Generator().manual_seed(8)
    A = torch.randn(20_000, 3, 3, generator=g, dtype=torch.float64) * 10.0 ** torch.randint(-4, 2, (20_000, 1, 3), generator=g)
    cov = A @ A.transpose(1, 2)
    cov[:100] = 0.0
    cov[100:200] = torch.eye(3, dtype=torch.float64)
    cov[100, 0, 0] = cov[101, 1, 2] = cov[101, 2, 1] = float("nan")  # (in a full matrix eigh raises, old and new)
    n = torch.randint(0, 30, (20_000,), generator=g)
    n[100:102] = 10
    for a, b in zip(pca_gaussians(cov, n, 0.01, 0.3, 4, 0.05), _ref_pca_gaussians(cov, n, 0.01, 0.3, 4, 0.05)):
        assert torch.equal(a.isnan(), b.isnan()) and torch.equal(a.nan_to_num(), b.nan_to_num())  # NaN where NaN was


def _ref_resample(self, cost_image, camera):
    img = np.asarray(cost_image, dtype=np.float32)
    f, flat, inside = self._table(camera)
    hd, wd = camera.height // f, camera.width // f
    if f > 1:
        blocks = img[: hd * f, : wd * f].reshape(hd, f, wd, f)
        valid = np.isfinite(blocks)
        n = valid.sum(axis=(1, 3))
        s = np.where(valid, blocks, 0.0).sum(axis=(1, 3))
        with np.errstate(invalid="ignore", divide="ignore"):
            img = np.where(n > 0, s / np.maximum(n, 1), np.nan).astype(np.float32)
    out = img.reshape(-1)[flat]
    out[~inside] = np.nan
    return out.reshape(self.height, self.width)


def test_cost_image_resampling_unchanged(sim_frames):
    from splatblox_ros.core.camera import CameraModel
    from splatblox_ros.core.gsplat.keyframes import CostImageResampler

    rng = np.random.default_rng(12)
    cases = [(cost, cam, 160, 120) for _, cost, cam, _ in sim_frames]
    for f in range(1, 11):  # box factors 1 .. 10 (numpy sums pairwise from 8)
        cam = CameraModel.from_fov(64 * f + 5, 48 * f + 3, 80.0, D=(-0.05, 0.01, 0.0, 0.0, 0.0))
        img = (rng.standard_normal((cam.height, cam.width)) * 10.0 ** rng.integers(-3, 3, (cam.height, cam.width)))
        img = img.astype(np.float32)
        img[rng.random(img.shape) < 0.3] = np.nan
        cases.append((img, cam, 64, 48))
    for img, cam, w, h in cases:
        r = CostImageResampler(w, h)
        new, ref = r(img, cam), _ref_resample(r, img, cam)
        assert new.dtype == ref.dtype and np.array_equal(new, ref, equal_nan=True)


def _bits(t: Tensor) -> Tensor:
    """The bit patterns of a float tensor (tells -0 from +0 and NaN payloads apart, as torch.equal does not)."""
    return t.contiguous().view(torch.int64 if t.dtype == torch.float64 else torch.int32)


def test_pca_skips_eigh_of_sparse_neighbourhoods_bit_for_bit(sim_frames):
    """Neighbourhoods with fewer than pca_min_points take the identity without eigh: LAPACK's eigh of it is exact
    (eigenvalues 1, eigenvectors I, to the bit), so scales and rotations keep their bits, signed zeros included."""
    from splatblox_ros.core.gsplat.spawn import pca_gaussians, voxel_stats

    e, v = torch.linalg.eigh(torch.eye(3, dtype=torch.float64).expand(5, 3, 3))
    assert torch.equal(_bits(e), _bits(torch.ones(5, 3, dtype=torch.float64)))
    assert torch.equal(_bits(v), _bits(torch.eye(3, dtype=torch.float64).expand(5, 3, 3)))
    cases = []
    for pts in _clouds(sim_frames)[:3]:
        vs = voxel_stats(torch.from_numpy(pts), 0.1)
        n, cov = vs.neighbourhood(torch.arange(vs.keys.numel()))
        cases.append((cov, n))
    g = torch.Generator().manual_seed(21)
    A = torch.randn(5000, 3, 3, generator=g, dtype=torch.float64)
    cases.append((A @ A.transpose(1, 2), torch.randint(0, 8, (5000,), generator=g)))
    cases.append((cases[-1][0][:10], torch.zeros(10, dtype=torch.int64)))  # all sparse: no eigh at all
    for cov, n in cases:
        for min_points in (4, 7):
            new = pca_gaussians(cov, n, 0.01, 0.3, min_points, 0.05)
            ref = _ref_pca_gaussians(cov, n, 0.01, 0.3, min_points, 0.05)
            for a, b in zip(new, ref):
                assert torch.equal(_bits(a), _bits(b))


def test_adam_step_and_constraints_unchanged(one_thread, sim_frames, sim_mapper):
    """One backward on the sim map's views, then the masked Adam step and the constraints on the visible rows:
    the shipped and the replaced code leave the same bits in every parameter, moment and step count."""
    import copy

    m = sim_mapper
    lrs = {"means": 1e-2, "log_scales": 5e-2, "quats": 1e-2, "opacity_logits": 5e-1, "costs": 2.5e-1}  # big steps: clamps bite
    for T, intr in _views(sim_frames, m)[:3]:
        maps = []
        for ref in (False, True):
            mm = copy.deepcopy(m)
            mm.map.zero_grad()
            out = mm._render(T, intr)
            (out.cost.square().sum() - out.alpha.sum()).backward()
            rows = torch.nonzero(out.visible).squeeze(1)
            assert rows.numel() > 100
            for _ in range(2):  # the second step sees non-zero moments and step counts
                (_ref_adam_step_rows if ref else type(mm.map).adam_step_rows)(mm.map, rows, lrs, 0.9, 0.999, 1e-15)
                (_ref_constrain if ref else type(mm)._constrain)(mm, rows)
            maps.append(_map_state(mm))
        for k in maps[0]:
            assert torch.equal(_bits(maps[0][k]) if maps[0][k].is_floating_point() else maps[0][k],
                               _bits(maps[1][k]) if maps[1][k].is_floating_point() else maps[1][k]), k


def _ref_point_costs(pts, image, camera, T_cam_odom):
    from splatblox_ros.core.transforms import apply

    uv, in_image = camera.project(apply(T_cam_odom, pts))
    uv = np.where(in_image[:, None], uv, 0.0)
    ui = np.clip(np.rint(uv[:, 0]), 0, camera.width - 1).astype(np.int64)
    vi = np.clip(np.rint(uv[:, 1]), 0, camera.height - 1).astype(np.int64)
    return image[vi, ui], in_image


def test_one_projection_serves_cost_and_weight_images(sim_frames):
    """integrate projects a scan once for its cost and weight images (was once per image): the same values."""
    from splatblox_ros.core.gsplat.mapper import _point_pixels

    rng = np.random.default_rng(4)
    for pts, cost, cam, T in sim_frames:
        T_cam_odom = np.linalg.inv(T)
        p = pts.astype(np.float64)
        p = np.concatenate([p, rng.normal(0.0, 30.0, (2000, 3)) + p[:1]])  # points behind and beside the camera too
        weight = rng.uniform(-0.2, 1.2, cost.shape).astype(np.float32)
        weight[rng.random(cost.shape) < 0.1] = np.nan
        pixel, inside = _point_pixels(p, cam, T_cam_odom)
        for img in (cost, weight):
            ref, ref_inside = _ref_point_costs(p, img, cam, T_cam_odom)
            assert np.array_equal(inside, ref_inside) and inside.any() and not inside.all()
            assert np.array_equal(img.reshape(-1)[pixel], ref, equal_nan=True)

# ------------------------------------------------------- GaussianMapper.optimise split (issue #21)
def _ref_optimise(self, budget_s: float | None = None):
    """``GaussianMapper.optimise`` in one piece, as before it was split into _iteration_batch,
    _plan_iteration, _no_plan and _step (the statements are the same, in the same order)."""
    cfg = self.cfg
    budget = cfg.update_budget_s if budget_s is None else float(budget_s)
    t0 = time.perf_counter()
    nan = float("nan")
    if not self.keyframes:
        return mapper_mod.OptimiseStats(0, nan, nan, 0, 0.0, stop="no_keyframes")
    if len(self.map) == 0:
        return mapper_mod.OptimiseStats(0, nan, nan, 0, 0.0, stop="empty_map")
    if budget <= 0:
        return mapper_mod.OptimiseStats(0, nan, nan, 0, 0.0, stop="no_budget")
    lrs = {
        "means": cfg.lr_means, "log_scales": cfg.lr_log_scales, "quats": cfg.lr_quats,
        "opacity_logits": cfg.lr_opacity, "costs": cfg.lr_cost,
    }
    losses: list[float] = []
    updated = torch.zeros(len(self.map), dtype=torch.bool, device=self.device)
    tables: dict[int, tuple[Tensor, Tensor]] = {}  # keyframe id -> its work table (once per call)
    n_map = len(self.map)
    predicted_s, pixels, full_views = 0.0, 0, 0
    stop, next_ms = "max_iterations", nan
    full_px = cfg.render_width * cfg.render_height
    while len(losses) < cfg.max_iterations:
        ti = time.perf_counter()
        batch = [self.keyframes[-1]]
        older = len(self.keyframes) - 1
        k = min(cfg.keyframes_per_iteration - 1, older)
        if k > 0:
            batch += [self.keyframes[i] for i in self._rng.choice(older, size=k, replace=False)]
        plan: list = []
        pairs = 0.0
        predicted = 0.0
        if self.cost_model.s_pair is None:
            # Nothing timed yet: a probe to measure the rates, the newest keyframe's largest
            # window with at most one projection's worth of pairs (or its smallest).
            kf = batch[0]
            tables[id(kf)] = self._work_table(kf)
            choice = self._choose_window(tables[id(kf)], float(max(n_map, 1)))
            choice = choice or self._choose_window(tables[id(kf)], float("inf"), smallest_only=True)
            if choice is None:
                stop = "nothing_in_view"  # no Gaussian covers a valid pixel of the newest keyframe
                break
            plan.append((kf, choice[0], choice[1]))
            pairs = choice[1]
        else:
            # Plan the iteration: a window per keyframe that fits its share of the time left;
            # if none fits, the newest keyframe alone with all of it.
            plan, pairs, predicted = self._plan(batch, tables, budget - (ti - t0), n_map)
            if not plan and len(batch) > 1:
                plan, pairs, predicted = self._plan(batch[:1], tables, budget - (time.perf_counter() - t0), n_map)
        if not plan:
            seen = [tables[id(kf)] for kf in batch if id(kf) in tables]
            if seen and len(seen) == len(batch) and all(t[1].numel() == 0 for t in seen):
                stop = "nothing_in_view"  # no Gaussian covers a valid pixel of these keyframes
                break
            stop = "budget"
            cm = self.cost_model
            if not losses and cm.s_pair is not None:
                smallest = self._window_sizes()[-1]
                min_pairs = float(seen[0][0][-1, -1]) * smallest[0] * smallest[1] / full_px if seen else 0.0
                next_ms = 1e3 * ((not seen) * cm.pass_s(n_map) + cm.render_s(n_map) + cm.s_pair * min_pairs)
                cm.decay()
            break
        tr = time.perf_counter()  # the footprint passes are timed on their own
        self.map.zero_grad()
        visible = torch.zeros(n_map, dtype=torch.bool, device=self.device)
        total = 0.0
        for kf, window, _ in plan:  # a handful of keyframes per iteration
            out = self._render(kf.T_cam_odom, kf.intrinsics, window)
            if window is None:
                target, valid, support = kf.target, kf.valid, kf.support
                full_views += 1
            else:
                u0, v0, w, h = window
                target, valid, support = (im[v0 : v0 + h, u0 : u0 + w] for im in (kf.target, kf.valid, kf.support))
            pixels += int(valid.numel())
            loss, _, _, _ = self._loss(out, target, valid, support)
            (loss / len(plan)).backward()
            visible |= out.visible
            total += float(loss.detach()) / len(plan)
        rows = torch.nonzero(visible).squeeze(1)
        self.map.adam_step_rows(rows, lrs, cfg.adam_beta1, cfg.adam_beta2, cfg.adam_eps)
        self._constrain(rows)
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        updated |= visible
        losses.append(total)
        predicted_s += predicted
        self.cost_model.iteration_timed(time.perf_counter() - tr, len(plan), pairs, n_map, max(p for *_, p in plan))
    return mapper_mod.OptimiseStats(
        len(losses),
        losses[0] if losses else nan,
        losses[-1] if losses else nan,
        int(updated.sum()),
        1e3 * (time.perf_counter() - t0),
        predicted_ms=1e3 * predicted_s,
        pixels=pixels,
        full_views=full_views,
        stop=stop,
        next_ms=next_ms,
    )


@pytest.mark.parametrize("budget_s", [3600.0, 1e-6])
def test_split_optimise_equals_the_one_piece_version(one_thread, sim_mapper, budget_s):
    """Two copies of a simulator map, the same keyframes and random state: the split ``optimise``
    and the one-piece one give the same parameters, Adam state, statistics and next random draws
    (a huge budget: every iteration runs, deterministically; a tiny one: the budget stop)."""
    import copy

    new, old = copy.deepcopy(sim_mapper), copy.deepcopy(sim_mapper)
    for _ in range(2):  # the first call probes (no rate yet), the second plans from the cost model
        got = new.optimise(budget_s)
        exp = _ref_optimise(old, budget_s)
        for f in ("iterations", "loss_first", "loss_last", "n_updated", "pixels", "full_views", "stop"):
            a, b = getattr(got, f), getattr(exp, f)
            assert a == b or (a != a and b != b), (f, a, b)  # NaN == NaN here
    assert got.stop == ("max_iterations" if budget_s > 1 else "budget")
    for k in ("means", "log_scales", "quats", "opacity_logits", "costs"):
        assert torch.equal(getattr(new.map, k), getattr(old.map, k)), k
    assert new._rng.random() == old._rng.random()
