"""The eviction's view test on CPU (spawn_cpu.in_view_cpu) against the torch code it replaces (issue #22).

``GaussianMapper.in_view`` on CPU runs one numba loop over the map; with ``spawn_cpu.ENABLED`` off
it runs the torch code (``means @ R^T + t``, the pixel of each mean, the enlarged image and the
depths), which stays the path of other devices. The loop does the same float32 operations in the
same order (torch's matmul sums left to right, its Python scalars are rounded to float32), so the
masks are equal (``torch.equal``). Inputs: the Gaussians a mapper spawned from simulator scans of
scenario S4 (``splatblox_ros.sim``) from the simulator's camera poses, and random Gaussians around
the camera, some just on the enlarged image's edges and at the depth limits.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig, spawn_cpu
from splatblox_ros.core.gsplat.keyframes import render_intrinsics
from splatblox_ros.core.transforms import pose2d
from test.core.gsplat.synthetic import s4_frames

pytest.importorskip("numba")


def _both(m: GaussianMapper, T_cam_odom, intr, monkeypatch) -> tuple[torch.Tensor, torch.Tensor]:
    new = m.in_view(T_cam_odom, intr)
    with monkeypatch.context() as mp:
        mp.setattr(spawn_cpu, "ENABLED", False)
        ref = m.in_view(T_cam_odom, intr)
    return new, ref


@pytest.mark.parametrize("margin", [0.2, 0.0])
def test_sim_map_in_view_is_bit_identical(one_thread, monkeypatch, margin):
    frames = s4_frames(4, seed=3)
    m = GaussianMapper(GSplatConfig(max_gaussians=8000, spawn_resolution=0.1, view_margin=margin))
    for k, (pts, cost, cam, T) in enumerate(frames):
        m.integrate(pts, k, cost, cam, T)
    seen = 0
    for _, _, cam, T in frames:
        new, ref = _both(m, np.linalg.inv(T), render_intrinsics(cam, m.cfg.render_width, m.cfg.render_height), monkeypatch)
        assert new.dtype == torch.bool and torch.equal(new, ref)
        seen += int(ref.sum())
    assert 0 < seen < 4 * len(m)


def test_random_map_in_view_is_bit_identical(one_thread, monkeypatch):
    m = GaussianMapper(GSplatConfig(view_max_depth=8.0))
    g = torch.Generator().manual_seed(4)
    n = 20_000
    means = torch.randn(n, 3, generator=g) * torch.tensor([6.0, 4.0, 5.0]) + torch.tensor([0.0, 0.0, 3.0])
    # means on the enlarged image's edges and the depth limits (the comparisons' ties)
    fx, fy, cx, cy = 80.0, 80.0, 79.5, 59.5
    z = torch.tensor([0.1, 8.0, 2.0, 3.0, 2.5, 4.0])
    u = torch.tensor([10.0, 10.0, -0.5 - 32.0, 159.5 + 32.0, 50.0, 50.0])
    v = torch.tensor([10.0, 10.0, 20.0, 20.0, -0.5 - 24.0, 119.5 + 24.0])
    edge = torch.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], 1)
    means = torch.cat([means, edge])
    costs = torch.rand(means.shape[0], generator=g)
    k = means.shape[0]
    m.map.append(means=means, log_scales=torch.full((k, 3), -3.0), quats=torch.tensor([[0.0, 0.0, 0.0, 1.0]]).repeat(k, 1),
                 opacity_logits=torch.zeros(k), costs=costs, anchors=means.clone(), cost_anchors=costs.clone(),
                 voxel_keys=torch.arange(k), created_ns=torch.zeros(k, dtype=torch.int64),
                 last_seen_ns=torch.zeros(k, dtype=torch.int64), obs_count=torch.ones(k, dtype=torch.int64))
    rng = np.random.default_rng(0)
    for T in [np.eye(4)] + [_random_pose(rng) for _ in range(3)]:
        new, ref = _both(m, T, (fx, fy, cx, cy), monkeypatch)
        assert torch.equal(new, ref) and 0 < int(ref.sum()) < k


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    return np.linalg.inv(pose2d(*rng.uniform(-1.0, 1.0, 3), z=rng.uniform(-0.5, 0.5)))
