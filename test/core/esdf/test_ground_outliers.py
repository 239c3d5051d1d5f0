"""Below-ground outliers (multipath) must not drag the local ground down.

A beam reflected off shiny ground comes back late: the return is placed along the beam beyond
the ground hit, metres below the surface (the KITTI object frame 000000 has ~800 such returns).
The scenes here add such returns, single and in clusters of three (as on that frame), to exact
ray-cast scans and to a dense cloud on rolling terrain, and check the ground and the obstacle map
against the truth; each test also shows that without the rejection (``min_support=1``) the same
outliers do break the estimate, so the scenes are hard enough to matter.
"""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.esdf import GroundConfig, LidarEsdfConfig, LidarEsdfMapper, estimate_ground
from splatblox_ros.core.esdf.ground import coarse_lattice_for, estimate_ground_coarse
from splatblox_ros.core.grid import Grid2D
from test.core.esdf.scene import Scene, os1_scan, pose


def _multipath(points: np.ndarray, hit_ground: np.ndarray, rng: np.random.Generator, n_single: int,
               n_triples: int, stretch: tuple[float, float] = (1.4, 2.6)) -> np.ndarray:
    """Multipath returns [M, 3] in the sensor frame: ground returns moved along their beam to
    ``stretch`` times their range (so below the ground), single ones and runs of three adjacent
    columns of one beam (a cluster, like the KITTI frame's)."""
    idx = np.flatnonzero(hit_ground)
    singles = rng.choice(idx, n_single, replace=False)
    seeds = rng.choice(idx, n_triples, replace=False)
    triples = (seeds[:, None] + np.arange(3)[None, :]).ravel()
    triples = triples[np.isin(triples, idx)]
    pick = np.r_[singles, triples]
    f = np.r_[rng.uniform(*stretch, len(singles)), np.repeat(rng.uniform(*stretch, n_triples), 3)[: len(triples)]]
    return (points[pick] * f[:, None]).astype(np.float32)


def _ground_hits(scene: Scene, pts: np.ndarray, T: np.ndarray, r_lo: float, r_hi: float) -> np.ndarray:
    """[N] bool: finite returns on the ground plane with horizontal range in [r_lo, r_hi]."""
    w = pts.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    r = np.hypot(pts[:, 0], pts[:, 1])
    with np.errstate(invalid="ignore"):
        return np.isfinite(w).all(axis=1) & (np.abs(w[:, 2] - scene.ground_z(w[:, 0], w[:, 1])) < 0.05) & (r > r_lo) & (r < r_hi)


def _coarse_error(scene: Scene, pts_world: np.ndarray, cfg: GroundConfig, radius: float):
    """(|ground - truth| [m] at the coarse cell centres within ``radius`` of the origin, the estimate)."""
    spec = Grid2D.centred((0.0, 0.0), 2 * radius + 4.0, 2 * radius + 4.0, cfg.cell_size)
    origin, shape = coarse_lattice_for(spec, cfg.cell_size)
    est = estimate_ground_coarse(pts_world, origin, shape, cfg)
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    X, Y = origin[0] + xx * cfg.cell_size, origin[1] + yy * cfg.cell_size
    near = np.hypot(X, Y) < radius
    return np.abs(est.height - scene.ground_z(X, Y))[near], est


@pytest.mark.parametrize("slope_deg", [0.0, 15.0, 20.0, 25.0])
def test_multipath_returns_do_not_drag_the_ground_down_on_slopes(slope_deg: float) -> None:
    rng = np.random.default_rng(int(slope_deg))
    g = np.tan(np.deg2rad(slope_deg))
    scene = Scene(ground=(g * 0.8, g * 0.6, 0.0))  # the slope falls towards -x, -y
    T = pose(0.0, 0.0, 1.2)
    pts = os1_scan(scene, T, noise=0.01, rng=rng)
    bad = _multipath(pts, _ground_hits(scene, pts, T, 2.0, 12.0), rng, n_single=150, n_triples=60)
    clean = pts[np.isfinite(pts).all(axis=1)]

    def world(cloud):
        return (cloud.astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)

    # reference: the clean scan through the estimator without the rejection (on steep slopes it
    # has its own extrapolation error far downhill, which the outliers must not add to)
    err_ref, _ = _coarse_error(scene, world(clean), GroundConfig(min_support=1), radius=10.0)
    err, est = _coarse_error(scene, world(np.concatenate([clean, bad])), GroundConfig(), radius=10.0)
    assert np.isfinite(err).mean() >= np.isfinite(err_ref).mean() - 0.01
    ok = np.isfinite(err) & np.isfinite(err_ref)
    assert ok.mean() > 0.85
    assert np.percentile(err[ok], 99) <= np.percentile(err_ref[ok], 99) + 0.01
    assert err[ok].max() <= err_ref[ok].max() + 0.02
    good = err_ref[ok] < 0.05  # where the clean estimate is right, this one is too
    assert good.mean() > 0.85 and err[ok][good].max() < 0.1, err[ok][good].max()
    on_lattice = (np.abs(bad[:, 0]) < 11.5) & (np.abs(bad[:, 1]) < 11.5)
    assert est.n_outliers.sum() >= 0.7 * on_lattice.sum()  # found and set aside, not averaged away
    # the same cloud without the rejection: the outliers pull the slope cone metres down
    err_off, _ = _coarse_error(scene, world(np.concatenate([clean, bad])), GroundConfig(min_support=1), radius=10.0)
    assert np.nanmax(err_off) > 1.0 and np.nanpercentile(err_off, 99) > 0.5


def _terrain(x, y):
    return 0.3 * np.sin(x / 3.0) + 0.2 * np.cos(y / 4.0) + 0.05 * x  # rolling, up to ~10 degrees


def test_multipath_returns_on_rolling_terrain_with_a_terrace_and_sparse_far_ground() -> None:
    """Dense ground on rolling terrain with a 0.8 m terrace drop (real low ground: kept), far
    ground sampled sparsely (few returns per cell: kept), and multipath returns 0.5-3 m below."""
    rng = np.random.default_rng(7)
    xy = rng.uniform(-10, 10, size=(60000, 2))
    r = np.hypot(xy[:, 0], xy[:, 1])
    keep = rng.uniform(size=len(xy)) < np.where(r > 7.0, 0.04, 1.0)  # ~2 returns per far cell
    xy = xy[keep]

    def truth(x, y):
        return _terrain(x, y) - 0.8 * (np.asarray(x) > 4.0)  # terrace: 0.8 m lower beyond x = 4 m

    ground = np.c_[xy, truth(xy[:, 0], xy[:, 1]) + rng.normal(0, 0.01, len(xy))]
    # multipath: along the ray from a sensor 1 m above the origin, beyond a ground point
    sensor = np.array([0.0, 0.0, truth(0.0, 0.0) + 1.0])
    src = ground[rng.choice(np.flatnonzero(np.hypot(xy[:, 0], xy[:, 1]) < 6.0), 400, replace=False)]
    bad = sensor + (src - sensor) * rng.uniform(1.5, 3.5, (len(src), 1))
    spec = Grid2D.centred((0.0, 0.0), 16.0, 16.0, 0.1)
    X, Y = spec.cell_centres()
    # the terrace edge: the upper side within (0.8 m - tolerance) / tan(30 deg) of the drop is
    # taken for the top of an obstacle by the slope cone (by design, with or without outliers)
    edge = (X > 2.5) & (X < 4.6)

    def error(cloud, cfg):
        g = estimate_ground(cloud.astype(np.float32), spec, cfg)
        return np.abs(g.data - truth(X, Y)), g

    err_ref, _ = error(ground, GroundConfig(min_support=1))  # clean cloud, no rejection
    err, g = error(np.concatenate([ground, bad]), GroundConfig())
    assert np.isfinite(err).all()
    assert np.percentile(err[~edge], 99) <= np.percentile(err_ref[~edge], 99) + 0.01
    assert np.percentile(err[~edge], 99) < 0.1 and err[~edge].max() <= err_ref[~edge].max() + 0.02
    lower = (X > 4.6) & (np.hypot(X, Y) < 7.0)  # the lower terrace is ground, not an outlier
    assert np.abs(g.data[lower] - truth(X[lower], Y[lower])).max() < 0.1
    far = np.hypot(X, Y) > 7.5  # sparse far ground (a few returns per cell) is kept
    assert np.percentile(err[far & ~edge], 95) < 0.06
    err_off, _ = error(np.concatenate([ground, bad]), GroundConfig(min_support=1))
    assert err_off[~edge].max() > 1.0


def test_pedestrian_near_multipath_returns_is_an_obstacle() -> None:
    """The KITTI 000000 configuration (its outlier returns, copied): a pedestrian 9 m ahead, a
    cluster of three returns 2.6 m below the ground 4.9 m to the side and one 3.4 m below, 3.4 m
    behind. Without the rejection, the ground under the pedestrian is pulled down so far that
    they read as overhang."""
    scene = Scene(cylinders=[(8.7, -1.8, 0.25, 1.8)])
    T = pose(0.0, 0.0, 1.73)
    pts = os1_scan(scene, T, noise=0.01, rng=np.random.default_rng(0))
    pts = pts[np.isfinite(pts).all(axis=1)]
    bad = np.array([[9.80, 2.99, -4.30], [9.82, 3.03, -4.31], [9.85, 2.99, -4.32], [11.89, -2.91, -5.16]], np.float32)
    cloud = np.concatenate([pts, bad])
    body = np.hypot(pts[:, 0] - 8.7, pts[:, 1] + 1.8) < 0.3
    band = body & (pts[:, 2] + 1.73 > 0.3) & (pts[:, 2] + 1.73 < 1.1)
    assert band.sum() > 20
    frac = {}
    for ms in (5, 1):
        m = LidarEsdfMapper(LidarEsdfConfig(ground=GroundConfig(min_support=ms)), robot_height=0.65)
        m.integrate(cloud, T, 0)
        occ = m.obstacles()
        cells = occ.sample(pts[band, :2])
        frac[ms] = float(np.mean(cells == 1))
        g = m.last_ground.height_at(np.array([[8.7, -1.8], [10.0, 0.0], [11.0, 2.0]]))
        if ms == 5:
            assert np.abs(g).max() < 0.05, g
    assert frac[5] > 0.9, frac
    assert frac[1] < 0.5, frac  # the scene reproduces the defect without the rejection


def test_support_parameters_are_validated() -> None:
    with pytest.raises(ValueError, match="min_support"):
        GroundConfig(min_support=0)
    with pytest.raises(ValueError, match="support_radius"):
        GroundConfig(support_radius=-1.0)
