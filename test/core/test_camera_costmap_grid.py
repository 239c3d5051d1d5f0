"""Camera model distortion, the Nav2 costmap convention and Grid2D indexing."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.costmap import (
    INSCRIBED,
    LETHAL,
    UNKNOWN,
    InflationConfig,
    costs_from_distance,
    costs_from_occupancy,
    occupancy_from_costs,
)
from splatblox_ros.core.grid import Grid2D


@pytest.mark.parametrize(
    "model, D",
    [("plumb_bob", [-0.28, 0.07, 0.001, -0.0005, 0.0]), ("rational_polynomial", [0.3, -0.05, 0.001, 0.0, 0.001, 0.25, -0.01, 0.002]),
     ("equidistant", [0.05, -0.01, 0.002, 0.0])],
)
def test_distortion_round_trip(model, D):
    cam = CameraModel(640, 480, np.array([[300.0, 0, 321], [0, 302, 239], [0, 0, 1]]), np.array(D), model)
    v, u = np.mgrid[0:480:7, 0:640:9]
    uv = np.stack([u.ravel(), v.ravel()], 1).astype(float)
    rays = cam.unproject(uv)
    uv2, valid = cam.project(rays * 3.0)
    assert valid.mean() > 0.99
    np.testing.assert_allclose(uv2[valid], uv[valid], atol=1e-3)


def test_projection_rejects_behind_and_outside():
    cam = CameraModel.from_fov(640, 480, 100.0, (-0.08, 0.012, 0, 0, 0))
    pts = np.array([[0, 0, 5.0], [0, 0, -5.0], [100.0, 0, 1.0], [0.1, 0.1, 0.01]])
    uv, valid = cam.project(pts)
    assert valid.tolist() == [True, False, False, False]
    np.testing.assert_allclose(uv[0], [cam.cx, cam.cy])


def test_scaled_camera_keeps_rays():
    cam = CameraModel.from_fov(640, 480, 90.0)
    small = cam.scaled(160, 120)
    p = np.array([[0.7, -0.3, 2.0]])
    uv, _ = cam.project(p)
    uvs, _ = small.project(p)
    np.testing.assert_allclose((uvs + 0.5) * 4.0 - 0.5, uv, atol=1e-9)


def test_nav2_inflation_convention():
    cfg = InflationConfig(inflation_radius=0.8, inscribed_radius=0.25, cost_scaling_factor=3.0)
    d = np.array([np.nan, -0.3, 0.0, 0.1, 0.25, 0.26, 0.5, 0.8, 0.81, 5.0], dtype=np.float32)
    c = costs_from_distance(d, cfg)
    assert c[0] == UNKNOWN and c[1] == LETHAL and c[2] == LETHAL
    assert c[3] == INSCRIBED and c[4] == INSCRIBED
    assert c[5] == round(252 * np.exp(-3.0 * 0.01))
    assert c[6] == round(252 * np.exp(-3.0 * 0.25))
    assert c[7] == round(252 * np.exp(-3.0 * 0.55)) and c[8] == 0 and c[9] == 0
    assert np.all(np.diff(c[2:].astype(int)) <= 0)  # monotone in distance


def test_semantic_cost_adds_but_never_lowers():
    cfg = InflationConfig(inscribed_radius=0.25)
    d = np.array([0.0, 0.1, 0.5, 2.0, 2.0, np.nan], np.float32)
    sem = np.array([0.0, 0.0, 0.5, 0.3, np.nan, 0.9])
    base = costs_from_distance(d, cfg)
    c = costs_from_distance(d, cfg, semantic=sem)
    assert np.all(c[:5] >= base[:5])
    assert c[0] == LETHAL and c[1] == INSCRIBED  # not lowered, not pushed past lethal
    assert c[3] == round(0.3 * 252) and c[4] == 0 and c[5] == UNKNOWN
    assert c[2] == min(252, round(252 * np.exp(-3 * 0.25)) + 126)


def test_occupancy_table_is_nav2s():
    occ = occupancy_from_costs(np.arange(256, dtype=np.uint8))
    assert occ[0] == 0 and occ[253] == 99 and occ[254] == 100 and occ[255] == -1
    assert occ[1] == 1 and occ[252] == 98 and np.all(np.diff(occ[1:253].astype(int)) >= 0)
    back = costs_from_occupancy(occ)
    assert back[254] == LETHAL and back[253] == INSCRIBED and back[255] == UNKNOWN and back[0] == 0
    assert np.max(np.abs(back[1:253].astype(int) - np.arange(1, 253))) <= 3


def test_inflation_config_validation_names_the_field():
    with pytest.raises(ValueError, match="inflation_radius"):
        InflationConfig(inflation_radius=0.0)
    with pytest.raises(ValueError, match="inscribed_radius"):
        InflationConfig(inscribed_radius=2.0)


def test_grid_indexing():
    g = Grid2D.centred((1.02, -3.0), 4.0, 2.0, 0.05)
    assert g.shape == (40, 80)
    X, Y = g.cell_centres()
    g.data[:] = X + 10 * Y
    xy = np.array([[1.0, -3.0], [g.origin[0], g.origin[1]], [100.0, 0.0]])
    vals = g.sample(xy)
    row, col, inside = g.index_of(xy)
    assert inside.tolist() == [True, True, False] and (row[1], col[1]) == (0, 0)
    assert abs(vals[0] - (1.0 - 30.0)) < 0.06 * 11 and np.isnan(vals[2])


def test_grid_crop_keeps_the_lattice_and_clips():
    g = Grid2D.centred((0.0, 0.0), 40.0, 40.0, 0.05)
    X, Y = g.cell_centres()
    g.data[:] = X + 100 * Y
    c = g.crop((3.0, -2.0), 20.0, 20.0)
    assert c.shape == (400, 400)
    np.testing.assert_allclose(c.sample(np.array([[3.0, -2.0]])), g.sample(np.array([[3.0, -2.0]])))
    edge = g.crop((19.0, 0.0), 20.0, 20.0)  # clipped at the map border
    assert edge.cols < 400 and edge.xs()[-1] == pytest.approx(g.xs()[-1])
    with pytest.raises(ValueError, match="outside"):
        g.crop((500.0, 0.0), 2.0, 2.0)
