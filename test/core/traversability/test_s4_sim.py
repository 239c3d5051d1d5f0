"""On the simulated S4 scene (long grass with bushes and trees): the mechanism the paper relies on.

The robot drives 4 m from the start into the grass; each step pairs a LiDAR scan with a cost image
from the simulator's ground-truth classes (class cost table: the segmentation is not under test
here) and runs one mapper update. Checked against the world's ground-truth traversability grid.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from splatblox_ros.core.esdf import LidarEsdfConfig, LidarEsdfMapper
from splatblox_ros.core.fusion import FusionConfig, fuse, resample
from splatblox_ros.core.gsplat import GSplatConfig
from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.transforms import apply
from splatblox_ros.core.traversability import TraversabilityConfig, cost_volume_esdf
from splatblox_ros.core.traversability.pipeline import MapperConfig, TraversabilityMapper
from splatblox_ros.core.traversability.volume import make_cost_volume
from splatblox_ros.sim import CLASS_TABLE, PLIABLE, RIGID, SKY_ID
from splatblox_ros.sim.scenarios import make_scenario

pytestmark = pytest.mark.slow
RES = 0.05
STEPS, STEP_M = 9, 0.5


def _xyz(scan: np.ndarray) -> np.ndarray:
    pts = np.stack([scan["x"], scan["y"], scan["z"]], -1).reshape(-1, 3)
    return pts[np.isfinite(pts).all(axis=1)].astype(np.float32)


@pytest.fixture(scope="module")
def drive():
    robot = load_robot("ghost")
    sc = make_scenario("S4", 0, robot)
    w, cam = sc.world, robot.camera_model()
    # A fixed iteration count (not a wall-time budget) keeps the result independent of the machine's load.
    gs_cfg = GSplatConfig(update_budget_s=30.0, max_iterations=1, seed=0)
    # The ground-truth class costs put pliable vegetation at 0.35-0.5 (the segmentation's classes: 0.75),
    # so pliable evidence starts lower than the shipped pliable_min_cost here. fill_unknown 0: this
    # checks the GSplat volume's own evidence; with the shipped 1 m fill (edcd2d1) the ring check below
    # measured 35 % (the fill gives hidden bush cells the grass's cost): reported on issue #19.
    trav = TraversabilityConfig(pliable_min_cost=0.3, fill_unknown=0.0)
    mapper = TraversabilityMapper(make_cost_volume("gsplat", gs_cfg), MapperConfig(backend="gsplat"), trav)
    lidar = LidarEsdfMapper(LidarEsdfConfig(size_x=20.0, size_y=20.0), robot_height=robot.height)
    x0, y0, _ = sc.start
    for k in range(STEPS):
        w.place_robot(robot, x0 + STEP_M * k, y0, 0.0)
        stamp = k * 100_000_000
        pts = _xyz(w.lidar_scan(w.T_odom_lidar, stamp))
        frame = w.render(cam, w.T_odom_camera, stamp)
        cost = CLASS_TABLE.cost[frame.class_id].astype(np.float32)
        cost[frame.class_id == SKY_ID] = np.nan
        up = mapper.update(apply(w.T_odom_lidar, pts).astype(np.float32), stamp, w.T_odom_base, cost, cam,
                           w.T_odom_camera)
        lidar.integrate(pts, w.T_odom_lidar, stamp)
    g = up.grids.esdf
    half = 0.5 * RES
    bounds = (g.xs()[0] - half, g.xs()[-1] + half + 1e-6, g.ys()[0] - half, g.ys()[-1] + half + 1e-6)
    truth = w.traversability_grid(RES, bounds).data[: g.rows, : g.cols]
    assert truth.shape == g.shape
    return {"world": w, "mapper": mapper, "up": up, "truth": truth, "lidar": lidar, "T_odom_base": w.T_odom_base}


def test_grass_is_passable_and_rigid_objects_are_obstacles(drive):
    up, truth = drive["up"], drive["truth"]
    d, c = up.grids.esdf.data, up.grids.cost.data
    observed = np.isfinite(d)
    assert observed.sum() > 1500, "the drive observed too little of the front region"
    dist_to_rigid = ndimage.distance_transform_edt(truth != RIGID) * RES
    depth_in_rigid = ndimage.distance_transform_edt(truth == RIGID) * RES
    # Tall grass away from the rigid islands: not lethal, positive distance.
    grass = observed & (truth == PLIABLE) & (dist_to_rigid > 0.15)
    assert grass.sum() > 1000
    assert np.mean(d[grass] > 0) > 0.98 and np.mean(c[grass] < 0.9) > 0.98
    # Every lethal cell lies on a rigid object or within 0.15 m of its boundary.
    lethal = observed & (d <= 0)
    assert lethal.sum() > 50
    assert np.mean(dist_to_rigid[lethal] <= 0.15) > 0.97
    # Observed cells on the boundary ring of the rigid objects (within 0.15 m inside the true
    # boundary): the fused ESDF puts an obstacle within 0.15 m of them. The fused one: a GSplat
    # lethal cell without a LiDAR return standing in it is unknown (the semantics block only what the
    # LiDAR sees standing, issue #19), and the fusion takes the LiDAR ESDF's obstacle there. (Grass
    # grows under a bush's overhang, so a few ring cells only hold grass points.)
    fused = fuse(drive["lidar"].esdf(), 0, up.grids.esdf, 0, drive["T_odom_base"], FusionConfig())
    d = resample(fused.esdf, up.grids.esdf)
    ring = observed & (truth == RIGID) & (depth_in_rigid <= 0.15)
    assert ring.sum() > 50
    assert np.mean(d[ring] <= 0.15) > 0.9
    # Per rigid object whose ring the drive observed: detected as an obstacle there.
    labels, n = ndimage.label(truth == RIGID)
    counts = {i: int((ring & (labels == i)).sum()) for i in range(1, n + 1)}
    seen = [i for i, k in counts.items() if k >= 30]  # (the far bushes stay hidden behind the grass)
    assert seen, f"observed ring cells per rigid object: {counts}"
    for i in seen:
        sel = ring & (labels == i)
        assert np.mean(d[sel] <= 0.15) > 0.8, f"rigid object {i}: ring mostly not an obstacle"


def test_lidar_esdf_marks_the_same_grass_as_obstacle(drive):
    up, truth, lidar = drive["up"], drive["truth"], drive["lidar"]
    d = up.grids.esdf.data
    dist_to_rigid = ndimage.distance_transform_edt(truth != RIGID) * RES
    grass = np.isfinite(d) & (truth == PLIABLE) & (dist_to_rigid > 0.15)
    X, Y = up.grids.esdf.cell_centres()
    dl = lidar.esdf().sample(np.stack([X[grass], Y[grass]], axis=1))
    seen = np.isfinite(dl)
    assert seen.sum() > 300
    assert np.mean(dl[seen] <= 0) > 0.8  # geometry alone: the grass is a wall


def test_sample_fraction_zero_and_one_both_give_an_esdf(drive, capsys):
    mapper = drive["mapper"]
    areas = {}
    for frac in (0.0, 1.0):
        xyz, cost, opacity = mapper.volume.sample_points(frac)
        out = cost_volume_esdf(xyz, cost, opacity, drive["T_odom_base"], mapper.last_ground, mapper.trav)
        d = out.esdf.data
        assert np.isfinite(d).sum() > 200
        areas[frac] = (float(np.sum(d <= 0) * RES * RES), float(np.isfinite(d).sum() * RES * RES), len(xyz))
    assert areas[1.0][2] > areas[0.0][2]  # more points with samples than with the means alone
    assert areas[0.0][0] > 0 and areas[1.0][0] > 0
    with capsys.disabled():
        print(f"\nS4 lethal / observed area [m^2] (points): means only {areas[0.0]}, all samples {areas[1.0]}")
