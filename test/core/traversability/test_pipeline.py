"""TraversabilityMapper end to end without ROS, on the projected backend and the small scene."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.esdf.ground import GroundConfig
from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.transforms import pose2d
from splatblox_ros.core.traversability import TraversabilityConfig
from splatblox_ros.core.traversability.cost_filter import median_cost_image
from splatblox_ros.core.traversability.pipeline import FlatGround, MapperConfig, TraversabilityMapper
from splatblox_ros.core.traversability.volume import ProjectedVolume, make_cost_volume, occluded_in_view
from splatblox_ros.navbench.config import CorruptionConfig
from splatblox_ros.navbench.corruption import corrupt_classes
from test.core.traversability.scene import GRASS, PILLAR, Frame, cost_image, scene_points


@pytest.fixture(scope="module")
def setup():
    robot = load_robot("ghost")
    cam = robot.camera_model()
    T_odom_base = pose2d(0.0, 0.0, 0.0, z=0.5)
    T_odom_cam = T_odom_base @ robot.T_base_camera
    frame = scene_points()
    return cam, T_odom_base, T_odom_cam, frame, cost_image(frame, cam, T_odom_cam)


def test_update_produces_the_scene_esdf_and_stage_timings(setup):
    cam, T_odom_base, T_odom_cam, frame, img = setup
    m = TraversabilityMapper(make_cost_volume("projected"), MapperConfig(backend="projected"))
    up = m.update(frame.points_odom, 1_000, T_odom_base, img, cam, T_odom_cam)
    assert set(up.timings_ms) == {"spawn", "optimise", "to_points", "ground", "grid_esdf", "total"}
    assert up.size == len(up.xyz) > 10_000
    g = up.grids.esdf
    px, py, pr = PILLAR
    assert g.sample(np.array([[px - pr + 0.02, py]]))[0] <= 0
    assert g.sample(np.array([[px - 0.8, py]]))[0] == pytest.approx(0.6, abs=0.1)
    assert 0 < g.sample(np.array([GRASS[:2]]))[0] <= 0.25 * m.trav.d_max + 1e-6  # grass cost 0.75: (1 - c) d_max
    assert g.z == pytest.approx(0.0, abs=0.05)  # slice at the ground under the robot


def test_points_outside_the_camera_view_get_no_cost(setup):
    cam, T_odom_base, T_odom_cam, frame, img = setup
    vol = ProjectedVolume()
    behind = frame.points_odom[frame.points_odom[:, 0] < -0.5]
    vol.integrate(behind, 0, img, cam, T_odom_cam)
    assert vol.size == 0
    vol.integrate(frame.points_odom, 1, img, cam, T_odom_cam)
    xyz, cost, opac = vol.sample_points(1.0)
    assert len(xyz) > 0 and np.isfinite(cost).all() and (opac == 1).all()
    # One point per 5 cm voxel: integrating the same scan again does not grow the map.
    n = vol.size
    vol.integrate(frame.points_odom, 2, img, cam, T_odom_cam)
    assert vol.size == n


def test_ground_memory_covers_the_blind_ring(setup):
    """With the area near the robot unseen by the current scan, the previous estimate fills it."""
    cam, T_odom_base, T_odom_cam, frame, img = setup
    raised = frame.points_odom.copy()
    raised[:, 2] += 0.3  # terrain 0.3 m higher than where the robot stands
    near = np.hypot(raised[:, 0], raised[:, 1]) < 2.5
    far_only = raised[~near]
    for memory in (True, False):
        m = TraversabilityMapper(make_cost_volume("projected"), MapperConfig(backend="projected", ground_memory=memory),
                                 TraversabilityConfig(), GroundConfig())
        m.estimate_ground(raised, T_odom_base)  # an earlier scan saw the ground near the robot ...
        # ... but with a dip there now: the current scan has points only far away, 0.3 m lower.
        near_low = far_only.copy()
        near_low[:, 2] -= 0.3
        ground = m.estimate_ground(near_low, T_odom_base)
        z = ground.height_at(np.array([[1.0, 0.0]]))[0]
        assert z == pytest.approx(0.3 if memory else 0.0, abs=0.05)


def test_bad_mapper_config_names_the_field():
    with pytest.raises(ValueError, match="backend"):
        MapperConfig(backend="voxblox")
    with pytest.raises(ValueError, match="sample_fraction"):
        MapperConfig(sample_fraction=-0.1)
    with pytest.raises(ValueError, match="backend"):
        make_cost_volume("voxblox")


def test_points_behind_a_nearer_surface_are_occluded():
    cam = CameraModel.from_fov(160, 120, 90.0)
    rng = np.random.default_rng(0)
    # A wall at 2 m covering the left half of the view, a far wall at 6 m over the whole view.
    # (dense enough that every 1.5 degree image cell of the near wall holds some of its points)
    near = np.stack([rng.uniform(-2.0, 0.0, 30000), rng.uniform(-1.4, 1.4, 30000), np.full(30000, 2.0)], 1)
    far = np.stack([rng.uniform(-5.5, 5.5, 8000), rng.uniform(-4, 4, 8000), np.full(8000, 6.0)], 1)
    occ = occluded_in_view(np.concatenate([near, far]), cam)
    occ_near, occ_far = occ[:30000], occ[30000:]
    assert not occ_near.any()
    u = far[:, 0] / far[:, 2]  # normalised image x of the far points
    behind = (u < -0.05) & (np.abs(far[:, 1] / far[:, 2]) < 0.65)
    clear = u > 0.1
    assert occ_far[behind].mean() > 0.95 and occ_far[clear].mean() < 0.02
    # A tilted plane (ground seen at a grazing angle) is not self-occluding at these depths.
    x = rng.uniform(-3, 3, 5000)
    z = rng.uniform(2.0, 5.0, 5000)
    ground = np.stack([x, np.full(5000, 0.4), z], 1)  # 0.4 m below the optical axis
    assert occluded_in_view(ground, cam).mean() < 0.05


def test_gsplat_update_reports_why_the_optimisation_stopped(setup):
    """The gsplat backend's optimisation stop reason reaches the update (the node's diagnostics)."""
    from splatblox_ros.core.gsplat import GSplatConfig  # noqa: PLC0415 - core.gsplat pulls in torch

    cam, T_odom_base, T_odom_cam, frame, img = setup
    m = TraversabilityMapper(make_cost_volume("gsplat", GSplatConfig(max_iterations=2, update_budget_s=60.0)),
                             MapperConfig(backend="gsplat"))
    up = m.update(frame.points_odom, 1_000, T_odom_base, img, cam, T_odom_cam)
    assert up.iterations == 2 and up.optimise_stop == "max_iterations"
    none = TraversabilityMapper(make_cost_volume("gsplat", GSplatConfig(update_budget_s=0.0)), MapperConfig(backend="gsplat"))
    up = none.update(frame.points_odom, 1_000, T_odom_base, img, cam, T_odom_cam)
    assert up.iterations == 0 and up.optimise_stop == "no_budget"
    projected = TraversabilityMapper(make_cost_volume("projected"), MapperConfig(backend="projected"))
    assert projected.update(frame.points_odom, 1_000, T_odom_base, img, cam, T_odom_cam).optimise_stop == ""


def test_cost_median_removes_specks_and_keeps_objects_and_unknown():
    img = np.full((40, 60), 0.5, np.float32)
    img[10, 10] = 1.0  # one-pixel speck
    img[20:22, 30] = 1.0  # a 2 x 1 speck
    img[30, 20] = 0.0  # a low speck
    img[5:25, 40:50] = 1.0  # an object
    img[0:5, :] = np.nan  # sky above the object's top edge
    img[5:8, 5:8] = 0.75  # a pliable patch 3 px wide
    img[12:16, 52:55] = np.nan  # an unsure patch two pixels right of the object...
    img[12:16, 50:52] = 0.0  # ...with ground between them
    out = median_cost_image(img, 3)
    assert out[10, 10] == 0.5 and (out[20:22, 30] == 0.5).all() and out[30, 20] == 0.5
    np.testing.assert_array_equal(out[5:24, 40:50], img[5:24, 40:50])  # incl. the edge next to the sky
    assert (out[24, 41:49] == 1.0).all() and out[24, 40] == out[24, 49] == 0.5  # bottom corners rounded
    assert (out[5:7, 5:8] == 0.75).all() and out[7, 6] == 0.75  # the patch keeps all but its lower corners
    assert np.isnan(out[0:5]).all() and np.isnan(out[12:16, 52:55]).all() and not np.isnan(out[5:12]).any()
    # unknown takes no part: the object's edge column 49 keeps 1.0, the two ground columns between
    # keep 0.0 (6 ground of 6 known; 6 ground of 9)
    assert (out[13:15, 50:52] == 0.0).all() and (out[12:16, 49] == 1.0).all()
    sky_only = np.full((5, 5), np.nan, np.float32)
    sky_only[2, 2] = 0.25  # a known pixel alone in the unknown keeps its cost
    sky_only[2, 3] = 1.0  # ... and with one known neighbour too (the tie goes to its own)
    np.testing.assert_array_equal(median_cost_image(sky_only, 3)[2, 2:4], [0.25, 1.0])
    assert median_cost_image(img, 1) is img
    np.testing.assert_array_equal(median_cost_image(img, 7)[15, 45], 1.0)  # the scipy path (> 5 px)
    for bad in (-1, 2, 16):
        with pytest.raises(ValueError, match="cost_median_px"):
            MapperConfig(cost_median_px=bad)


def test_cost_median_keeps_classes_under_pixel_flips():
    """Per-pixel class noise (the robustness table's flips, navbench.corruption): a grey opening took
    each square's lowest cost, so 30 % flipped pixels left a shrub mostly ground-cost (below
    pliable_min_cost: its standing returns went unknown, the LiDAR's lethal) and a rock below lethal;
    the median keeps both, and still removes the flips' high specks on the ground."""
    costs = np.array([0.0, 0.25, 0.5, 0.75, 1.0], np.float32)
    classes = np.full((120, 160), 3, np.uint8)  # shrub (high_resistance)
    classes[:, :50] = 0  # ground
    classes[30:90, 100:130] = 4  # a rock
    cost = costs[corrupt_classes(classes, 5, CorruptionConfig(flip_fraction=0.3), np.random.default_rng(4))]
    out = median_cost_image(cost, 3)
    inner = np.zeros_like(classes, bool)
    inner[2:-2, 2:-2] = True
    shrub, rock, ground = inner & (classes == 3), inner & (classes == 4), inner & (classes == 0)
    assert (cost[shrub] >= 0.6).mean() < 0.8 and (out[shrub] >= 0.6).mean() > 0.9
    assert (cost[rock] >= 0.9).mean() < 0.75 and (out[rock] >= 0.9).mean() > 0.75
    assert (cost[ground] >= 0.9).mean() > 0.05 and (out[ground] >= 0.9).mean() < 0.005


def _known_median_reference(img: np.ndarray, size: int) -> np.ndarray:
    """Per pixel, in plain numpy: the median of the known pixels of its square (edges replicated),
    its own cost added once when their count is even."""
    r = size // 2
    h, w = img.shape
    pad = np.pad(img, r, mode="edge")
    out = img.copy()
    for v in range(h):
        for u in range(w):
            if np.isnan(img[v, u]):
                continue
            win = pad[v : v + size, u : u + size].ravel()
            known = win[~np.isnan(win)]
            if known.size % 2 == 0:
                known = np.append(known, img[v, u])
            out[v, u] = np.sort(known)[known.size // 2]
    return out


@pytest.mark.parametrize("size", [3, 5, 7])
def test_cost_median_equals_the_known_pixel_median(size):
    rng = np.random.default_rng(size)
    img = rng.choice(np.array([0.0, 0.25, 0.5, 0.75, 1.0], np.float32), (37, 53))
    img[rng.random(img.shape) < 0.15] = np.nan  # scattered unknown
    img[5:15, 20:35] = np.nan  # an unknown region
    img[:, 0] = np.nan  # along the border
    got = median_cost_image(img, size)
    np.testing.assert_array_equal(got, _known_median_reference(img, size))
    assert got.dtype == np.float32 and got.shape == img.shape
    clean = np.nan_to_num(img, nan=0.5)
    np.testing.assert_array_equal(median_cost_image(clean, size), _known_median_reference(clean, size))


def test_unsure_pixels_do_not_turn_a_shrub_into_an_obstacle():
    """A shrub seen close up: the colour backend leaves a fifth of it unknown in clusters, and 30 %
    flips put obstacle specks among them. Counting unknown as the highest cost (a first version of
    the median) made a speck plus four unknown neighbours an obstacle pixel (1-2 % of the shrub in
    simulator frames: lethal specks inside the S3 opening, and the robot froze); the known-pixel
    median leaves almost none, and keeps the shrub pliable."""
    rng = np.random.default_rng(7)
    classes = np.full((120, 160), 3, np.uint8)  # shrub (high_resistance, 0.75)
    classes[np.asarray(rng.random((30, 40)) < 0.25).repeat(4, 0).repeat(4, 1)] = 255  # unsure, in 4 px clusters
    flipped = corrupt_classes(classes, 5, CorruptionConfig(flip_fraction=0.3), rng)
    costs = np.array([0.0, 0.25, 0.5, 0.75, 1.0], np.float32)
    img = np.where(flipped < 5, costs[np.minimum(flipped, 4)], np.float32(np.nan)).astype(np.float32)
    out = median_cost_image(img, 3)
    known = ~np.isnan(img)
    assert (img[known] >= 0.9).mean() > 0.05  # the specks
    assert (out[known] >= 0.9).mean() < 0.003
    shrub = classes == 3
    assert (img[shrub] >= 0.6).mean() < 0.8 and (out[shrub] >= 0.6).mean() > 0.9


def test_the_confidence_image_weighs_the_evidence(setup):
    # issue #19: a pixel of confidence 0 gives no evidence (the projected volume keeps no point for
    # it, so the pillar's cells are unknown and the fusion falls back to the LiDAR there); confidence
    # 1 everywhere is the same as none; a confidence image of another size is an error naming both.
    cam, T_odom_base, T_odom_cam, frame, img = setup
    px, py, pr = PILLAR
    q = np.array([[px - pr + 0.02, py]])

    def run(conf):
        m = TraversabilityMapper(make_cost_volume("projected"), MapperConfig(backend="projected"))
        return m.update(frame.points_odom, 1_000, T_odom_base, img, cam, T_odom_cam, confidence_image=conf)

    full = run(np.ones_like(img))
    none = run(None)
    np.testing.assert_array_equal(full.grids.esdf.data, none.grids.esdf.data)
    assert full.grids.esdf.sample(q)[0] <= 0
    unsure = np.where(img >= 0.9, np.float32(0.0), np.float32(1.0))  # the pillar's pixels: no confidence
    out = run(unsure)
    assert np.isnan(out.grids.esdf.sample(q)[0])
    assert len(out.xyz) < len(full.xyz)
    with pytest.raises(ValueError, match="confidence image is"):
        run(np.ones((3, 4), np.float32))


def test_an_object_the_camera_cannot_name_falls_back_to_the_lidar(setup):
    """The pillar painted once with a vegetation cost (seen through grass, or at a silhouette), then seen
    on unknown pixels (a fence or a grey rock the segmenter cannot name): with ``max_unnamed_share``
    its cells become unknown, so the fusion takes the LiDAR's obstacle; off (1.0), the one wrong view
    keeps it traversable. Nothing else the camera named is lost."""
    import torch  # noqa: PLC0415

    from splatblox_ros.core.gsplat import GSplatConfig  # noqa: PLC0415 - core.gsplat pulls in torch

    cam, T_odom_base, T_odom_cam, frame, _ = setup
    pillar = frame.cost_of_point == 1.0
    wrong = cost_image(Frame(frame.points_odom, np.where(pillar, np.float32(0.75), frame.cost_of_point)), cam, T_odom_cam)
    unknown = cost_image(Frame(frame.points_odom, np.where(pillar, np.float32(np.nan), frame.cost_of_point)), cam, T_odom_cam)
    grids = {}
    for share in (0.5, 1.0):
        m = TraversabilityMapper(make_cost_volume("gsplat", GSplatConfig(max_iterations=0, max_unnamed_share=share)),
                                 MapperConfig(backend="gsplat"))
        first = m.update(frame.points_odom, 1_000, T_odom_base, wrong, cam, T_odom_cam).grids
        for k in range(2):
            up = m.update(frame.points_odom, 2_000 + k, T_odom_base, unknown, cam, T_odom_cam)
        grids[share] = (first, up.grids, m.volume.mapper)
    X, Y = grids[0.5][1].cost.cell_centres()
    px, py, pr = PILLAR
    r = np.hypot(X - px, Y - py)
    on = r <= pr + 0.05
    for first, _, _ in grids.values():
        c = first.cost.data[on]  # one (wrong) view: the pillar is vegetation, free at its face
        assert np.isfinite(c).mean() > 0.8 and np.nanmax(c) == pytest.approx(0.75, abs=0.01)
        assert first.esdf.sample(np.array([[px - pr - 0.1, py]]))[0] > 0.5
    last = grids[0.5][1].cost.data
    face = np.abs(r - pr) <= 0.025  # the cells of the pillar's returns (a hollow shell of points)
    assert np.isnan(last[face]).all()  # 2 of its 3 views unnamed: no evidence, the LiDAR decides there
    assert not (last[on] >= 0.6).any()  # elsewhere on it only the ground Gaussians' spread (cost 0.1)
    kept = grids[1.0][1].cost.data[on]
    assert np.isfinite(kept).mean() > 0.8 and np.nanmax(kept) == pytest.approx(0.75, abs=0.01)  # off: still vegetation
    away = (r > pr + 1.3) & grids[0.5][1].in_region  # beyond the pillar's spread (0.3 m) and its fill (1 m)
    a, b = grids[0.5][1].cost.data[away], grids[1.0][1].cost.data[away]
    assert np.isfinite(a).sum() == np.isfinite(b).sum() > 3000  # the named ground and grass the camera sees, all kept
    assert np.isclose(b, 0.75, atol=0.01).sum() > 100  # the grass among them
    np.testing.assert_array_equal(a[np.isfinite(a)], b[np.isfinite(b)])
    on_share, off_share = grids[0.5][2], grids[1.0][2]  # the same views counted; only their use differs
    assert torch.equal(on_share.map.views_unnamed, off_share.map.views_unnamed)
    assert on_share.unnamed().sum() > 100 and not off_share.unnamed().any()


def test_a_low_rock_in_the_blind_ring_is_not_freed_by_the_ground_cost_painted_on_it(setup):
    """A rock 0.22 m high that the camera calls ground (the colour backend names almost none of a grey
    rock's pixels; the few it names round the silhouette are gravel's). Seen from afar, its returns
    stand above ``raised_height``, so its cells are unknown and the LiDAR decides there. Once the robot
    is close, the rock lies in the LiDAR's near blind ring: the scans have no return on it, but the
    volume still holds its points, painted with the ground's cost. Without the volume's own returns
    among the standing evidence, those cells were freed (cost 0.1) after ``scan_memory`` scans, and
    the simulated Ghost drove into such rocks (S2 dev seeds 4, 6). The ground round it stays known."""
    cam, T_odom_base, T_odom_cam, frame, _ = setup
    rng = np.random.default_rng(3)
    rx, ry, rr, top = 2.0, -0.6, 0.3, 0.22
    ang, rad = rng.uniform(0, 2 * np.pi, 4000), rr * np.sqrt(rng.uniform(0, 1, 4000))
    dome = np.stack([rx + rad * np.cos(ang), ry + rad * np.sin(ang), top * np.sqrt(1 - (rad / rr) ** 2)], 1)
    ground = frame.points_odom[(frame.cost_of_point == np.float32(0.1))
                               & (np.hypot(frame.points_odom[:, 0] - rx, frame.points_odom[:, 1] - ry) > rr)]
    seen = Frame(np.concatenate([ground, dome]).astype(np.float32), np.full(len(ground) + len(dome), 0.1, np.float32))
    img = cost_image(seen, cam, T_odom_cam)  # ground's cost on the rock as well
    cfg = MapperConfig(backend="projected")
    trav = TraversabilityConfig()
    assert top - 0.05 > trav.raised_height  # the rock's cap stands up
    m = TraversabilityMapper(make_cost_volume("projected"), cfg, trav)
    flat = FlatGround(0.0)  # the true ground: this tests the memory, not the ground estimate (which may climb a rock)
    first = m.update(seen.points_odom, 1_000, T_odom_base, img, cam, T_odom_cam, ground=flat).grids.cost
    assert trav.lethal_threshold > 0.1  # (the ground cost frees a cell)
    X, Y = first.cell_centres()
    r = np.hypot(X - rx, Y - ry)
    cap = r < 0.5 * rr  # where the dome is higher than 0.19 m
    assert np.isnan(first.data[cap]).all()  # standing returns, no pliable evidence: the LiDAR decides
    blind = ground  # the rock inside the near ring: no beam returns from it any more
    for k in range(cfg.scan_memory + 2):
        grids = m.update(blind, 2_000 + k, T_odom_base, img, cam, T_odom_cam, ground=flat).grids
    assert np.isnan(grids.cost.data[cap]).all()
    away = (r > 1.0) & grids.in_region
    before, after = first.data[away], grids.cost.data[away]
    np.testing.assert_array_equal(np.isfinite(after), np.isfinite(before))  # no ground cell lost to the rule
    assert np.isfinite(after).sum() > 3000 and np.allclose(after[np.isfinite(after)], 0.1, atol=0.02)
