"""splatblox-frame on a synthetic frame built here: the box is lethal, the ground free, and bad
inputs (inverted extrinsic, missing files, unreadable formats, size mismatches) give one clear
error line and exit status 2 instead of an empty result."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import yaml

from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.robot import config_dir
from splatblox_ros.core.transforms import make_transform, rot_z
from splatblox_ros.datasets.frame import label_cost_image, load_pipeline_config
from splatblox_ros.tools.frame import main
from test.tools_frame.scene import BOX_HI, BOX_LO, frame_args, write_scene


def _grid(path, key="distance") -> Grid2D:
    z = np.load(path)
    return Grid2D(z[key], tuple(z["origin"]), float(z["resolution"]))


def test_synthetic_frame_box_lethal_ground_free(tmp_path, capsys):
    files = write_scene(tmp_path / "in")
    out = tmp_path / "out"
    assert main(frame_args(files, out, "--front-depth", "8")) == 0
    line = capsys.readouterr().out.strip().splitlines()
    assert len(line) == 1 and line[0].startswith("splatblox-frame:") and str(out) in line[0]
    pc = np.load(out / "point_costs.npy")
    on_box = (pc[:, 0] >= BOX_LO[0] - 1e-3) & (np.abs(pc[:, 1]) <= BOX_HI[1]) & (pc[:, 2] > BOX_LO[2] + 0.05)
    seen = pc[:, 4] == 1
    assert np.mean(pc[on_box & seen, 3] == 1.0) > 0.97  # box pixels carry the box's label cost
    assert np.mean(pc[~on_box & seen, 3] == 0.0) > 0.97
    box_xy = np.array([[BOX_LO[0] + 0.1, 0.0], [0.5 * (BOX_LO[0] + BOX_HI[0]), 0.3]])
    free_xy = np.array([[3.0, 0.0], [3.0, 0.8], [2.5, -0.6]])
    gs, fu = _grid(out / "gsplat_esdf.npz"), _grid(out / "fused_esdf.npz")
    assert (gs.sample(box_xy) <= 0).all() and (fu.sample(box_xy) <= 0).all()
    assert (gs.sample(free_xy) > 0.5).all() and (fu.sample(free_xy) > 0.5).all()
    assert (_grid(out / "lidar_esdf.npz").sample(np.array([[BOX_LO[0] + 0.02, 0.0]])) <= 0).all()  # its front face
    cm = _grid(out / "costmap.npz", "data")
    assert (cm.sample(box_xy) == 100).all() and (cm.sample(free_xy) < 99).all()
    summary = json.loads((out / "summary.json").read_text())
    assert {"project", "lidar_esdf", "cost_volume", "gsplat.spawn", "gsplat.grid_esdf", "fusion", "costmap", "total"} <= set(summary["timings_ms"])


def test_inverted_extrinsic_is_reported_not_an_empty_result(tmp_path, capsys):
    files = write_scene(tmp_path / "in", inverted=True)
    assert main(frame_args(files, tmp_path / "out")) == 2
    err = capsys.readouterr().err
    assert "inverted" in err and "T_cam_lidar" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out" / "point_costs.npy").exists()


def test_scan_behind_the_camera(tmp_path, capsys):
    files = write_scene(tmp_path / "in", behind=True)
    assert main(frame_args(files, tmp_path / "out")) == 2
    err = capsys.readouterr().err
    assert "no LiDAR point in front of the camera" in err and "inverted" in err


def _swap(files, **kw):
    return {**files, **kw}


@pytest.mark.parametrize("case", ["missing_points", "bad_points", "bad_image", "image_size", "label_size",
                                  "bad_costs", "costs_range", "config_key", "config_value", "labels_alone"])
def test_bad_inputs_exit_2_with_one_line(tmp_path, capsys, case):
    files = write_scene(tmp_path / "in")
    extra: list[str] = []
    if case == "missing_points":
        files = _swap(files, points=tmp_path / "nope.pcd")
        match = "not found"
    elif case == "bad_points":
        (tmp_path / "p.ply").write_bytes(b"not a ply")
        files = _swap(files, points=tmp_path / "p.ply")
        match = "not a PLY"
    elif case == "bad_image":
        (tmp_path / "i.png").write_bytes(b"\x89PNG broken")
        files = _swap(files, image=tmp_path / "i.png")
        match = "cannot decode"
    elif case == "image_size":
        img = cv2.imread(str(files["image"]))
        cv2.imwrite(str(tmp_path / "big.png"), cv2.resize(img, (640, 480)))
        files = _swap(files, image=tmp_path / "big.png")
        match = "mismatched image and calibration size"
    elif case == "label_size":
        cv2.imwrite(str(tmp_path / "l.png"), np.zeros((10, 10), np.uint8))
        files = _swap(files, labels=tmp_path / "l.png")
        match = "label image is 10x10"
    elif case == "bad_costs":
        (tmp_path / "c.yaml").write_text("[1, 2, 3]\n")
        files = _swap(files, costs=tmp_path / "c.yaml")
        match = "mapping of label ids"
    elif case == "costs_range":
        (tmp_path / "c.yaml").write_text("1: 0.5\n2: 3.0\n")
        files = _swap(files, costs=tmp_path / "c.yaml")
        match = r"cost of label 2 must be in \[0, 1\]"
    elif case == "config_key":
        (tmp_path / "k.yaml").write_text("fusion: {window_sise: 10}\n")
        files = _swap(files, config=tmp_path / "k.yaml")
        match = "unknown parameter 'window_sise'"
    elif case == "config_value":
        (tmp_path / "k.yaml").write_text("traversability: {d_max: -1.0}\n")
        files = _swap(files, config=tmp_path / "k.yaml")
        match = "d_max must be in"
    else:
        extra = ["--backend", "color"]
        match = "either --labels"
    assert main(frame_args(files, tmp_path / "out", *extra)) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("splatblox-frame: error:") and len(err.splitlines()) == 1
    assert __import__("re").search(match, err), err


def test_label_cost_image_unknown_ids_are_nan():
    labels = np.array([[0, 3, 4], [7, 3, 65535]])
    c = label_cost_image(labels, {3: 0.2, 4: 1.0, 0: 0.0})
    np.testing.assert_array_equal(c[0], np.array([0.0, 0.2, 1.0], np.float32))
    assert np.isnan(c[1, 0]) and c[1, 1] == np.float32(0.2) and np.isnan(c[1, 2])


def test_front_region_overrides_reach_fusion(tmp_path):
    (tmp_path / "k.yaml").write_text("traversability: {front_depth: 3.0}\nlidar_esdf: {ground: {cell_size: 1.0}}\n")
    cfg = load_pipeline_config(tmp_path / "k.yaml", front_width=6.0, needs_gsplat=False)
    assert (cfg.traversability.front_depth, cfg.traversability.front_width) == (3.0, 6.0)
    assert (cfg.fusion.front_depth, cfg.fusion.front_width) == (3.0, 6.0)
    assert cfg.lidar_esdf.ground.cell_size == 1.0


def test_color_backend_runs(tmp_path):
    files = write_scene(tmp_path / "in")
    args = [a for a in frame_args(files, tmp_path / "out") if a not in ("--labels", str(files["labels"]),
                                                                        "--label-costs", str(files["costs"]))]
    assert main([*args, "--backend", "color"]) == 0
    pc = np.load(tmp_path / "out" / "point_costs.npy")
    assert pc.shape[1] == 5 and (pc[:, 4] == 1).any()


@pytest.mark.slow
def test_default_gsplat_volume_on_the_synthetic_frame(tmp_path):
    """The default pipeline (Gaussian-splat cost volume, as the gsplat_mapper node runs it), after a
    fixed 10 optimisation iterations: the box's front face, which the camera and the LiDAR see
    face-on, is an obstacle along its whole width in the GSplat ESDF; the ground ahead of it is free.

    The box's top is not asserted: the scene puts LiDAR points on it although it lies 0.2 m above
    the LiDAR and 0.3 m above the camera, which sees it edge-on (about 3 degrees) inside the one
    render row along the box's upper image edge, where the label image steps from 1 to 0. Fitting
    that edge row pulls the top's Gaussians from cost 1 towards the edge's mix (by about lr_cost
    per iteration), so the top cells behind the front face (e.g. (5.5, 0.3)) stop being lethal
    after 4 iterations: no camera can tell their cost, and the robot cannot get there without
    crossing the front face. (With the old wall-clock budget the iteration count, and so the
    outcome there, depended on the machine's load.)"""
    files = write_scene(tmp_path / "in")
    (tmp_path / "in" / "config.yaml").write_text(
        "lidar_esdf: {size_x: 20.0, size_y: 20.0}\nfusion: {window_size: 16.0}\n"
        "gsplat: {num_threads: 1, max_iterations: 10, update_budget_s: 60.0}\n"
    )
    out = tmp_path / "out"
    assert main(frame_args(files, out, "--front-depth", "8")) == 0
    summary = json.loads((out / "summary.json").read_text())["stats"]
    assert summary["cost_volume"] == "gsplat" and summary["cost_volume_size"] > 1000
    assert summary["optimise_iterations"] == 10
    gs = _grid(out / "gsplat_esdf.npz")
    # the face's own cells (x = BOX_LO[0] is a cell boundary; the LiDAR returns of the face fall in the
    # cells behind it, and a lethal cell needs a standing return in it, issue #19)
    front_face = np.column_stack([np.full(13, BOX_LO[0] + 0.01), np.linspace(BOX_LO[1] + 0.05, BOX_HI[1] - 0.05, 13)])
    assert (gs.sample(front_face) <= 0).all(), gs.sample(front_face)
    assert (gs.sample(np.array([[3.0, 0.0], [3.0, 0.8], [2.5, -0.6]])) > 0.5).all()
    # In front of the face the ground is free but never claims more clearance than the face leaves
    # (less is fine: samples of the face's Gaussians and the label box's edge spread it by up to ~0.15 m).
    ahead = gs.sample(np.array([[BOX_LO[0] - 0.5, 0.0], [BOX_LO[0] - 1.0, 0.3]]))
    assert (ahead > 0).all() and (ahead <= np.array([0.5, 1.0]) + 0.05 + 1e-4).all(), ahead  # one cell: centre to centre


def test_config_from_the_nodes_params_files(tmp_path):
    """The nodes' own ROS 2 params files configure the same cores here."""

    lidar = yaml.safe_load((config_dir() / "lidar_esdf.yaml").read_text())["lidar_esdf"]["ros__parameters"]
    mapper = yaml.safe_load((config_dir() / "gsplat_mapper.yaml").read_text())["gsplat_mapper"]["ros__parameters"]
    doc = {"lidar_esdf": {"ros__parameters": {**lidar, "esdf.size_x": 30.0, "inflation_radius": 0.6}},
           "gsplat_mapper": {"ros__parameters": {**mapper, "traversability.front_depth": 2.5, "gsplat.max_iterations": 3}}}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(doc))
    cfg = load_pipeline_config(tmp_path / "params.yaml")
    assert cfg.lidar_esdf.size_x == 30.0 and cfg.lidar_esdf.size_y == float(lidar["esdf.size_y"])
    assert cfg.inflation.inflation_radius == 0.6
    assert cfg.traversability.front_depth == 2.5 and cfg.fusion.front_depth == 2.5
    assert cfg.gsplat.max_iterations == 3 and cfg.mapper.backend == mapper["mapper.backend"]
    doc["lidar_esdf"]["ros__parameters"]["esdf.size_q"] = 1.0
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(ValueError, match="unknown parameter 'size_q'"):
        load_pipeline_config(tmp_path / "params.yaml")


def test_outputs_are_in_the_base_frame(tmp_path):
    """An Ouster-style LiDAR (x backwards, mounted 0.4 m up and 0.2 m back): with T_base_lidar in the
    calibration, the same scene gives the same grids and points in the base frame."""

    ref = write_scene(tmp_path / "ref")
    T_base_lidar = make_transform(rot_z(np.pi), (-0.2, 0.0, 0.4))
    ous = write_scene(tmp_path / "ous", T_base_lidar=T_base_lidar)
    assert main(frame_args(ref, tmp_path / "o_ref", "--front-depth", "8")) == 0
    assert main(frame_args(ous, tmp_path / "o_ous", "--front-depth", "8")) == 0
    p_ref = np.load(tmp_path / "o_ref" / "point_costs.npy")
    p_ous = np.load(tmp_path / "o_ous" / "point_costs.npy")
    np.testing.assert_allclose(p_ous[:, :3], p_ref[:, :3], atol=1e-4)
    np.testing.assert_array_equal(p_ous[:, 3:], p_ref[:, 3:])
    box_xy = np.array([[BOX_LO[0] + 0.1, 0.0], [0.5 * (BOX_LO[0] + BOX_HI[0]), 0.3]])
    for name in ("gsplat_esdf", "fused_esdf"):
        g = _grid(tmp_path / "o_ous" / f"{name}.npz")
        assert (g.sample(box_xy) <= 0).all(), name
        assert (g.sample(np.array([[3.0, 0.0]])) > 0.5).all(), name
    assert (_grid(tmp_path / "o_ous" / "lidar_esdf.npz").sample(np.array([[BOX_LO[0] + 0.02, 0.0]])) <= 0).all()


def test_the_fusion_window_grows_to_cover_the_requested_front_region(tmp_path):
    # issue #19: --front-depth 11 with the scene's 16 m fusion window (8 m each way) and 20 m LiDAR map
    # used to NaN the fused ESDF beyond 8 m; both grow to cover the region, and the summary says so.
    files = write_scene(tmp_path / "in")  # ground out to 12 m ahead, in the camera's view
    out = tmp_path / "out"
    assert main(frame_args(files, out, "--front-depth", "11", "--front-width", "6")) == 0
    stats = json.loads((out / "summary.json").read_text())["stats"]
    assert stats["fusion_window_m"] >= 22.0 and stats["front_region_m"] == [11.0, 6.0]
    fu = _grid(out / "fused_esdf.npz")
    assert fu.xs()[-1] >= 11.0 - 1e-6
    far = np.array([[9.0, 2.0], [10.0, -2.5], [10.8, 2.8]])  # inside F beyond the old 8 m half-window, beside the box's shadow
    assert np.isfinite(fu.sample(far)).all() and (fu.sample(far) > 0).all()
    cfg = load_pipeline_config(files["config"], front_depth=11.0)
    assert cfg.fusion.window_size >= 22.0 and cfg.lidar_esdf.size_x >= 22.0
    small = load_pipeline_config(files["config"], front_depth=4.0, front_width=8.0)
    assert small.fusion.window_size == 16.0 and small.lidar_esdf.size_x == 20.0  # never shrunk, never grown needlessly
