"""Never worse than LiDAR alone on real data (issue #19): the colour backend through the shipped graph.

Every KITTI object frame in ../shared/data (000000: a pedestrian plaza, 000001: a road) goes through
``splatblox-frame --backend color --front-depth 10 --front-width 10`` with the nodes' shipped params
files (config/gsplat_mapper.yaml, esdf_fusion.yaml, segmentation.yaml, lidar_esdf.yaml). The KITTI
camera sees the ground from about 5 m on, so a 10 m deep region holds what it sees. Reference: the
label boxes and the LiDAR geometry (``kitti_reference``). Checked, in the front region:

(a) of the cells the LiDAR ESDF keeps free (> 0.3 m), that the camera sees and that lie outside the
    labelled boxes, the fused ESDF keeps >= 95 % free;
(b) every labelled object there is an obstacle in the fused ESDF (>= 95 % of its in-band points in
    lethal cells, or within one cell);
(c) the fused costmap's lethal area is no larger than the LiDAR costmap's plus the labelled objects'
    footprints, up to 2 % of the LiDAR's lethal area (the cells of a kerb the semantics may block:
    a 0.2 m step the LiDAR's obstacle band starts at; 6 cells on 000001);
and the semantics took part: the GSplat ESDF knows part of the region and the fusion used it.
Before the rule and the colour confidence (issue #19's figures) (a) was 77 % / 4 % and (c) 1834 /
4569 cells over; with the height rule alone 98 % / 86 % and 216 / 957 cells over.
"""

from __future__ import annotations

import json

import pytest

from splatblox_ros.core.robot import config_dir, load_robot
from splatblox_ros.datasets.frame import load_pipeline_config
from splatblox_ros.tools.frame import main
from test.conftest import shared_data
from test.tools_frame.kitti_reference import check_frame, objects

DEPTH, WIDTH = 10.0, 10.0
SHIPPED = ("gsplat_mapper.yaml", "esdf_fusion.yaml", "segmentation.yaml", "lidar_esdf.yaml")


@pytest.fixture(scope="module", params=["000000", "000001"])
def colour_run(request, tmp_path_factory):
    idx = request.param
    root = shared_data("kitti_object")
    tmp = tmp_path_factory.mktemp(f"kitti_colour{idx}")
    shipped = tmp / "shipped.yaml"  # one params file holding the four nodes' shipped sections
    shipped.write_text("\n".join((config_dir() / name).read_text() for name in SHIPPED))
    out = tmp / "out"
    rc = main(["--points", str(root / "velodyne" / f"{idx}.bin"), "--image", str(root / "image_2" / f"{idx}.png"),
               "--calib", str(root / "calib" / f"{idx}.txt"), "--backend", "color", "--config", str(shipped),
               "--front-depth", str(DEPTH), "--front-width", str(WIDTH), "--out", str(out)])
    assert rc == 0
    stats = json.loads((out / "summary.json").read_text())["stats"]
    region = load_pipeline_config(shipped, DEPTH, WIDTH, needs_gsplat=False).traversability.region
    check = check_frame(out, root, idx, region, load_robot("ghost").inscribed_radius)
    return idx, root, stats, check


def test_the_semantics_take_part(colour_run):
    idx, _, stats, check = colour_run
    assert stats["gsplat_known_fraction"] > 0.05 and stats["fused_gsplat_used"], stats
    assert check.road_cells > 1000, f"{idx}: too few camera-seen free cells to judge ({check.road_cells})"


def test_a_free_road_stays_free(colour_run):
    idx, _, _, check = colour_run
    assert check.road_kept >= 0.95, f"{idx}: the fused ESDF keeps {100 * check.road_kept:.1f} % of the free road"


def test_b_labelled_objects_are_obstacles(colour_run):
    idx, root, _, check = colour_run
    inside = check.object_lethal
    if idx == "000000":
        assert set(inside) == {"Pedestrian"}  # 8.4 m ahead: inside the region
    else:
        assert not inside and all(o.location[2] > 25.0 for o in objects(root, idx))  # 45-70 m away
    bad = {name: frac for name, frac in inside.items() if not frac >= 0.95}
    assert not bad, f"{idx}: objects under 95 % lethal in the fused ESDF: {bad}"


def test_c_no_lethal_area_beyond_lidar_and_objects(colour_run):
    idx, _, _, check = colour_run
    slack = 0.02 * check.lidar_lethal
    assert check.lethal_excess <= slack, (
        f"{idx}: fused lethal {check.fused_lethal} cells > LiDAR {check.lidar_lethal} + objects "
        f"{check.object_cells} + {slack:.0f}")
