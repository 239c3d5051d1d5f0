"""Simulator sensors: LiDAR ranges against analytic distances, camera/LiDAR consistency, layout."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.transforms import apply, invert, make_transform, pose2d, rot_z
from splatblox_ros.sim import (
    CLASS_TABLE,
    OS1_DTYPE,
    GroundMap,
    Heightfield,
    LidarConfig,
    ObjectsBuilder,
    World,
    make_scenario,
)
from splatblox_ros.sim.odometry import OdometryConfig, OdometryModel

C = CLASS_TABLE


def _world(builder: ObjectsBuilder, lidar: LidarConfig | None = None, hf: Heightfield | None = None) -> World:
    bounds = (-30.0, 30.0, -30.0, 30.0)
    return World(builder.build(), hf or Heightfield(), GroundMap.filled(bounds, 0.2, C.id("dirt")), bounds, seed=3,
                 lidar=lidar or LidarConfig())


def _column_towards(cfg: LidarConfig, azimuth: float) -> int:
    az = cfg.azimuths()
    return int(np.argmin(np.abs(np.angle(np.exp(1j * (az - azimuth))))))


def test_os1_dtype_matches_convert():
    pc = pytest.importorskip("splatblox_ros.convert.pointcloud")
    assert OS1_DTYPE == pc.OS1_DTYPE


def test_lidar_range_to_cylinder_matches_analytic_distance():
    b = ObjectsBuilder()
    cx, cy, r = 6.0, 2.0, 0.4
    b.cylinder(C.id("tree_trunk"), cx, cy, -0.5, 4.0, r)
    cfg = LidarConfig(range_noise=0.02, dropout=0.0)
    w = _world(b, cfg)
    T = pose2d(0.0, 0.0, 0.0, z=1.0)
    scan = w.lidar_scan(T, 123)
    assert scan.shape == (32, 1024) and scan.dtype == OS1_DTYPE
    j = _column_towards(cfg, np.arctan2(cy, cx))
    # beams that hit the trunk straight on: horizontal distance = |c| - r, range = that / cos(el)
    el = cfg.elevations()
    dxy = np.hypot(cx, cy) - r
    z_hit = 1.0 + dxy * np.tan(el)
    rows = np.nonzero((z_hit > 0.1) & (z_hit < 3.9) & (dxy / np.cos(el) > 0))[0]
    rng_m = scan["range"][rows, j] / 1000.0
    expected = dxy / np.cos(el[rows])
    assert rows.size >= 10
    assert np.all(np.abs(rng_m - expected) < 5 * 0.02 + 0.01), np.c_[rng_m, expected]
    assert abs(np.mean(rng_m - expected)) < 0.02
    # xyz agrees with range, ring is the row
    xyz = np.stack([scan["x"], scan["y"], scan["z"]], -1)[rows, j]
    assert np.allclose(np.linalg.norm(xyz, axis=1), rng_m, atol=2e-3)
    assert np.array_equal(scan["ring"][:, 0], np.arange(32))


def test_lidar_range_to_rotated_box_face():
    b = ObjectsBuilder()
    b.box(C.id("wall"), (8.0, -3.0, 1.0), (0.2, 3.0, 1.5), yaw=0.0)
    cfg = LidarConfig(range_noise=0.0, dropout=0.0)
    w = _world(b, cfg)
    T = pose2d(0.0, 0.0, 0.0, z=0.8)
    scan = w.lidar_scan(T, 5)
    ring = int(np.argmin(np.abs(cfg.elevations())))  # the beam nearest the horizon
    j = _column_towards(cfg, np.arctan2(-2.0, 7.8))
    az = cfg.azimuths()[j]
    el = cfg.elevations()[ring]
    expected = 7.8 / (np.cos(az) * np.cos(el))  # ray meets the face x = 7.8
    assert scan["range"][ring, j] / 1000.0 == pytest.approx(expected, abs=2e-3)


def test_lidar_sees_ground_at_known_height_and_sky_is_no_return():
    cfg = LidarConfig(range_noise=0.0, dropout=0.0)
    w = _world(ObjectsBuilder(), cfg, hf=Heightfield(z0=-0.5))
    scan = w.lidar_scan(pose2d(0, 0, 0, z=1.0), 1)
    up = cfg.elevations() > 0.01
    assert np.all(scan["range"][up] == 0) and np.all(scan["x"][up] == 0)
    down = cfg.elevations() < -0.1
    z = scan["z"][down]
    assert np.allclose(z, -1.5, atol=1e-3)  # sensor frame: ground 1.5 m below


def test_pliable_volume_returns_scattered_points_and_rigid_returns_surface():
    b = ObjectsBuilder()
    b.box(C.id("tall_grass"), (6.0, 0.0, 0.5), (1.5, 3.0, 0.6))
    cfg = LidarConfig(range_noise=0.0, dropout=0.0)
    w = _world(b, cfg)
    lab = w.lidar_scan_labeled(pose2d(0, 0, 0, z=0.5), 9)
    m = lab.class_id == C.id("tall_grass")
    r = lab.points["range"][m] / 1000.0
    assert m.sum() > 100
    # hits spread into the volume (entry at 4.5 m / cos), not a single surface
    assert np.percentile(r, 90) - np.percentile(r, 10) > 0.3
    assert np.all(r >= 4.5 - 1e-3)
    # the same stamp gives the same scan, another stamp another sample
    again = w.lidar_scan(pose2d(0, 0, 0, z=0.5), 9)
    other = w.lidar_scan(pose2d(0, 0, 0, z=0.5), 10)
    assert again.tobytes() == lab.points.tobytes()
    assert other.tobytes() != again.tobytes()


@pytest.mark.parametrize("name", ["S2", "S4"])
def test_lidar_returns_project_onto_their_class_in_the_camera(name):
    robot = load_robot("ghost")
    sc = make_scenario(name, 1, robot)
    w = sc.world
    cam = robot.camera_model()
    T_odom_lidar, T_odom_cam = w.T_odom_lidar, w.T_odom_camera
    lab = w.lidar_scan_labeled(T_odom_lidar, 77)
    frame = w.render(cam, T_odom_cam, 77)
    ok = lab.points["range"] > 0
    xyz = np.stack([lab.points["x"], lab.points["y"], lab.points["z"]], -1)[ok].astype(np.float64)
    cls = lab.class_id[ok]
    # published calibration: T_camera_lidar from the robot preset
    p_cam = apply(robot.T_camera_lidar, xyz)
    uv, valid = cam.project(p_cam)
    uv, cls, p_cam = uv[valid], cls[valid], p_cam[valid]
    px = np.rint(uv).astype(int)
    depth = frame.depth[px[:, 1], px[:, 0]]
    seen = frame.class_id[px[:, 1], px[:, 0]]
    # unoccluded: the camera sees nothing nearer than the point along its pixel ray (beyond a
    # margin for volumes, whose camera surface is where the ray enters them)
    margin = np.where(C.is_pliable[cls], 3.5, 0.15)
    unocc = np.isfinite(depth) & (depth >= p_cam[:, 2] - margin)
    assert unocc.sum() > 500
    agree = np.mean(seen[unocc] == cls[unocc])
    assert agree >= 0.95, agree


def test_render_shapes_classes_and_depth():
    robot = load_robot("ghost")
    sc = make_scenario("S3", 0, robot)
    cam = robot.camera_model()
    f = sc.world.render(cam, sc.world.T_odom_camera, 5)
    assert f.rgb.shape == (480, 640, 3) and f.rgb.dtype == np.uint8
    assert f.class_id.shape == (480, 640) and f.depth.shape == (480, 640)
    present = set(np.unique(f.class_id).tolist())
    assert 0 in present and C.id("dense_bush") in present and C.id("dirt") in present
    assert np.all(np.isnan(f.depth[f.class_id == 0]))
    assert np.nanmin(f.depth) > 0
    # dense bush and grass-like pliable vegetation are both green but differ in shade
    bush = f.rgb[f.class_id == C.id("dense_bush")].astype(float)
    shrub = f.rgb[f.class_id == C.id("low_shrub")].astype(float)
    assert bush[:, 1].mean() > bush[:, 0].mean() and shrub[:, 1].mean() > shrub[:, 0].mean()
    assert shrub.mean() > bush.mean() + 30
    # deterministic per stamp
    g = sc.world.render(cam, sc.world.T_odom_camera, 5)
    assert np.array_equal(f.rgb, g.rgb)


def test_depth_matches_geometry_of_a_wall():
    b = ObjectsBuilder()
    b.box(C.id("wall"), (5.0, 0.0, 1.0), (0.1, 10.0, 3.0))
    w = _world(b)
    cam = load_robot("ghost").camera_model()
    # optical frame looking along +x: z forward = world x
    T_base_cam = load_robot("ghost").T_base_camera
    T = pose2d(0, 0, 0) @ T_base_cam
    f = w.render(cam, T, 1)
    wall = f.class_id == C.id("wall")
    assert wall.mean() > 0.3
    assert np.allclose(f.depth[wall], 4.9 - T[0, 3], atol=2e-3)
    assert np.allclose(invert(T)[:3, :3] @ np.array([1.0, 0, 0]), [0, 0, 1], atol=1e-9)


def _all_pairs(c):
    """A ``candidate_pairs`` that keeps every (tile, object) pair, with the trivial bound 0 m."""

    def all_pairs(bundle, R, origin, max_range, with_bounds=False):
        T, M = bundle.dirs.shape[0], len(c.objects)
        out = (np.repeat(np.arange(T), M), np.tile(np.arange(M), T))
        return out + (np.zeros(T * M),) if with_bounds else out

    return all_pairs


def test_culling_is_exact_against_brute_force(monkeypatch):
    """Tile/sphere culling only skips pairs that cannot hit: the scan and the frame equal those of
    a caster that intersects every ray with every object (stochastic volume hits included)."""
    robot = load_robot("ghost")
    sc = make_scenario("S2", 0, robot)
    w = sc.world
    cam = robot.camera_model().scaled(160, 120)
    scan = w.lidar_scan_labeled(w.T_odom_lidar, 42)
    frame = w.render(cam, w.T_odom_camera, 42)
    c = w.caster
    monkeypatch.setattr(c, "candidate_pairs", _all_pairs(c))
    brute = w.lidar_scan_labeled(w.T_odom_lidar, 42)
    assert brute.points.tobytes() == scan.points.tobytes() and np.array_equal(brute.obj, scan.obj)
    bf = w.render(cam, w.T_odom_camera, 42)
    assert np.array_equal(bf.class_id, frame.class_id) and np.array_equal(bf.rgb, frame.rgb)


@pytest.mark.parametrize("inside", [False, True])
def test_camera_pruning_is_exact_at_full_resolution(monkeypatch, inside):
    """The camera intersects a tile's further candidates only when their bounding spheres are
    nearer than what the tile already sees: the full 640 x 480 frame equals the brute-force one,
    also with the camera inside a shrub (the bag pushes through them), and the pruning did skip
    work (fewer pairs intersected than the culling kept)."""
    robot = load_robot("ghost")
    sc = make_scenario("S3", 0, robot)
    w = sc.world
    if inside:
        shrubs = np.nonzero(w.objects.class_id == C.id("low_shrub"))[0]
        big = shrubs[np.argmax(np.prod(w.objects.params[shrubs, 3:6], axis=1))]  # one in the opening
        x, y = w.objects.params[big, :2]
        w.place_robot(robot, float(x), float(y), 0.0)
    cam = robot.camera_model()
    T = w.T_odom_camera
    c = w.caster
    calls = []
    pair_hits = c._pair_hits
    monkeypatch.setattr(c, "_pair_hits", lambda tk, *a: calls.append(tk.size) or pair_hits(tk, *a))
    frame = w.render(cam, T, 7)
    pruned = sum(calls)
    kept = c.candidate_pairs(w.renderer._bundles.get(cam), T[:3, :3], T[:3, 3], w.renderer.cfg.max_range)[0].size
    assert 0 < pruned < kept
    if inside:  # the shrub fills the view at 0.3 m or its exit, nearer than anything else
        seen = frame.class_id == C.id("low_shrub")
        assert seen.mean() > 0.5 and np.nanmax(frame.depth[seen]) < 0.36
    monkeypatch.setattr(c, "candidate_pairs", _all_pairs(c))
    bf = w.render(cam, T, 7)
    assert np.array_equal(bf.class_id, frame.class_id) and np.array_equal(bf.depth, frame.depth, equal_nan=True)
    assert np.array_equal(bf.rgb, frame.rgb)


def test_camera_noise_has_the_configured_spread_and_changes_per_stamp():
    """Sensor noise: zero-mean, uniform with the configured standard deviation (0.012 of full
    scale: about 3 levels), fresh per stamp, and the same for the same stamp."""
    robot = load_robot("ghost")
    sc = make_scenario("S3", 0, robot)
    w = sc.world
    cam = robot.camera_model()
    T = w.T_odom_camera
    clean = w.renderer.render(cam, T, rng=None).rgb.astype(float)
    a = w.render(cam, T, 11).rgb.astype(float)
    b = w.render(cam, T, 12).rgb.astype(float)
    inner = (clean > 12) & (clean < 243)  # away from clipping
    na, nb = (a - clean)[inner], (b - clean)[inner]
    sigma = w.renderer.cfg.noise * 255.0
    assert abs(na.mean()) < 0.1 and abs(na.std() - sigma) < 0.1 * sigma
    assert np.abs(na).max() <= sigma * np.sqrt(3.0) + 1.0  # uniform: bounded by half the width
    assert abs(np.corrcoef(na, nb)[0, 1]) < 0.05  # another stamp, other noise
    assert np.array_equal(w.render(cam, T, 11).rgb, a.astype(np.uint8))


def _odometry_errors(cfg, distance_m: float, seeds: range) -> np.ndarray:
    """End-point position error [m] of the odometry after driving ``distance_m`` along a gentle S-curve."""

    out = []
    for seed in seeds:
        m = OdometryModel(cfg, seed)
        for k in range(int(distance_m / 0.08) + 1):  # 0.8 m/s at 10 Hz
            T = make_transform(rot_z(0.3 * np.sin(k / 50)), (0.08 * k, 0.3 * np.sin(k / 30), 0.0))
            E = m.update(T)
        out.append(float(np.hypot(*(E[:2, 3] - T[:2, 3]))))
    return np.asarray(out)


def test_odometry_bias_makes_the_error_grow_with_the_distance():
    assert OdometryConfig().exact and not OdometryConfig(scale_std=0.01).exact
    bias_only = OdometryConfig(scale_std=0.01)
    e20, e80 = _odometry_errors(bias_only, 20.0, range(30)), _odometry_errors(bias_only, 80.0, range(30))
    # a pure scale error: the error is proportional to the distance (4x the distance, 4x the error)
    assert np.allclose(e80 / np.maximum(e20, 1e-9), 4.0, rtol=0.1)
    assert 0.5 < np.mean(e20) / 20 * 100 < 1.2  # about 1 % (E|N(0, 1)| = 0.8)
    # the bias is drawn once per run from the seed: same seed, same bias
    assert OdometryModel(bias_only, 3).scale_error == OdometryModel(bias_only, 3).scale_error != OdometryModel(bias_only, 4).scale_error
    with pytest.raises(ValueError, match="scale_std"):
        OdometryConfig(scale_std=-0.1)
