"""Cost volume to the front-region ESDF, on synthetic Gaussian-like points."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from splatblox_ros.core.esdf.ground import GroundConfig, estimate_ground
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.transforms import pose2d
from splatblox_ros.core.traversability import (
    FlatGround,
    GridGround,
    TraversabilityConfig,
    cell_costs,
    cost_volume_esdf,
    opacity_weight,
    signed_distance_to_lethal,
)
from splatblox_ros.core.traversability.cost_esdf import fill_nearest

RES = 0.05


def ground_points(rng, x_range, y_range, n, z_fn=lambda x, y: 0.0 * x, cost=0.1):
    x = rng.uniform(*x_range, n)
    y = rng.uniform(*y_range, n)
    z = z_fn(x, y) + rng.normal(0, 0.01, n)
    return np.stack([x, y, z], 1), np.full(n, cost), np.full(n, 0.9)


def cylinder_points(rng, cx, cy, radius, height, n, cost=1.0, opacity=0.95, z0=0.0):
    a = rng.uniform(0, 2 * np.pi, n)
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    z = rng.uniform(z0, z0 + height, n)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a), z], 1), np.full(n, cost), np.full(n, opacity)


def stack(*parts):
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


@pytest.fixture
def scene():
    """Flat ground ahead of a robot at the origin, a trunk, a grass patch and an overhanging canopy."""
    rng = np.random.default_rng(1)
    ground = ground_points(rng, (-1, 5), (-5, 5), 200_000)
    trunk = cylinder_points(rng, 2.0, 1.0, 0.2, 1.5, 20_000)
    grass = cylinder_points(rng, 2.5, -2.0, 0.6, 0.7, 30_000, cost=0.5, opacity=0.6)
    canopy = cylinder_points(rng, 1.0, -0.5, 0.5, 0.5, 10_000, cost=1.0, z0=2.5)  # above the band
    return stack(ground, trunk, grass, canopy)


def test_trunk_is_lethal_grass_is_not_and_distances_follow_geometry(scene):
    xyz, cost, opacity = scene
    cfg = TraversabilityConfig(front_width=8.0, front_depth=4.0, front_rear=0.0)  # the paper's region
    out = cost_volume_esdf(xyz, cost, opacity, np.eye(4), FlatGround(0.0), cfg)
    g = out.esdf

    def at(x, y):
        return float(g.sample(np.array([[x, y]]))[0])

    # Inside the trunk: zero or negative; its centre deep inside.
    assert at(2.0, 1.0) < -0.1
    # Ring around the trunk: the clearance to its boundary (radius 0.2) within one cell + sampling.
    for ang in np.linspace(0, 2 * np.pi, 12, endpoint=False):
        for r_out in (0.4, 0.7):
            x, y = 2.0 + r_out * np.cos(ang), 1.0 + r_out * np.sin(ang)
            assert abs(at(x, y) - (r_out - 0.2)) < 1.5 * RES, (x, y, at(x, y))
    # Grass: not lethal, positive, and capped by (1 - c) d_max = 1 m (clearance to the trunk is more).
    assert out.cost.sample(np.array([[2.5, -2.0]]))[0] == pytest.approx(0.5, abs=1e-6)
    assert 0 < at(2.5, -2.0) <= (1 - 0.5) * cfg.d_max + 1e-6
    # The canopy at 2.5 m is above the band: the cell under it is ground-cost, not lethal.
    assert out.cost.sample(np.array([[1.0, -0.5]]))[0] == pytest.approx(0.1, abs=1e-6)
    assert at(1.0, -0.5) > 0.5
    # Outside the region (behind the robot) NaN although ground points exist there.
    assert np.isnan(at(-0.5, 0.0))
    assert np.isnan(out.esdf.data[~out.in_region]).all()


def test_esdf_equals_min_of_cost_bound_and_scipy_edt(scene):
    xyz, cost, opacity = scene
    cfg = TraversabilityConfig(fill_holes=0.0, edt_backend="edt")
    out = cost_volume_esdf(xyz, cost, opacity, pose2d(0.3, -0.2, 0.4), FlatGround(0.0), cfg)
    assert out.points_used > 0
    # Independent recomputation from the cost grid with scipy.
    c = out.cost.data  # NaN outside F and where unknown
    lethal = np.nan_to_num(c, nan=0.0) >= cfg.lethal_threshold
    assert lethal.any()
    outside = ndimage.distance_transform_edt(~lethal) * RES
    inside = ndimage.distance_transform_edt(lethal) * RES
    d_geo = np.where(lethal, RES - inside, outside)
    expect = np.minimum((1 - c) * cfg.d_max, d_geo)
    got = out.esdf.data
    known = np.isfinite(expect)
    assert known.sum() > 1000
    assert np.array_equal(np.isfinite(got), known)
    # The only lethal object (the trunk; the canopy is above the band) lies inside F, so the mask
    # rebuilt from the in-F costs is the one the core used.
    T = pose2d(0.3, -0.2, 0.4)
    assert cfg.region.contains(np.array([[1.8, 1.0], [2.2, 1.0], [2.0, 0.8], [2.0, 1.2]]), T).all()
    np.testing.assert_allclose(got[known], expect[known], atol=1e-5)


def test_signed_distance_matches_scipy_and_sign_convention():
    rng = np.random.default_rng(3)
    lethal = rng.uniform(size=(60, 80)) > 0.97
    lethal[20:30, 20:35] = True
    d = signed_distance_to_lethal(lethal, RES, "edt")
    d_scipy = signed_distance_to_lethal(lethal, RES, "scipy")
    np.testing.assert_allclose(d, d_scipy, atol=1e-5)
    np.testing.assert_allclose(d[~lethal], (ndimage.distance_transform_edt(~lethal) * RES)[~lethal], atol=1e-5)
    assert (d[lethal] <= 1e-7).all()
    assert d[25, 21] == pytest.approx(-RES) and d[20, 25] == pytest.approx(0.0) and d[25, 27] < -2 * RES
    assert np.isinf(signed_distance_to_lethal(np.zeros((4, 4), bool), RES)).all()


def test_cell_costs_opacity_weighted_max_against_brute_force():
    rng = np.random.default_rng(7)
    shape = (6, 7)
    n = 400
    rows, cols = rng.integers(0, 6, n), rng.integers(0, 7, n)
    rows[rows == 5] = 4  # keep row 5 empty
    cost, opac = rng.uniform(size=n), rng.uniform(0.01, 1, n)
    full = 0.4
    got = cell_costs(rows, cols, cost, opacity_weight(opac, full), shape)
    for r in range(shape[0]):
        for c in range(shape[1]):
            m = (rows == r) & (cols == c)
            if not m.any():
                assert np.isnan(got[r, c])
            else:
                assert got[r, c] == pytest.approx(np.max(np.minimum(1, opac[m] / full) * cost[m]), rel=1e-6)


def test_opacity_weighting_intent_in_the_full_pipeline():
    """An opaque cheap surface outvotes a faint expensive floater; a solid obstacle over ground stays lethal."""
    rng = np.random.default_rng(5)
    ground = ground_points(rng, (0, 4), (-4, 4), 100_000)
    floater = cylinder_points(rng, 1.0, 1.0, 0.3, 0.5, 5_000, cost=1.0, opacity=0.1)
    solid = cylinder_points(rng, 3.0, -1.0, 0.3, 0.5, 5_000, cost=1.0, opacity=0.8)
    xyz, cost, opac = stack(ground, floater, solid)
    out = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(full_opacity=0.5))
    c_floater, c_solid = out.cost.sample(np.array([[1.0, 1.0], [3.0, -1.0]]))
    assert c_floater == pytest.approx(0.2, abs=1e-6) and c_solid == pytest.approx(1.0)
    # full_opacity = 1 is the plain max(o c): the solid obstacle at opacity 0.8 would not reach 0.9.
    plain = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(full_opacity=1.0))
    assert plain.cost.sample(np.array([[3.0, -1.0]]))[0] == pytest.approx(0.8)


def test_cells_without_points_are_unknown_and_holes_fill_conservatively():
    rng = np.random.default_rng(2)
    ground = ground_points(rng, (0, 4), (-4, 4), 150_000)
    block = cylinder_points(rng, 3.0, -2.0, 0.3, 0.5, 20_000)
    xyz, cost, opac = stack(ground, block)
    # A 1 m x 1 m patch with no points (unknown) and a one-cell pin-hole inside the lethal block
    # (the cell whose centre is (3.025, -1.975): x in [3.0, 3.05), y in [-2.0, -1.95)).
    gap = (xyz[:, 0] > 1.0) & (xyz[:, 0] < 2.0) & (xyz[:, 1] > 0.0) & (xyz[:, 1] < 1.0)
    pin = (xyz[:, 0] >= 3.0) & (xyz[:, 0] < 3.05) & (xyz[:, 1] >= -2.0) & (xyz[:, 1] < -1.95)
    keep = ~(gap | pin)
    xyz, cost, opac = xyz[keep], cost[keep], opac[keep]
    no_fill = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(fill_holes=0.0, fill_unknown=0.0))
    fill = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(fill_holes=0.05, fill_unknown=0.0))
    q_gap, q_pin = np.array([[1.5, 0.5]]), np.array([[3.025, -1.975]])
    assert np.isnan(no_fill.esdf.sample(q_gap)[0]) and np.isnan(no_fill.cost.sample(q_gap)[0])
    assert np.isnan(fill.esdf.sample(q_gap)[0])  # a 1 m gap is not a hole
    assert np.isnan(no_fill.cost.sample(q_pin)[0])
    assert fill.cost.sample(q_pin)[0] == pytest.approx(1.0) and fill.esdf.sample(q_pin)[0] < 0
    # Filling touches only unknown cells next to observed ones.
    known = np.isfinite(no_fill.cost.data)
    np.testing.assert_array_equal(fill.cost.data[known], no_fill.cost.data[known])


def test_sloped_ground_is_not_an_obstacle_with_estimated_ground():
    rng = np.random.default_rng(4)
    slope = np.tan(np.radians(15.0))
    xyz, cost, opac = ground_points(rng, (-1, 5), (-5, 5), 150_000, z_fn=lambda x, y: slope * x, cost=0.1)
    post = cylinder_points(rng, 3.0, 0.0, 0.15, 0.8, 10_000, z0=slope * 3.0)
    xyz, cost, opac = stack((xyz, cost, opac), post)
    T = pose2d(0.0, 0.0, 0.0)
    ground = GridGround(estimate_ground(xyz, Grid2D.centred((2.0, 0.0), 8.0, 12.0, 0.5), GroundConfig(cell_size=0.5)))
    out = cost_volume_esdf(xyz, cost, opac, T, ground, TraversabilityConfig(height_min=-0.1, height_max=1.0))
    d = out.esdf.data
    far = out.esdf.sample(np.array([[1.0, 2.0], [3.5, -3.0]]))
    assert (far > 0.5).all()
    assert out.esdf.sample(np.array([[3.0, 0.0]]))[0] <= 0.0
    lethal_area = np.nansum(out.cost.data >= 0.9) * RES * RES
    assert lethal_area < 0.2  # only the post (0.07 m^2 + a ring of cells), no slope cells
    # With a flat ground at 0 the band is wrong on the slope: the upper slope leaves it and cells go unknown.
    flat = cost_volume_esdf(xyz, cost, opac, T, FlatGround(0.0), TraversabilityConfig(height_min=-0.1, height_max=1.0,
                                                                                     fill_unknown=0.0))
    assert np.isnan(flat.esdf.sample(np.array([[3.9, 2.0]]))[0]) and np.isfinite(d).sum() > np.isfinite(flat.esdf.data).sum()


def test_bad_lengths_and_config_values_are_rejected():
    with pytest.raises(ValueError, match="same length"):
        cost_volume_esdf(np.zeros((3, 3)), np.zeros(2), np.zeros(3), np.eye(4), FlatGround(), TraversabilityConfig())
    for field, value in (("d_max", 0.0), ("lethal_threshold", 1.5), ("resolution", 0.0), ("height_max", -1.0),
                         ("edt_backend", "fast"), ("front_depth", -2.0)):
        with pytest.raises(ValueError, match=field):
            TraversabilityConfig(**{field: value})


def test_empty_input_gives_an_all_unknown_grid():
    out = cost_volume_esdf(np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.eye(4), FlatGround(), TraversabilityConfig())
    assert out.esdf.data.size > 0 and np.isnan(out.esdf.data).all() and out.points_used == 0


def test_fill_unknown_gives_an_unseen_interior_its_faces_pliable_cost_but_never_spreads_lethal():
    rng = np.random.default_rng(7)
    ground = ground_points(rng, (0, 4), (-4, 4), 150_000)
    # A pliable shrub (cost 0.75) whose interior has no points (the camera saw only its face), and a
    # rigid post whose shadow behind it (+x) has no points either.
    shrub = cylinder_points(rng, 2.0, 1.5, 0.6, 0.8, 30_000, cost=0.75)
    post = cylinder_points(rng, 2.0, -1.5, 0.25, 1.0, 20_000, cost=1.0)
    xyz, cost, opac = stack(ground, shrub, post)
    interior = np.hypot(xyz[:, 0] - 2.0, xyz[:, 1] - 1.5) < 0.45
    shadow = (xyz[:, 0] > 2.1) & (xyz[:, 0] < 3.0) & (np.abs(xyz[:, 1] + 1.5) < 0.3)
    keep = ~(interior | shadow)
    xyz, cost, opac = xyz[keep], cost[keep], opac[keep]
    base = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(fill_unknown=0.0))
    filled = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(fill_unknown=1.0))
    q_in, q_shadow = np.array([[2.0, 1.5]]), np.array([[2.5, -1.5]])
    assert np.isnan(base.cost.sample(q_in)[0]) and np.isnan(base.esdf.sample(q_in)[0])
    assert filled.cost.sample(q_in)[0] == pytest.approx(0.75)
    assert 0 < filled.esdf.sample(q_in)[0] <= 0.25 * TraversabilityConfig().d_max + 1e-6
    # The post's shadow is nearer to its lethal face than to anything pliable: it stays unknown (the
    # LiDAR decides there), and the post itself stays lethal.
    assert np.isnan(base.cost.sample(q_shadow)[0])
    assert np.isnan(filled.cost.sample(q_shadow)[0])
    assert filled.esdf.sample(np.array([[2.0, -1.5]]))[0] <= 0.0
    # Known cells are untouched, and nothing beyond the radius is filled.
    known = np.isfinite(base.cost.data)
    np.testing.assert_array_equal(filled.cost.data[known], base.cost.data[known])
    assert np.isnan(filled.cost.data[~filled.in_region]).all()


def test_fill_unknown_never_hides_a_post_taller_than_the_grass_in_front_of_it():
    """The hazard of filling unseen cells: a rigid post behind grass. The camera saw only the grass
    face (0.5 m high, cost 0.75); the post (1.2 m) behind it left no volume points, only scan returns.
    Its cells must stay unknown so that the LiDAR decides; grass-height returns are filled."""
    rng = np.random.default_rng(11)
    ground = ground_points(rng, (0, 4), (-4, 4), 150_000)
    face = cylinder_points(rng, 1.8, 0.0, 0.3, 0.5, 20_000, cost=0.75)  # the grass the camera saw
    xyz, cost, opac = stack(ground, face)
    hidden = (xyz[:, 0] > 2.0) & (xyz[:, 0] < 2.8) & (np.abs(xyz[:, 1]) < 0.4)  # unseen behind the face
    xyz, cost, opac = xyz[~hidden], cost[~hidden], opac[~hidden]
    post_xy = np.array([[2.35, 0.0]])
    post_returns = np.column_stack([rng.normal(2.35, 0.03, 400), rng.normal(0.0, 0.03, 400), rng.uniform(0.2, 1.2, 400)])
    grass_returns = np.column_stack([rng.uniform(2.0, 2.8, 4000), rng.uniform(-0.4, 0.4, 4000), rng.uniform(0.0, 0.5, 4000)])
    cfg = TraversabilityConfig(fill_unknown=1.0)
    with_post = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), cfg,
                                 scan_xyz=np.vstack([grass_returns, post_returns]).astype(np.float32))
    grass_only = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), cfg, scan_xyz=grass_returns.astype(np.float32))
    assert np.isnan(with_post.cost.sample(post_xy)[0])  # unknown: the LiDAR ESDF's obstacle decides
    assert grass_only.cost.sample(post_xy)[0] == pytest.approx(0.75)  # grass-height returns: vegetation
    assert with_post.cost.sample(np.array([[2.1, -0.3]]))[0] == pytest.approx(0.75)  # the grass beside the post
    # The margin is what separates them: a margin above the post's top fills it again.
    loose = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(fill_unknown=1.0, fill_height_margin=0.8),
                             scan_xyz=np.vstack([grass_returns, post_returns]).astype(np.float32))
    assert loose.cost.sample(post_xy)[0] == pytest.approx(0.75)


def test_a_speck_of_ground_cost_in_a_shrubs_face_does_not_leave_its_interior_unknown():
    """The camera saw a shrub's face (cost 0.75, 0.2 m deep) but not its interior. In the face lies a
    0.2 m patch of ground cost (the ground seen through a gap, or a wrong label): it stays ground, and
    the unseen interior behind it still takes the shrub's cost (with ``fill_speck_size`` 0 it stays
    unknown, which the LiDAR calls lethal). A clearing wider than the speck size still shadows."""
    rng = np.random.default_rng(23)
    ground = ground_points(rng, (0, 1.2), (-2, 2), 60_000)
    face = (rng.uniform(1.2, 1.4, 40_000), rng.uniform(-1.5, 1.5, 40_000), rng.uniform(0.0, 0.8, 40_000))
    face = np.stack(face, 1)
    in_speck = np.abs(face[:, 1]) < 0.1
    in_clearing = (face[:, 1] > 0.6) & (face[:, 1] < 1.2)
    face = face[~(in_speck | in_clearing)]
    speck = ground_points(rng, (1.2, 1.4), (-0.1, 0.1), 800, cost=0.25)
    clearing = ground_points(rng, (1.2, 1.8), (0.6, 1.2), 8_000, cost=0.25)
    xyz, cost, opac = stack(ground, (face, np.full(len(face), 0.75), np.full(len(face), 0.95)), speck, clearing)
    scan = np.column_stack([rng.uniform(1.2, 1.4, 3000), rng.uniform(-1.5, 1.5, 3000),
                            rng.uniform(0.2, 0.8, 3000)]).astype(np.float32)
    scan = scan[(np.abs(scan[:, 1]) > 0.12) & ~((scan[:, 1] > 0.55) & (scan[:, 1] < 1.25))]  # the face's returns, none in the gaps

    def run(**kw):
        out = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(**kw), scan_xyz=scan)
        return lambda x, y: out.cost.sample(np.array([[x, y]]))[0]

    shipped, off = run(), run(fill_speck_size=0.0)
    assert TraversabilityConfig().fill_speck_size >= 0.2  # the shipped rule is on and wider than the speck
    for at in (shipped, off):
        assert at(1.3, 0.02) == pytest.approx(0.25)  # the speck keeps its own cost
        assert at(1.6, -0.8) == pytest.approx(0.75)  # the interior behind the face
        assert np.isnan(at(1.95, 0.9))  # behind the clearing: unknown, the LiDAR decides
        assert at(1.5, 0.9) == pytest.approx(0.25)  # the clearing itself
    assert np.isnan(off(1.47, 0.02)) and np.isnan(off(1.52, 0.02))  # the speck's shadow, before the rule
    assert shipped(1.47, 0.02) == pytest.approx(0.75) and shipped(1.52, 0.02) == pytest.approx(0.75)


def test_fill_unknown_never_gives_a_hedge_the_scan_cannot_see_now_the_shrubs_cost():
    """The robot inside the shrubs of a hedge opening: the scan's returns end in the foliage round it,
    so the hedge beside the opening, which the camera saw (lethal faces in the volume), holds no return
    now. Its lethal cells go unknown (the LiDAR decides), and neither they nor the unseen hedge behind
    them may take the shrubs' cost from the fill; the shrubs' own unseen interior still does."""
    rng = np.random.default_rng(5)

    def box(lo, hi, n, cost):
        return rng.uniform(lo, hi, (n, 3)), np.full(n, cost), np.full(n, 0.95)

    ground = box((0, -4, -0.01), (1.2, 4, 0.01), 60_000, 0.1)
    shrub = box((1.2, -1.0, 0.0), (3.2, 0.9, 0.9), 200_000, 0.75)
    hedge = box((1.2, 0.9, 0.0), (3.2, 2.6, 1.3), 200_000, 1.0)
    xyz, cost, opac = stack(ground, shrub, hedge)
    seen = (xyz[:, 0] < 1.35) | (np.abs(xyz[:, 1] - 0.9) < 0.1)  # the faces toward the robot and the opening
    xyz, cost, opac = xyz[seen], cost[seen], opac[seen]
    scan = np.column_stack([rng.uniform(1.2, 1.5, 3000), rng.uniform(-0.8, 0.6, 3000),
                            rng.uniform(0.2, 0.9, 3000)]).astype(np.float32)  # the foliage in front of the robot only
    cfg = TraversabilityConfig()
    assert cfg.fill_unknown > 0 and cfg.raised_height > 0  # the shipped rules
    out = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), cfg, scan_xyz=scan)

    def at(x, y):
        return out.cost.sample(np.array([[x, y]]))[0]

    assert at(2.0, 0.0) == pytest.approx(0.75) and at(2.2, 0.7) == pytest.approx(0.75)  # the shrubs' interior
    for x, y in ((1.3, 1.5), (2.2, 0.95), (2.2, 1.1), (2.0, 1.5)):  # the hedge's seen faces and its interior
        assert np.isnan(at(x, y)), (x, y)
    # The same volume with the scan seeing the hedge: its faces are lethal again.
    hedge_returns = np.column_stack([rng.uniform(1.2, 3.2, 3000), rng.uniform(0.9, 1.0, 3000),
                                     rng.uniform(0.2, 1.3, 3000)]).astype(np.float32)
    seeing = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), cfg, scan_xyz=np.vstack([scan, hedge_returns]))
    assert seeing.cost.sample(np.array([[2.2, 0.95]]))[0] >= cfg.lethal_threshold


def test_fill_nearest_copies_the_nearest_source_within_the_radius_only():
    c = np.full((1, 12), np.nan, np.float32)
    c[0, 0], c[0, 11] = 0.5, 1.0
    out = fill_nearest(c, radius=0.2, resolution=0.05, below=0.9)  # 4 cells from the 0.5 cell
    np.testing.assert_array_equal(out[0, 1:5], np.full(4, 0.5, np.float32))
    assert np.isnan(out[0, 5:11]).all() and out[0, 11] == 1.0
    both = fill_nearest(c, radius=0.2, resolution=0.05)  # without the threshold the lethal cell spreads too
    np.testing.assert_array_equal(both[0, 7:11], np.full(4, 1.0, np.float32))
    assert fill_nearest(c, 0.0, 0.05) is c
    with pytest.raises(ValueError, match="fill_unknown"):
        TraversabilityConfig(fill_unknown=-1.0)
    with pytest.raises(ValueError, match="fill_height_margin"):
        TraversabilityConfig(fill_height_margin=-0.1)


def test_lethal_specks_narrower_than_the_size_are_dropped_and_objects_kept():
    rng = np.random.default_rng(8)
    ground = ground_points(rng, (0, 4), (-4, 4), 150_000)
    grass = ground_points(rng, (1.0, 3.0), (0.5, 2.5), 60_000, cost=0.75)
    speck = cylinder_points(rng, 2.0, 1.5, 0.04, 0.5, 500, cost=1.0)  # ~2 cells wide inside the grass
    trunk = cylinder_points(rng, 2.0, -1.5, 0.25, 1.0, 20_000, cost=1.0)
    xyz, cost, opac = stack(ground, grass, speck, trunk)
    base = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(lethal_min_size=0.0))
    clean = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(lethal_min_size=0.15))
    q_speck, q_trunk = np.array([[2.0, 1.5]]), np.array([[2.0, -1.5]])
    assert base.cost.sample(q_speck)[0] >= 0.9 and base.esdf.sample(q_speck)[0] <= 0.0
    assert clean.cost.sample(q_speck)[0] == pytest.approx(0.75)
    assert clean.esdf.sample(q_speck)[0] > 0.0
    assert clean.cost.sample(q_trunk)[0] >= 0.9 and clean.esdf.sample(q_trunk)[0] <= 0.0

    def trunk_cells(g):
        X, Y = g.cost.cell_centres()
        return int(((g.cost.data >= 0.9) & (np.hypot(X - 2.0, Y + 1.5) < 0.5)).sum())

    assert trunk_cells(clean) >= 0.8 * trunk_cells(base)  # the trunk keeps (almost) all its cells
    with pytest.raises(ValueError, match="lethal_min_size"):
        TraversabilityConfig(lethal_min_size=2.0)


def test_low_lethal_patches_need_a_raised_obstacle_next_to_them():
    rng = np.random.default_rng(9)
    ground = ground_points(rng, (0, 4), (-4, 4), 150_000, cost=0.5)
    patch = cylinder_points(rng, 2.0, 1.5, 0.15, 0.03, 3_000, cost=1.0, z0=-0.01)  # dark stones: flat, "obstacle"
    rock_top = cylinder_points(rng, 2.0, -1.5, 0.25, 0.3, 20_000, cost=1.0, z0=0.1)
    rock_base = cylinder_points(rng, 2.0, -1.5, 0.35, 0.1, 10_000, cost=1.0)  # its widest part is low
    xyz, cost, opac = stack(ground, patch, rock_top, rock_base)
    off = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(lethal_min_height=0.0))
    on = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(lethal_min_height=0.1))
    q_patch, q_base = np.array([[2.0, 1.5]]), np.array([[2.0, -1.5 + 0.32]])  # the base ring, beyond the top
    assert off.cost.sample(q_patch)[0] >= 0.9  # off: the patch is an obstacle
    assert on.cost.sample(q_patch)[0] == pytest.approx(0.5)  # on: the ground's cost under it
    assert on.esdf.sample(q_patch)[0] > 0.5
    assert on.cost.sample(q_base)[0] >= 0.9 and on.esdf.sample(q_base)[0] <= 0.0  # kept: raised part beside it

    def rock_cells(g):
        X, Y = g.cost.cell_centres()
        return int(((g.cost.data >= 0.9) & (np.hypot(X - 2.0, Y + 1.5) < 0.5)).sum())

    assert rock_cells(on) == rock_cells(off)
    with pytest.raises(ValueError, match="lethal_min_height"):
        TraversabilityConfig(lethal_min_height=-0.1)
    with pytest.raises(ValueError, match="lethal_support_radius"):
        TraversabilityConfig(lethal_support_radius=3.0)


def box_points(rng, lo, hi, n, cost=1.0, opacity=0.95):
    """[n] points uniformly in the axis-aligned box ``lo``..``hi`` (a solid: its surface and inside)."""
    xyz = rng.uniform(lo, hi, (n, 3))
    return xyz, np.full(n, cost), np.full(n, opacity)


def log_points(rng, x, y_range, radius, n, cost=1.0):
    """A log lying across the path: the upper half of a cylinder along y, axis ``radius`` above the ground."""
    a = rng.uniform(0.0, np.pi, n)
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    return (np.stack([x + r * np.cos(a), rng.uniform(*y_range, n), radius + r * np.sin(a)], 1), np.full(n, cost),
            np.full(n, 0.95))


def test_shipped_default_low_rigid_objects_stay_lethal_a_flat_obstacle_patch_does_not():
    # issue #19: the shipped rule (lethal_min_height 0.1 m, support 0.3 m). A kerb 0.15 m high and a
    # log 0.24 m thick stand up from the ground: lethal along their whole length. A flat patch the
    # segmenter calls "obstacle" (dark asphalt, a shadow) is not, and takes the ground's cost.
    cfg = TraversabilityConfig()
    assert cfg.lethal_min_height == pytest.approx(0.1) and cfg.lethal_support_radius == pytest.approx(0.3)
    rng = np.random.default_rng(19)
    ground = ground_points(rng, (0, 4), (-4, 4), 150_000, cost=0.25)
    kerb = box_points(rng, (1.0, -3.5, -0.01), (1.15, -1.0, 0.15), 6_000)
    log = log_points(rng, 3.0, (-3.5, -1.0), 0.12, 8_000)
    patch = box_points(rng, (1.5, 0.5, -0.02), (3.0, 3.0, 0.03), 20_000)  # 1.5 x 2.5 m, flat
    xyz, cost, opac = stack(ground, kerb, log, patch)
    g = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), cfg)
    ys = np.arange(-3.4, -1.05, 0.05)
    for name, x in (("kerb", 1.075), ("log", 3.0)):
        q = np.column_stack([np.full(len(ys), x), ys])
        assert (g.esdf.sample(q) <= 0.0).all(), f"{name}: not lethal along its length"
    X, Y = g.cost.cell_centres()
    inside = (X > 1.55) & (X < 2.95) & (Y > 0.55) & (Y < 2.95)
    assert np.allclose(g.cost.data[inside], 0.25)  # the ground's cost, never lethal
    assert (g.esdf.data[inside] > 0.5).all()
    off = cost_volume_esdf(xyz, cost, opac, np.eye(4), FlatGround(0.0), TraversabilityConfig(lethal_min_height=0.0))
    assert (off.esdf.data[inside] <= 0.0).all()  # without the rule the patch is an obstacle
