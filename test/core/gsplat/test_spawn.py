"""Spawning: PCA shapes, the spatial hash (no duplicates, repeat observations), cost sampling, opacity weighting."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig
from splatblox_ros.core.gsplat.geometry import quat_to_rotmat
from splatblox_ros.core.gsplat.spawn import pca_gaussians, voxel_stats

# A camera at the odom origin looking along +x (optical z = odom x, optical x = -odom y, optical y = -odom z).
T_ODOM_CAM = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=float)
CAMERA = CameraModel.from_fov(64, 48, 90.0)


def _wall(x: float = 4.0, half: float = 1.0, step: float = 0.02) -> np.ndarray:
    """Points [N, 3] on a vertical wall x = const facing the camera."""
    y, z = np.meshgrid(np.arange(-half, half, step), np.arange(-half * 0.7, half * 0.7, step))
    return np.stack([np.full(y.size, x), y.ravel(), z.ravel()], axis=1).astype(np.float32)


def test_pca_flat_on_planes_elongated_on_lines():
    g = torch.Generator().manual_seed(0)
    plane = torch.rand(4000, 3, generator=g, dtype=torch.float64) * torch.tensor([2.0, 2.0, 0.0], dtype=torch.float64)
    line = torch.zeros(400, 3, dtype=torch.float64)
    line[:, 1] = torch.linspace(0, 2.0, 400, dtype=torch.float64)
    line[:, 0] = 10.0
    for pts, check in ((plane, "plane"), (line, "line")):
        vs = voxel_stats(pts, 0.1)
        nb_count, nb_cov = vs.neighbourhood(torch.arange(vs.keys.numel()))
        scales, quats = pca_gaussians(nb_cov, nb_count, 0.01, 0.3, 4, 0.05)
        R = quat_to_rotmat(quats)
        assert torch.allclose(torch.linalg.det(R), torch.ones(len(R), dtype=R.dtype), atol=1e-6)
        c = vs.centroid
        # Voxels whose whole 3x3x3 neighbourhood lies on the structure (away from its ends).
        interior = (c[:, 1] > 0.15) & (c[:, 1] < 1.85) & (nb_count > 8)
        if check == "plane":
            interior &= (c[:, 0] > 0.15) & (c[:, 0] < 1.85)
        s = scales[interior]
        if check == "plane":
            # Smallest axis clamped to min_scale and along the normal z; the other two ~ the 0.3 m neighbourhood's spread.
            assert torch.all(s[:, 0] == 0.01)
            assert torch.all(R[interior][:, 2, 0].abs() > 0.99)
            assert torch.all(s[:, 1:] > 0.06) and torch.all(s[:, 1:] < 0.12)
        else:
            assert torch.all(s[:, :2] == 0.01)
            assert torch.all(R[interior][:, 1, 2].abs() > 0.99)  # longest axis along y
            assert torch.all(s[:, 2] > 0.06)


def test_too_few_neighbours_give_isotropic_gaussians():
    pts = torch.tensor([[0.0, 0.0, 0.0], [5.0, 5.0, 5.0]], dtype=torch.float64)
    vs = voxel_stats(pts, 0.1)
    nb_count, nb_cov = vs.neighbourhood(torch.arange(2))
    scales, _ = pca_gaussians(nb_cov, nb_count, 0.01, 0.3, 4, 0.05)
    assert torch.allclose(scales, torch.full_like(scales, 0.05))


@pytest.mark.parametrize("estimator", ["votes", "mean"])
def test_spawn_once_per_voxel_and_update_on_repeat(estimator):
    cfg = GSplatConfig(spawn_resolution=0.1, cost_count_cap=1000, cost_estimator=estimator)
    m = GaussianMapper(cfg)
    pts = _wall()
    img = np.full((48, 64), 0.2, dtype=np.float32)
    s1 = m.integrate(pts, 1, img, CAMERA, T_ODOM_CAM)
    keys = m.map.voxel_keys.clone()
    assert s1.n_spawned == len(m) > 100 and s1.n_updated == 0
    assert torch.unique(keys).numel() == keys.numel()
    obs = m.map.obs_count.clone()
    # The same wall again with another cost: nothing new, every Gaussian updated with a running mean.
    s2 = m.integrate(pts, 2, np.full((48, 64), 0.8, dtype=np.float32), CAMERA, T_ODOM_CAM)
    assert s2.n_spawned == 0 and s2.n_updated == len(m) == s1.n_spawned
    assert torch.equal(m.map.voxel_keys, keys)
    if estimator == "mean":
        np.testing.assert_allclose(m.map.costs.detach().numpy(), 0.5, atol=1e-5)  # equal point counts: the mean of 0.2, 0.8
    else:  # one view each: the upper median (the higher cost of a tie); a third view decides
        np.testing.assert_allclose(m.map.costs.detach().numpy(), 0.8, atol=1e-6)
        torch.testing.assert_close(m.map.votes.sum(1), torch.full((len(m),), 2.0))
    assert torch.equal(m.map.obs_count, 2 * obs)
    assert torch.all(m.map.last_seen_ns == 2) and torch.all(m.map.created_ns == 1)
    m.integrate(pts, 3, img, CAMERA, T_ODOM_CAM)
    expected = 0.4 if estimator == "mean" else 0.2  # (0.2 + 0.8 + 0.2) / 3 points each, or two views of three
    np.testing.assert_allclose(m.map.costs.detach().numpy(), expected, atol=1e-5)


def test_cost_sampled_at_the_projected_pixel_and_nan_skipped():
    m = GaussianMapper(GSplatConfig())
    img = np.full((48, 64), np.nan, dtype=np.float32)
    img[:, 32:] = 0.9  # right half of the image known: odom y < 0 on the wall
    stats = m.integrate(_wall(), 0, img, CAMERA, T_ODOM_CAM)
    assert 0 < stats.n_with_cost < stats.n_in_image
    means = m.map.means.detach().numpy()
    assert np.all(means[:, 1] < 0.06)  # nothing spawned from the unknown half (one voxel of slack at the border)
    np.testing.assert_allclose(m.map.costs.detach().numpy(), 0.9, atol=1e-6)


def test_initial_opacity_weighted_by_cost():
    cfg = GSplatConfig(initial_opacity=0.8, opacity_cost_weight=0.5)
    m = GaussianMapper(cfg)
    img = np.zeros((48, 64), dtype=np.float32)
    img[:, 32:] = 1.0
    m.integrate(_wall(), 0, img, CAMERA, T_ODOM_CAM)
    op = m.map.opacities.detach().numpy()
    c = m.map.costs.detach().numpy()
    np.testing.assert_allclose(op, 0.8 * (0.5 + 0.5 * c), rtol=1e-5)
    assert op.min() < 0.45 and op.max() > 0.75


def test_spawn_uses_the_camera_distortion():
    """With strong barrel distortion the image border maps to other rays; costs must follow camera.project."""
    cam = CameraModel(64, 48, np.array([[30.0, 0, 31.5], [0, 30.0, 23.5], [0, 0, 1]]), np.array([-0.3, 0.08, 0, 0, 0]))
    img = np.tile(np.linspace(0.0, 1.0, 64, dtype=np.float32), (48, 1))  # cost = column / 63
    m = GaussianMapper(GSplatConfig(spawn_resolution=0.05))
    pts = _wall(x=2.0, half=3.0, step=0.05)
    m.integrate(pts, 0, img, cam, T_ODOM_CAM)
    means = m.map.means.detach().numpy().astype(np.float64)
    pts_cam = (np.linalg.inv(T_ODOM_CAM) @ np.c_[means, np.ones(len(means))].T).T[:, :3]
    uv, ok = cam.project(pts_cam)
    expected = np.clip(uv[ok, 0] / 63.0, 0, 1)
    # Voxel centroids average a few pixels: agree to about a column, much closer than without distortion.
    err = np.abs(m.map.costs.detach().numpy()[ok] - expected)
    assert np.percentile(err, 90) < 0.02
    uv_pin, ok_pin = CameraModel(64, 48, cam.K, np.zeros(5)).project(pts_cam)
    both = ok & ok_pin
    naive = np.abs(m.map.costs.detach().numpy()[both] - np.clip(uv_pin[both, 0] / 63.0, 0, 1))
    assert np.percentile(naive, 90) > 3 * np.percentile(err, 90)


def test_malformed_input_raises_value_error():
    m = GaussianMapper(GSplatConfig())
    img = np.zeros((48, 64), dtype=np.float32)
    with pytest.raises(ValueError, match="points_odom"):
        m.integrate(np.zeros((10, 2)), 0, img, CAMERA, T_ODOM_CAM)
    with pytest.raises(ValueError, match="cost_image"):
        m.integrate(_wall(), 0, np.zeros((10, 10), dtype=np.float32), CAMERA, T_ODOM_CAM)
    bad = T_ODOM_CAM.copy()
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="T_odom_cam"):
        m.integrate(_wall(), 0, img, CAMERA, bad)
    # NaN points are dropped, not fatal.
    pts = _wall()
    pts[:10] = np.nan
    assert m.integrate(pts, 0, img, CAMERA, T_ODOM_CAM).n_points == len(pts) - 10
