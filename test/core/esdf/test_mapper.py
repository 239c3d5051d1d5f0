"""LidarEsdfMapper on analytic scenes: distances, slopes, clearing, re-centring, resets."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.esdf import LidarEsdfConfig, LidarEsdfMapper, signed_distance
from test.core.esdf.scene import Scene, os1_scan, pose

NOISE = 0.01  # [m] range noise of the synthetic scans
ROBOT_HEIGHT = 0.65  # ghost preset
SENSOR_HEIGHT = 0.6


def _mapper(**kw) -> LidarEsdfMapper:
    return LidarEsdfMapper(LidarEsdfConfig(size_x=20.0, size_y=20.0, **kw), robot_height=ROBOT_HEIGHT)


def _integrate(m: LidarEsdfMapper, scene: Scene, poses, t0_ns: int = 0, seed: int = 0):
    stats = []
    for i, T in enumerate(poses):
        pts = os1_scan(scene, T, noise=NOISE, rng=np.random.default_rng(seed + i))
        stats.append(m.integrate(pts, T, t0_ns + i * 100_000_000))
    return stats


TRUNKS = Scene(
    cylinders=[(4.0, 1.0, 0.2, 3.0), (-3.0, -4.0, 0.3, 3.0), (6.0, -5.0, 0.25, 3.0)],
    boxes=[(-5.0, 2.0, -4.0, 4.5, 1.0)],
)


def test_esdf_matches_analytic_distance_in_front_of_obstacles() -> None:
    m = _mapper()
    _integrate(m, TRUNKS, [pose(0.05 * i, 0.0, SENSOR_HEIGHT) for i in range(3)])
    esdf = m.esdf()
    sensor = np.array([0.1, 0.0])
    # sample points on the segments from the sensor to each obstacle's nearest side, 0.1..2 m before it
    targets = [np.array(c[:2]) for c in TRUNKS.cylinders] + [np.array([-4.0, 3.25])]
    errors = []
    for tgt in targets:
        u = (tgt - sensor) / np.linalg.norm(tgt - sensor)
        d_surf = float(TRUNKS.distance_2d(sensor[None])[0])
        s = np.linspace(0.5, 2.0, 16)
        ts = np.linspace(0, np.linalg.norm(tgt - sensor), 2000)
        d_line = TRUNKS.distance_2d(sensor + ts[:, None] * u)
        t_surface = ts[np.argmax(d_line <= 0)]
        xy = sensor + (t_surface - s)[:, None] * u
        truth = TRUNKS.distance_2d(xy)
        got = esdf.sample(xy)
        assert np.isfinite(got).all(), "points in front of an obstacle must be observed"
        errors.append(got - truth)
        assert d_surf > 0
    err = np.abs(np.concatenate(errors))
    # cell-centre sampling (res/sqrt(2) on each end) plus the noise
    assert err.max() <= np.sqrt(2) * 0.05 + 3 * NOISE, err.max()


def test_obstacle_cells_lie_on_obstacles_and_ground_is_flat() -> None:
    m = _mapper()
    _integrate(m, TRUNKS, [pose(0.0, 0.0, SENSOR_HEIGHT)] * 2)
    occ = m.obstacles()
    X, Y = occ.cell_centres()
    is_obs = occ.data == 1
    assert is_obs.sum() > 50
    d = TRUNKS.distance_2d(np.stack([X[is_obs], Y[is_obs]], axis=1))
    assert d.max() < 0.1  # every obstacle cell is within two cells of a surface
    g = m.ground().data
    assert np.isfinite(g[m.observed()]).mean() > 0.9
    assert np.isnan(g[~m.observed()]).all()
    X, Y = occ.cell_centres()
    clear = TRUNKS.distance_2d(np.stack([X.ravel(), Y.ravel()], axis=1)).reshape(X.shape) > 0.5
    assert np.nanmax(np.abs(g[clear])) < 0.12  # flat ground at z = 0
    assert np.nanmax(np.abs(g)) < 0.25  # the feet of obstacles read a little high
    assert np.nanmedian(np.abs(g)) < 0.02


@pytest.mark.parametrize("axis", ["x", "diagonal"])
def test_15_degree_slope_is_not_an_obstacle(axis: str) -> None:
    s = np.tan(np.deg2rad(15.0))
    gx, gy = (s, 0.0) if axis == "x" else (s / np.sqrt(2), s / np.sqrt(2))
    scene = Scene(ground=(gx, gy, 0.0))
    m = _mapper()
    poses = [pose(0.3 * i, 0.0, scene.ground_z(0.3 * i, 0.0) + SENSOR_HEIGHT) for i in range(4)]
    stats = _integrate(m, scene, poses)
    assert all(st.n_obstacle < 0.002 * st.n_points for st in stats), [st.n_obstacle for st in stats]
    assert m.occupied().sum() == 0
    assert m.observed().mean() > 0.3
    # the ground map follows the slope
    g = m.ground()
    X, Y = g.cell_centres()
    ok = np.isfinite(g.data)
    err = np.abs(g.data[ok] - scene.ground_z(X[ok], Y[ok]))
    near = np.hypot(X[ok], Y[ok]) < 8.0
    assert np.percentile(err, 99) < 0.08 and err[near].max() < 0.12, (np.percentile(err, 99), err[near].max())
    assert err.max() < 0.4  # far downhill, where beams graze, the ground is extrapolated
    assert (~np.isnan(m.esdf().data)).any()


def test_slope_with_an_obstacle_on_it() -> None:
    s = np.tan(np.deg2rad(15.0))
    scene = Scene(ground=(s, 0.0, 0.0), cylinders=[(5.0, 1.0, 0.25, 2.0)])
    m = _mapper()
    _integrate(m, scene, [pose(0.0, 0.0, SENSOR_HEIGHT)] * 2)
    occ = m.obstacles()
    X, Y = occ.cell_centres()
    is_obs = occ.data == 1
    d = scene.distance_2d(np.stack([X[is_obs], Y[is_obs]], axis=1))
    assert is_obs.sum() >= 5
    assert d.max() < 0.1


def test_removed_obstacle_is_cleared_within_5_scans() -> None:
    box = (3.0, -0.5, 3.6, 0.5, 0.8)
    with_box = Scene(boxes=[box], cylinders=[(-3.0, 3.0, 0.2, 2.0)])
    without = Scene(cylinders=[(-3.0, 3.0, 0.2, 2.0)])
    m = _mapper()
    T = pose(0.0, 0.0, SENSOR_HEIGHT)
    _integrate(m, with_box, [T] * 8)
    occ = m.obstacles()
    X, Y = occ.cell_centres()
    in_box = (X > 2.9) & (X < 3.7) & (Y > -0.6) & (Y < 0.6)
    assert (occ.data[in_box] == 1).sum() > 10
    cleared_after = None
    for k in range(1, 6):
        _integrate(m, without, [T], t0_ns=(8 + k) * 100_000_000, seed=100 + k)
        if (m.obstacles().data[in_box] == 1).sum() == 0:
            cleared_after = k
            break
    assert cleared_after is not None, "the removed box is still in the map after 5 scans"
    assert (m.obstacles().data[in_box] == 0).sum() > 10  # cleared to free, not forgotten
    # the trunk that stayed is still there
    trunk = np.hypot(X - (-3.0), Y - 3.0) < 0.35
    assert (m.obstacles().data[trunk] == 1).sum() > 3


def test_recentring_keeps_the_overlap() -> None:
    m = _mapper(recenter_distance=1.0)
    _integrate(m, TRUNKS, [pose(0.0, 0.0, SENSOR_HEIGHT)])
    occ0 = m.obstacles()
    X, Y = occ0.cell_centres()
    obs_xy = np.stack([X[occ0.data == 1], Y[occ0.data == 1]], axis=1)
    origin0 = m.origin
    # move 3 m along x with an empty scan (all NaN points): nothing is observed, the window moves
    T = pose(3.0, 0.0, SENSOR_HEIGHT)
    st = m.integrate(np.full((100, 3), np.nan, dtype=np.float32), T, 200_000_000)
    assert st.recentred and st.n_points == 0
    assert m.origin[0] == pytest.approx(origin0[0] + 3.0, abs=1e-9)
    occ1 = m.obstacles()
    inside = (obs_xy[:, 0] > occ1.xs()[0]) & (obs_xy[:, 0] < occ1.xs()[-1])
    assert inside.sum() > 20
    assert (occ1.sample(obs_xy[inside]) == 1).all()
    # the part that left the window is gone; the new strip is unobserved
    assert (occ1.data[:, -10:] == 255).all()


def test_time_going_backwards_resets_the_map() -> None:
    m = _mapper()
    _integrate(m, TRUNKS, [pose(0.0, 0.0, SENSOR_HEIGHT)], t0_ns=5_000_000_000)
    assert m.occupied().sum() > 0
    st = m.integrate(np.full((10, 3), np.nan, dtype=np.float32), pose(0, 0, SENSOR_HEIGHT), 1_000_000_000)
    assert st.reset
    assert m.occupied().sum() == 0 and not m.observed().any()
    assert np.isnan(m.esdf().data).all()
    st = m.integrate(np.full((10, 3), np.nan, dtype=np.float32), pose(0, 0, SENSOR_HEIGHT), 1_100_000_000)
    assert not st.reset


def test_robot_points_inside_min_range_are_ignored() -> None:
    m = _mapper()
    pts = np.array([[0.2, 0.0, 0.0], [0.0, -0.3, -0.1]], dtype=np.float32)  # the robot's own body
    st = m.integrate(pts, pose(0, 0, SENSOR_HEIGHT), 0)
    assert st.n_points == 0 and m.occupied().sum() == 0


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="^resolution"):
        LidarEsdfConfig(resolution=-1.0)
    with pytest.raises(ValueError, match="^log_odds_miss"):
        LidarEsdfConfig(log_odds_miss=0.5)
    with pytest.raises(ValueError, match="^ground.cell_size"):
        LidarEsdfConfig(resolution=0.03)
    with pytest.raises(ValueError, match="^max_obstacle_height"):
        LidarEsdfConfig(min_obstacle_height=0.5, max_obstacle_height=0.3)
    with pytest.raises(ValueError, match="robot_height"):
        LidarEsdfMapper(LidarEsdfConfig())
    assert LidarEsdfConfig().for_robot(0.65).max_obstacle_height == pytest.approx(1.15)
    assert LidarEsdfConfig(max_obstacle_height=2.0).for_robot(0.65).max_obstacle_height == 2.0


def test_esdf_reuse_when_obstacles_do_not_change_still_follows_observed_cells() -> None:
    m = _mapper()
    T = pose(0.0, 0.0, SENSOR_HEIGHT)
    _integrate(m, TRUNKS, [T])
    e1 = m.esdf().data.copy()
    # ground returns in the shadow behind the trunk at (6, -5): the beams graze past it (one miss
    # leaves it occupied), the obstacles do not change, the shadow becomes observed
    u = np.array([6.0, -5.0]) / np.hypot(6.0, -5.0)
    pts = np.array([[*(u * 9.2 + [0.0, 0.02]), -SENSOR_HEIGHT], [*(u * 9.3 - [0.0, 0.02]), -SENSOR_HEIGHT]], dtype=np.float32)
    occ_before = m.occupied()
    m.integrate(pts, T, 100_000_000)
    assert np.array_equal(m.occupied(), occ_before)
    full_before = m._edt_full
    e2 = m.esdf().data
    assert m._edt_full is full_before  # the distances were reused, not recomputed
    np.testing.assert_array_equal(e2, signed_distance(m.occupied(), m.cfg.resolution, m.observed()))
    assert (np.isnan(e1) & ~np.isnan(e2)).any()  # newly observed cells got their distances


def test_a_stone_lower_than_the_old_band_bottom_is_an_obstacle() -> None:
    """A stone 0.18 m high (a box standing in for the simulator's rocks of 0.20-0.22 m, whose returns
    all lay below the old 0.2 m band bottom, and which the simulated Ghost drove into) is an obstacle
    with the default band (0.15 m); nothing else on the flat ground around it is."""
    stone = Scene(boxes=[(3.0, -0.3, 3.5, 0.3, 0.18)])
    m = _mapper()
    assert m.cfg.min_obstacle_height < 0.18
    _integrate(m, stone, [pose(0.0, 0.0, SENSOR_HEIGHT)] * 3)
    occ = m.obstacles()
    X, Y = occ.cell_centres()
    is_obs = occ.data == 1
    d = stone.distance_2d(np.stack([X[is_obs], Y[is_obs]], axis=1))
    assert is_obs.sum() >= 10 and d.max() < 0.1  # its face, and nothing away from it
    assert 0.2 < m.esdf().sample(np.array([[2.7, 0.0]]))[0] < 0.4  # 0.3 m in front of its face
