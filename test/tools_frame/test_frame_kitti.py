"""splatblox-frame on the real KITTI object frames 000000 and 000001 with the KITTI calib.

An oracle label image is drawn from the labelled 2D boxes (cost 1 inside, 0 elsewhere). Checks:
every LiDAR point inside a labelled 3D box projects inside its 2D box (+-2 px) and gets cost 1;
the objects' in-band points fall in lethal LiDAR ESDF cells (or within one cell); the lane in
front of the car (000001, a road scene) is free in the LiDAR ESDF and in the costmap; the output
files have the documented layout.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy import ndimage

from splatblox_ros.core.grid import Grid2D
from splatblox_ros.datasets.kitti import read_calib, read_labels
from splatblox_ros.tools.frame import main
from test.conftest import shared_data

# 000001's objects are 45-70 m away: a 160 m LiDAR window at 25 cm for that frame.
CONFIGS = {
    "000000": "mapper: {backend: projected}\n",
    "000001": "mapper: {backend: projected}\n"
              "lidar_esdf: {size_x: 160.0, size_y: 160.0, resolution: 0.25, max_range: 90.0, clear_max_range: 80.0}\n",
}


def _objects(root, idx):
    return [o for o in read_labels(root / "label_2" / f"{idx}.txt") if o.type != "DontCare"]


@pytest.fixture(scope="module", params=["000000", "000001"])
def kitti_run(request, tmp_path_factory):
    idx = request.param
    root = shared_data("kitti_object")
    tmp = tmp_path_factory.mktemp(f"kitti{idx}")
    img = cv2.imread(str(root / "image_2" / f"{idx}.png"))
    lab = np.zeros(img.shape[:2], np.uint8)
    for o in _objects(root, idx):
        x1, y1, x2, y2 = (int(round(v)) for v in o.bbox)
        lab[y1 : y2 + 1, x1 : x2 + 1] = 1
    cv2.imwrite(str(tmp / "labels.png"), lab)
    (tmp / "costs.yaml").write_text("0: 0.0\n1: 1.0\n")
    (tmp / "config.yaml").write_text(CONFIGS[idx])
    out = tmp / "out"
    rc = main(["--points", str(root / "velodyne" / f"{idx}.bin"), "--image", str(root / "image_2" / f"{idx}.png"),
               "--calib", str(root / "calib" / f"{idx}.txt"), "--labels", str(tmp / "labels.png"),
               "--label-costs", str(tmp / "costs.yaml"), "--config", str(tmp / "config.yaml"), "--out", str(out)])
    assert rc == 0
    raw = read_calib(root / "calib" / f"{idx}.txt")
    R0 = np.eye(4)
    R0[:3, :3] = raw["R0_rect"].reshape(3, 3)
    Tr = np.eye(4)
    Tr[:3] = raw["Tr_velo_to_cam"].reshape(3, 4)
    pc = np.load(out / "point_costs.npy")
    rect = (R0 @ Tr @ np.column_stack([pc[:, :3], np.ones(len(pc))]).T).T[:, :3]  # KITTI's own chain
    return idx, root, out, pc, rect


def _grid(path, key="distance") -> Grid2D:
    z = np.load(path)
    return Grid2D(z[key], tuple(z["origin"]), float(z["resolution"]))


def test_output_layout(kitti_run):
    idx, root, out, pc, _ = kitti_run
    n = len(np.fromfile(root / "velodyne" / f"{idx}.bin", dtype="<f4")) // 4
    assert pc.shape[1] == 5 and pc.dtype == np.float32
    assert 0.99 * n <= len(pc) <= n  # only no-returns dropped
    assert set(np.unique(pc[:, 4])) <= {0.0, 1.0}
    assert np.isnan(pc[pc[:, 4] == 0, 3]).all()  # points outside the image have no cost
    for name in ("gsplat_esdf", "lidar_esdf", "fused_esdf"):
        g = np.load(out / f"{name}.npz")
        assert g["distance"].dtype == np.float32 and g["distance"].ndim == 2
        assert g["origin"].shape == (2,) and float(g["resolution"]) > 0
    c = np.load(out / "costmap.npz")
    assert c["data"].dtype == np.int8 and set(np.unique(c["data"])) <= set(range(-1, 101))
    for png in ("projection.png", "grids.png"):
        assert cv2.imread(str(out / png)) is not None


def test_points_in_3d_boxes_project_into_their_2d_boxes(kitti_run):
    idx, root, out, pc, rect = kitti_run
    uv = np.load(out / "point_uv.npy")
    checked = 0
    for o in _objects(root, idx):
        inside = o.points_inside(rect, ground_margin=0.2)
        assert inside.sum() >= 5, f"{idx} {o.type}: too few points in its box to check"
        x1, y1, x2, y2 = o.bbox
        assert (pc[inside, 4] == 1).all(), f"{idx} {o.type}: box points outside the image"
        u, v = uv[inside, 0], uv[inside, 1]
        assert ((u >= x1 - 2) & (u <= x2 + 2) & (v >= y1 - 2) & (v <= y2 + 2)).all(), f"{idx} {o.type}"
        assert (pc[inside, 3] == 1.0).all(), f"{idx} {o.type}: box points did not get their label's cost"
        checked += 1
    assert checked == len(_objects(root, idx))


def _lethal_fractions(kitti_run):
    idx, root, out, pc, rect = kitti_run
    g = _grid(out / "lidar_esdf.npz")
    near = Grid2D(ndimage.minimum_filter(np.nan_to_num(g.data, nan=np.inf), size=3), g.origin, g.resolution)
    fractions = {}
    for o in _objects(root, idx):
        inside = o.points_inside(rect, ground_margin=0.2)
        height = o.location[1] - rect[inside, 1]  # above the box's bottom (rectified y points down)
        band = (height >= 0.3) & (height <= 1.1)  # inside the LiDAR ESDF's obstacle band for the ghost preset
        xy = pc[inside][band, :2]
        fractions[o.type] = float(np.mean(near.sample(xy) <= 0.0))
    return fractions


def test_labelled_objects_are_lethal_in_the_lidar_esdf(kitti_run):
    bad = {name: frac for name, frac in _lethal_fractions(kitti_run).items() if frac < 0.9}
    assert not bad, f"{kitti_run[0]}: objects with under 90% of their in-band points in lethal cells: {bad}"


def test_road_ahead_is_free(kitti_run):
    idx, root, out, pc, rect = kitti_run
    if idx != "000001":
        pytest.skip("000000 is a pedestrian plaza, not a road scene")
    # the lane ahead: x 5-20 m, |y| < 1.5 m; no labelled object there
    for o in _objects(root, idx):
        assert o.location[2] > 25.0, "a labelled object inside the checked lane"
    g = _grid(out / "lidar_esdf.npz")
    X, Y = g.cell_centres()
    lane = (X > 5) & (X < 20) & (np.abs(Y) < 1.5)
    d = g.data[lane]
    assert np.isfinite(d).mean() > 0.9
    assert np.mean(d[np.isfinite(d)] > 0) > 0.98
    c = _grid(out / "costmap.npz", "data")
    X, Y = c.cell_centres()
    occ = c.data[(X > 5) & (X < 9.5) & (np.abs(Y) < 1.5)]  # inside the 20 m fused window
    assert np.mean((occ >= 0) & (occ < 99)) > 0.98
