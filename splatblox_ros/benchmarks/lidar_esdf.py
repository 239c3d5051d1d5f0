"""LiDAR ESDF benchmarks (issue: LiDAR ESDF node).

``lidar_esdf.os1_scan_integrate_esdf``: one simulated OS1-32 scan (32 x 1024 rays, forest scenario
S1, the robot walking 0.1 m per scan) integrated into the 40 m x 40 m, 5 cm map (640k cells) plus
the full signed ESDF, each call the next scan of the sequence; reference: scipy's exact EDT alone
(``scipy.ndimage.distance_transform_edt``) on the same occupancy grid. Target 100 ms (10 Hz).

``lidar_esdf.signed_edt_800x800``: the signed EDT alone (both sides) against scipy's one-sided EDT
on the same grid.
"""

from __future__ import annotations

import numpy as np

from splatblox_ros.benchmarks import benchmark


def _sequence(n_scans: int = 20):
    from splatblox_ros.core.robot import load_robot
    from splatblox_ros.sim import make_scenario

    robot = load_robot("ghost")
    sc = make_scenario("S1", 0, robot)
    w = sc.world
    x0, y0, _ = sc.start
    gx, gy, _ = sc.goal
    yaw = float(np.arctan2(gy - y0, gx - x0))
    scans = []
    for k in range(n_scans):
        x, y = x0 + 0.1 * k * np.cos(yaw), y0 + 0.1 * k * np.sin(yaw)
        T = w.ground_pose(x, y, yaw) @ robot.T_base_lidar
        s = w.lidar_scan(T, k * 100_000_000)
        xyz = np.stack([s["x"], s["y"], s["z"]], axis=-1).reshape(-1, 3).astype(np.float32)
        scans.append((xyz, T))
    return robot, scans


@benchmark(
    "lidar_esdf.os1_scan_integrate_esdf",
    reference="scipy.ndimage.distance_transform_edt alone on the same 800x800 occupancy",
    target_ms=100.0,
    repeats=15,
    warmup=2,
)
def _integrate_esdf():
    from scipy import ndimage

    from splatblox_ros.core.esdf import LidarEsdfConfig, LidarEsdfMapper

    robot, scans = _sequence()
    mapper = LidarEsdfMapper(LidarEsdfConfig(), robot_height=robot.height)
    state = {"k": 0}

    def step():
        k = state["k"]
        xyz, T = scans[k % len(scans)]
        mapper.integrate(xyz, T, k * 100_000_000)  # stamps keep increasing when the sequence wraps
        state["k"] = k + 1
        return mapper.esdf()

    for _ in range(3):  # a map with some history, and the occupancy the reference runs on
        step()
    occ = mapper.occupied()
    return step, (lambda: ndimage.distance_transform_edt(~occ, sampling=mapper.cfg.resolution))


@benchmark(
    "lidar_esdf.signed_edt_800x800",
    reference="scipy.ndimage.distance_transform_edt (one side only) on the same grid",
    target_ms=50.0,
    repeats=15,
    warmup=2,
)
def _signed_edt():
    from scipy import ndimage

    from splatblox_ros.core.esdf import signed_distance

    rng = np.random.default_rng(0)
    occ = ndimage.binary_dilation(rng.random((800, 800)) < 0.002, iterations=3)
    return (lambda: signed_distance(occ, 0.05)), (lambda: ndimage.distance_transform_edt(~occ, sampling=0.05))
