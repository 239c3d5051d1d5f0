"""The mapper on the simulator's vegetation scenarios (OS1-32 scans from the true poses) against
the scenario's ground-truth object footprints (``World.traversability_grid``: pliable and rigid
objects in the robot's body band)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from splatblox_ros.core.esdf import LidarEsdfConfig, LidarEsdfMapper
from splatblox_ros.core.robot import load_robot
from splatblox_ros.sim import FREE, make_scenario

RES = 0.05


def _run(name: str, n_scans: int = 5):
    robot = load_robot("ghost")
    sc = make_scenario(name, 0, robot)
    w = sc.world
    x0, y0, yaw = sc.start
    # the obstacle band's top at the ground truth's (World.body_band), so both name the same objects
    cfg = LidarEsdfConfig(size_x=20.0, size_y=20.0, resolution=RES, max_obstacle_height=w.body_band[1])
    m = LidarEsdfMapper(cfg, robot_height=robot.height)
    for k in range(n_scans):
        T = w.ground_pose(x0 + 0.1 * k * np.cos(yaw), y0 + 0.1 * k * np.sin(yaw), yaw) @ robot.T_base_lidar
        s = w.lidar_scan(T, k * 100_000_000)
        m.integrate(np.stack([s["x"], s["y"], s["z"]], axis=-1).reshape(-1, 3), T, k * 100_000_000)
    esdf = m.esdf()
    X, Y = esdf.cell_centres()
    h = RES / 2
    truth = w.traversability_grid(RES, bounds=(X.min() - h, X.max() + h, Y.min() - h, Y.max() + h))
    gt_obs = truth.sample(np.stack([X.ravel(), Y.ravel()], axis=1)).reshape(X.shape) != FREE
    d_gt = ndimage.distance_transform_edt(~gt_obs, sampling=RES)
    r = np.hypot(X - T[0, 3], Y - T[1, 3])
    return m, esdf, gt_obs, d_gt, r, w.lidar_cfg.range_noise


@pytest.mark.slow
@pytest.mark.parametrize("name", ["S1", "S3"])
def test_sim_scene_esdf_matches_ground_truth(name: str) -> None:
    m, esdf, gt_obs, d_gt, r, noise = _run(name)
    tol = RES + 2 * noise  # one cell plus the range noise (2 sigma) [m]
    tol_cells = RES * np.ceil(tol / RES)  # the same, for one cell-centre distance (quantised to cells)
    ours = m.occupied()
    assert ours.sum() > 500
    # no phantom obstacles: every obstacle cell lies on (or a cell beside) a true object
    assert (d_gt[ours] <= 2 * RES + 1e-4).all()
    # in free, observed space near the robot the ESDF equals the true distance to within a cell
    # plus the noise: lower where a (noisy) surface return falls in a cell whose centre is just
    # outside the object, higher only where the nearest object is hidden behind another
    free = ~ours & ~gt_obs & m.observed() & (r < 6.0)
    assert free.sum() > 10000
    err = esdf.data[free] - d_gt[free]
    assert np.median(np.abs(err)) <= tol
    assert np.percentile(err, 1) >= -tol_cells - 1e-4
    assert (np.abs(err) <= tol_cells + 1e-4).mean() > 0.9
