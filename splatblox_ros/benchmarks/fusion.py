"""ESDF fusion node's work per update (issue: fusion). Reference: one copy of the output grid."""

from __future__ import annotations

import numpy as np

from splatblox_ros.benchmarks import benchmark


def _inputs():
    from scipy.ndimage import distance_transform_edt

    from splatblox_ros.core.fusion import FusionConfig
    from splatblox_ros.core.grid import Grid2D
    from splatblox_ros.core.transforms import pose2d

    rng = np.random.default_rng(0)
    cfg = FusionConfig()
    T = pose2d(1.0, -2.0, 0.4)
    lidar = Grid2D.centred((1.0, -2.0), 20.0, 20.0, 0.05)  # the LiDAR ESDF's published window
    occ = rng.random(lidar.shape) < 0.01
    lidar.data[:] = np.where(occ, -0.05, distance_transform_edt(~occ) * 0.05)
    gs = cfg.region.bounding_grid(T, 0.05)
    occ_gs = rng.random(gs.shape) < 0.005
    gs.data[:] = np.where(occ_gs, 0.0, np.minimum(distance_transform_edt(~occ_gs) * 0.05, 1.5))
    gs.data[~cfg.region.grid_mask(gs, T)] = np.nan
    return cfg, T, lidar, gs


@benchmark("fusion.fuse_20m_window", reference="copy of the 400x400 float32 output grid", target_ms=100.0, repeats=30)
def _fuse():
    from splatblox_ros.core.fusion import fuse

    cfg, T, lidar, gs = _inputs()
    out = np.zeros((400, 400), np.float32)
    return (lambda: fuse(lidar, 1_000_000_000, gs, 900_000_000, T, cfg)), (lambda: out.copy())


@benchmark("fusion.node_update_20m_window", reference="copy of the 400x400 float32 output grid", target_ms=100.0, repeats=30)
def _node_update():
    """What the node does per LiDAR ESDF: read both slices, fuse, inflate, write both messages."""
    from splatblox_ros.convert.esdf import esdf_from_cloud, esdf_to_cloud
    from splatblox_ros.convert.occupancy import costmap_to_occupancy
    from splatblox_ros.convert.time import make_header
    from splatblox_ros.core.costmap import InflationConfig, costs_from_distance
    from splatblox_ros.core.fusion import fuse
    from splatblox_ros.core.grid import Grid2D

    cfg, T, lidar, gs = _inputs()
    header = make_header("odom", 1_000_000_000)
    m_lidar, m_gs = esdf_to_cloud(lidar, header), esdf_to_cloud(gs, header)
    infl = InflationConfig(inscribed_radius=0.27)
    out = np.zeros((400, 400), np.float32)

    def run():
        res = fuse(esdf_from_cloud(m_lidar), 1_000_000_000, esdf_from_cloud(m_gs), 900_000_000, T, cfg)
        esdf_to_cloud(res.esdf, header)
        costs = costs_from_distance(res.esdf.data, infl)
        costmap_to_occupancy(Grid2D(costs, res.esdf.origin, res.esdf.resolution), header)

    return run, (lambda: out.copy())
