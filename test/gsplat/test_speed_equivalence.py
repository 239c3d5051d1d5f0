"""Issue #22's speed-ups of the splat core give the outputs of the code they replaced.

Each ``_ref_*`` below is the replaced implementation, copied here verbatim (it ships nowhere else);
each test runs it and the shipped code on inputs the code did not make for itself: simulator scans
and cost images of scenario S4 (``splatblox_ros.sim``) and random Gaussians, and asks for the same
bits (``torch.equal`` / ``np.array_equal``) unless a comment says why a tolerance is needed.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig
from splatblox_ros.core.gsplat.geometry import quat_to_rotmat


# ------------------------------------------------------------------ inputs
@pytest.fixture(scope="module")
def sim_frames():
    """Five S4 frames at poses around the start: (points_odom [N, 3] float32, cost image, camera, T_odom_cam)."""
    from splatblox_ros.core.robot import load_robot
    from splatblox_ros.core.transforms import apply
    from splatblox_ros.sim import CLASS_TABLE, SKY_ID
    from splatblox_ros.sim.scenarios import make_scenario

    robot = load_robot("ghost")
    sc = make_scenario("S4", 0, robot)
    w, cam = sc.world, robot.camera_model()
    x0, y0, _ = sc.start
    rng = np.random.default_rng(7)
    frames = []
    for k in range(5):
        w.place_robot(robot, x0 + 0.6 * k, y0 + rng.uniform(-1.0, 1.0), rng.uniform(-0.6, 0.6))
        scan = w.lidar_scan(w.T_odom_lidar, k * 100_000_000)
        pts = np.stack([scan["x"], scan["y"], scan["z"]], -1).reshape(-1, 3)
        pts = apply(w.T_odom_lidar, pts[np.isfinite(pts).all(axis=1)]).astype(np.float32)
        fr = w.render(cam, w.T_odom_camera, k * 100_000_000)
        cost = CLASS_TABLE.cost[fr.class_id].astype(np.float32)
        cost[fr.class_id == SKY_ID] = np.nan
        frames.append((pts, cost, cam, w.T_odom_camera.copy()))
    return frames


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
    m = GaussianMapper(GSplatConfig(max_gaussians=6000, spawn_resolution=0.1, max_iterations=2))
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


def test_sample_points_unchanged_sim_map(one_thread, sim_mapper):
    gen = torch.Generator()
    gen.set_state(sim_mapper._gen.get_state())
    new = sim_mapper.sample_points(1.0)
    ref = _ref_sample_points(sim_mapper, 1.0, gen)
    assert len(sim_mapper) > 1000
    for a, b in zip(new, ref):
        assert np.array_equal(a, b)
