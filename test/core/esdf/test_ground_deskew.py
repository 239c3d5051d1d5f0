"""The ground estimator on uneven terrain, its helpers, and scan motion compensation."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.esdf import GroundConfig, bilinear, deskew, estimate_ground, knot_times, slope_cone
from splatblox_ros.core.grid import Grid2D
from test.core.esdf.scene import pose


def _terrain(x, y):
    return 0.3 * np.sin(x / 3.0) + 0.2 * np.cos(y / 4.0) + 0.05 * x  # rolling, up to ~10 degrees


def _cloud(rng, n=60000, extent=10.0):
    xy = rng.uniform(-extent, extent, size=(n, 2))
    z = _terrain(xy[:, 0], xy[:, 1]) + rng.normal(0, 0.01, n)
    ground = np.c_[xy, z]
    # boxes standing on the terrain: 1.2 x 1.2 m footprints, walls and roofs sampled, no ground inside
    boxes = [(3.0, 3.0), (-5.0, 2.0), (1.0, -6.0)]
    pts = [ground[~np.any([(np.abs(xy[:, 0] - bx) < 0.6) & (np.abs(xy[:, 1] - by) < 0.6) for bx, by in boxes], axis=0)]]
    for bx, by in boxes:
        u = rng.uniform(-0.6, 0.6, size=(3000, 2))
        base = _terrain(bx, by)
        roof = np.c_[u[:, 0] + bx, u[:, 1] + by, np.full(3000, base + 1.5)]
        side = np.c_[np.full(2000, bx - 0.6), rng.uniform(by - 0.6, by + 0.6, 2000), base + rng.uniform(0.3, 1.5, 2000)]
        pts += [roof, side]
    return np.concatenate(pts).astype(np.float32), boxes


def test_estimate_ground_on_uneven_terrain_ignores_obstacle_tops() -> None:
    rng = np.random.default_rng(3)
    pts, boxes = _cloud(rng)
    spec = Grid2D.centred((0.0, 0.0), 16.0, 16.0, 0.05)
    g = estimate_ground(pts, spec, GroundConfig())
    assert g.shape == spec.shape and g.origin == spec.origin and g.resolution == spec.resolution
    X, Y = g.cell_centres()
    err = np.abs(g.data - _terrain(X, Y))
    assert np.isfinite(g.data).all()
    on_box = np.any([(np.abs(X - bx) < 0.6) & (np.abs(Y - by) < 0.6) for bx, by in boxes], axis=0)
    assert np.percentile(err[~on_box], 99) < 0.04
    assert err[~on_box].max() < 0.1
    assert err[on_box].max() < 0.2  # roofs at 1.5 m and walls are not ground: filled from around


def test_flat_plane_fit_is_not_biased_by_a_low_quantile_on_a_slope() -> None:
    rng = np.random.default_rng(1)
    xy = rng.uniform(-8, 8, size=(40000, 2))
    s = np.tan(np.deg2rad(25.0))
    pts = np.c_[xy, s * xy[:, 0]].astype(np.float32)
    spec = Grid2D.centred((0.0, 0.0), 12.0, 12.0, 0.1)
    g = estimate_ground(pts, spec)
    X, _ = g.cell_centres()
    np.testing.assert_allclose(g.data, s * X, atol=0.01)


def test_estimate_ground_far_from_any_point_is_nan() -> None:
    pts = np.array([[0.0, 0.0, 1.0], [0.1, 0.1, 1.0], [0.2, 0.0, 1.0]], dtype=np.float32)
    spec = Grid2D.centred((0.0, 0.0), 20.0, 20.0, 0.5)
    g = estimate_ground(pts, spec, GroundConfig(fill_radius=2.0))
    X, Y = g.cell_centres()
    r = np.hypot(X, Y)
    assert np.allclose(g.data[r < 1.0], 1.0, atol=1e-3)
    assert np.isnan(g.data[r > 3.0]).all()


def test_slope_cone_is_the_lower_envelope() -> None:
    z = np.full((5, 7), np.nan, dtype=np.float32)
    z[2, 3] = 1.0
    z[0, 0] = 5.0
    b = slope_cone(z, step=0.1)
    assert b[2, 3] == pytest.approx(1.0)
    assert b[2, 4] == pytest.approx(1.1)
    assert b[3, 4] == pytest.approx(1.0 + 0.1 * np.sqrt(2), abs=1e-5)
    assert b[0, 0] == pytest.approx(1.0 + 0.1 * (2 * np.sqrt(2) + 1), abs=1e-5)  # 5.0 is above the cone
    assert np.isnan(slope_cone(np.full((3, 3), np.nan, np.float32), 0.1)).all()


def test_bilinear_is_exact_on_planes_and_nan_aware() -> None:
    yy, xx = np.mgrid[0:6, 0:8]
    vals = (0.5 * xx - 0.25 * yy + 1.0).astype(np.float32) * 0.2
    q = np.array([[0.13, 0.77], [0.9, 0.41], [1.37, 0.2]])
    np.testing.assert_allclose(bilinear(vals, (0.0, 0.0), 0.2, q), (0.5 * q[:, 0] / 0.2 - 0.25 * q[:, 1] / 0.2 + 1) * 0.2, atol=1e-6)
    vals2 = vals.copy()
    vals2[:, 1:] = np.nan
    assert bilinear(vals2, (0.0, 0.0), 0.2, np.array([[0.1, 0.3]]))[0] == pytest.approx(vals[1, 0] * 0.5 + vals[2, 0] * 0.5, abs=1e-6)
    assert np.isnan(bilinear(np.full((3, 3), np.nan, np.float32), (0.0, 0.0), 1.0, np.zeros((1, 2))))[0]


def test_deskew_undoes_motion_during_the_sweep() -> None:
    rng = np.random.default_rng(0)
    world = np.c_[rng.uniform(-20, 20, (5000, 2)), rng.uniform(0, 2, 5000)]
    t0 = 10_000_000_000
    t = t0 + rng.integers(0, 100_000_000, 5000)  # 100 ms sweep

    def T_at(ns):
        s = (ns - t0) / 1e9
        return pose(1.5 * s, 0.2 * s, 0.6, yaw=1.0 * s)  # 1.5 m/s, 1 rad/s

    sensor = np.stack([np.linalg.inv(T_at(ti)) @ np.r_[p, 1.0] for ti, p in zip(t, world)])[:, :3]  # test-side reference
    kt = knot_times(int(t.min()), int(t.max()), 8)
    Tk = np.stack([T_at(k) for k in kt])
    out = deskew(sensor.astype(np.float32), t, kt, Tk)
    assert np.abs(out - world).max() < 0.003
    naive = deskew(sensor.astype(np.float32), t, kt[:1], Tk[:1])
    assert np.abs(naive - world).max() > 1.0  # one pose for the whole sweep smears the scan
    with pytest.raises(ValueError, match="knot"):
        deskew(sensor, t, kt, Tk[:3])
