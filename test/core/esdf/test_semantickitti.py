"""Real data: SemanticKITTI sequence 00, scans 0-5 with their poses, labels of scans 0-2.

Each scan is integrated in order; after each labelled scan, its labelled points are checked
against the map at that moment (what a consumer of the ESDF gets then). The poses of these
scans leave about 0.1-0.2 m of drift per scan on nearby poles (see the data README), so a thin
pole of scan 0 does not stay where scan 5 sees it; the check is per scan for that reason.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from splatblox_ros.core.esdf import LidarEsdfConfig, LidarEsdfMapper, signed_distance
from splatblox_ros.datasets.semantickitti import SemanticKittiSequence
from test.conftest import shared_data

GROUND = (40, 48, 44, 72)  # road, sidewalk, parking, terrain
OBSTACLE = (50, 71, 80, 10, 51)  # building, trunk, pole, car, fence

pytestmark = [pytest.mark.data, pytest.mark.slow]


@pytest.fixture(scope="module")
def kitti_run():
    seq = SemanticKittiSequence.open(shared_data("semantickitti_seq00", "sequences", "00"))
    assert seq.lidar_poses is not None and seq.times_s is not None
    m = LidarEsdfMapper(LidarEsdfConfig(), robot_height=0.65)  # ghost preset: band 0.2 .. 1.15 m
    results = []
    for i in range(min(len(seq), 6)):
        scan = seq.scan(i)
        st = m.integrate(scan.xyz, seq.lidar_poses[i], int(round(seq.times_s[i] * 1e9)))
        assert not st.reset
        if not seq.has_labels(i):
            continue
        cls, _ = seq.labels(i, len(scan.xyz))
        T = seq.lidar_poses[i]
        p = scan.xyz.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        occ = m.occupied()
        results.append(
            dict(
                i=i, cls=cls, p=p, rng=np.linalg.norm(scan.xyz[:, :2], axis=1), occ=occ,
                near_occ=ndimage.binary_dilation(occ, structure=np.ones((3, 3), dtype=bool)),
                ground=m.ground(), grid=m.obstacles(), esdf=m.esdf(), observed=m.observed(),
            )
        )
    assert len(results) >= 3, "scans 0-2 carry labels"
    return m, results


def test_ground_points_are_not_obstacles(kitti_run) -> None:
    m, results = kitti_run
    for r in results:
        row, col, inside = r["grid"].index_of(r["p"][:, :2])
        sel = np.isin(r["cls"], GROUND) & inside
        assert sel.sum() > 10000
        free = ~r["occ"][row[sel], col[sel]]
        assert free.mean() >= 0.95, (r["i"], free.mean())


def test_obstacle_points_in_the_band_are_obstacles(kitti_run) -> None:
    m, results = kitti_run
    for r in results:
        row, col, inside = r["grid"].index_of(r["p"][:, :2])
        h = r["p"][:, 2] - r["ground"].sample(r["p"][:, :2])
        sel = (
            np.isin(r["cls"], OBSTACLE) & inside & (r["rng"] < 10.0)
            & (h >= m.cfg.min_obstacle_height) & (h <= m.cfg.max_obstacle_height)
        )
        assert sel.sum() > 1000
        hit = r["near_occ"][row[sel], col[sel]]
        assert hit.mean() >= 0.90, (r["i"], hit.mean())


def test_esdf_is_the_exact_edt_of_the_map(kitti_run) -> None:
    _, results = kitti_run
    r = results[-1]
    d = r["esdf"].data
    np.testing.assert_array_equal(np.isnan(d), ~r["observed"])
    expect = signed_distance(r["occ"], r["esdf"].resolution, r["observed"])
    np.testing.assert_array_equal(d, expect)
    ok = ~np.isnan(d)
    ref = ndimage.distance_transform_edt(~r["occ"], sampling=r["esdf"].resolution)
    np.testing.assert_allclose(d[ok & ~r["occ"]], ref[ok & ~r["occ"]], atol=1e-5)
    assert ok.mean() > 0.3 and (d[ok] < 0).sum() > 1000


def test_ground_is_near_the_labelled_road(kitti_run) -> None:
    _, results = kitti_run
    r = results[0]
    road = (r["cls"] == 40) & (r["rng"] < 15.0)
    g = r["ground"].sample(r["p"][road, :2])
    ok = np.isfinite(g)
    assert ok.mean() > 0.95
    err = np.abs(r["p"][road, 2][ok] - g[ok])
    assert np.median(err) < 0.03 and np.percentile(err, 95) < 0.1
