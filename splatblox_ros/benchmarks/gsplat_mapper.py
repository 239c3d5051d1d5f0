"""GSplat mapper benchmarks (issue #6): the cost-volume ESDF stage and whole mapper updates.

Synthetic cost volume: 100k Gaussians' worth of points (8 samples each, 800k points) around a
robot, as ``GaussianMapper.sample_points(1.0)`` would give them: ground, tree trunks, grass
patches, canopy, spread over 12 m x 12 m so part of it falls outside the front region.
"""

from __future__ import annotations

import math

import numpy as np

from splatblox_ros.benchmarks import benchmark
from splatblox_ros.benchmarks.gsplat import UNIT_REFERENCE, machine_unit

N_GAUSSIANS = 100_000
SAMPLES = 8
FIXED_WORK_BUDGET_S = 3600.0  # [s] update_budget_s of the fixed-work row: the longest GSplatConfig allows


def _volume(seed: int = 0, n: int = N_GAUSSIANS * SAMPLES):
    """(xyz [n, 3] float32 odom, cost [n], opacity [n]) of a vegetation scene around the origin."""
    rng = np.random.default_rng(seed)
    k_ground, k_trunk, k_grass = int(0.6 * n), int(0.1 * n), int(0.25 * n)
    k_canopy = n - k_ground - k_trunk - k_grass
    ground = np.stack([rng.uniform(-6, 6, k_ground), rng.uniform(-6, 6, k_ground), rng.normal(0, 0.02, k_ground)], 1)
    centres = rng.uniform(-5, 5, (12, 2))
    which = rng.integers(0, 12, k_trunk)
    a, r = rng.uniform(0, 2 * np.pi, k_trunk), 0.15 + rng.normal(0, 0.01, k_trunk)
    trunk = np.stack([centres[which, 0] + r * np.cos(a), centres[which, 1] + r * np.sin(a), rng.uniform(0, 2, k_trunk)], 1)
    patches = rng.uniform(-5, 5, (8, 2))
    which = rng.integers(0, 8, k_grass)
    grass = np.stack([patches[which, 0] + rng.normal(0, 0.6, k_grass), patches[which, 1] + rng.normal(0, 0.6, k_grass),
                      rng.uniform(0, 0.8, k_grass)], 1)
    canopy = np.stack([rng.uniform(-6, 6, k_canopy), rng.uniform(-6, 6, k_canopy), rng.uniform(2.5, 4, k_canopy)], 1)
    xyz = np.concatenate([ground, trunk, grass, canopy]).astype(np.float32)
    cost = np.concatenate([np.full(k_ground, 0.1), np.full(k_trunk, 1.0), np.full(k_grass, 0.55),
                           np.full(k_canopy, 1.0)]).astype(np.float32)
    opacity = rng.uniform(0.3, 1.0, n).astype(np.float32)
    return xyz, cost, opacity


@benchmark("gsplat_mapper.grid_esdf_800k_points",
           reference="scipy.ndimage.distance_transform_edt on the same front grid's lethal mask", target_ms=100.0, repeats=10)
def _grid_esdf():
    from scipy import ndimage

    from splatblox_ros.core.transforms import pose2d
    from splatblox_ros.core.traversability import FlatGround, TraversabilityConfig, cost_volume_esdf

    xyz, cost, opacity = _volume()
    T = pose2d(0.2, -0.1, 0.5)
    cfg = TraversabilityConfig()
    ground = FlatGround(0.0)
    lethal = np.nan_to_num(cost_volume_esdf(xyz, cost, opacity, T, ground, cfg).cost.data) >= cfg.lethal_threshold
    return (lambda: cost_volume_esdf(xyz, cost, opacity, T, ground, cfg)), (lambda: ndimage.distance_transform_edt(~lethal))


@benchmark("gsplat_mapper.ground_estimate_os1_scan",
           reference="one np.percentile of the scan's z", target_ms=30.0, repeats=10)
def _ground():
    from splatblox_ros.core.transforms import pose2d
    from splatblox_ros.core.traversability.pipeline import MapperConfig, TraversabilityMapper
    from splatblox_ros.core.traversability.volume import ProjectedVolume

    rng = np.random.default_rng(1)
    n = 32 * 1024
    scan = np.stack([rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), rng.normal(0, 0.03, n)], 1).astype(np.float32)
    m = TraversabilityMapper(ProjectedVolume(), MapperConfig(backend="projected"))
    T = pose2d(0.0, 0.0, 0.3)
    return (lambda: m.estimate_ground(scan, T)), (lambda: np.percentile(scan[:, 2], 2))


@benchmark("gsplat_mapper.update_projected_backend",
           reference="the grid + ESDF stage alone on the same points", target_ms=500.0, repeats=8)
def _update_projected():
    from splatblox_ros.core.robot import load_robot
    from splatblox_ros.core.transforms import pose2d
    from splatblox_ros.core.traversability import FlatGround, cost_volume_esdf
    from splatblox_ros.core.traversability.pipeline import MapperConfig, TraversabilityMapper
    from splatblox_ros.core.traversability.volume import ProjectedVolume

    robot = load_robot("ghost")
    cam = robot.camera_model()
    T_odom_base = pose2d(0.0, 0.0, 0.0, z=0.5)
    T_odom_cam = T_odom_base @ robot.T_base_camera
    xyz, cost, _ = _volume(n=32 * 1024 * 4)
    scan = xyz[: 32 * 1024]
    img = np.full((cam.height, cam.width), 0.2, dtype=np.float32)
    m = TraversabilityMapper(ProjectedVolume(), MapperConfig(backend="projected"))
    for k in range(4):  # a map of a few scans first
        m.update(xyz[k * 32 * 1024:(k + 1) * 32 * 1024], k, T_odom_base, img, cam, T_odom_cam)
    pts, c, o = m.volume.sample_points(1.0)
    ground = FlatGround(0.0)
    return (lambda: m.update(scan, 10, T_odom_base, img, cam, T_odom_cam)), (
        lambda: cost_volume_esdf(pts, c, o, T_odom_base, ground, m.trav))


# --------------------------------------------------------------------------------------------
# Whole updates on the simulated S4 scene with a 100k-Gaussian map (the paper's budget).

_S4_CACHE: dict = {}


def _s4_frames(n_frames: int = 16):
    """Simulated S4 frames at poses around the start: (points_odom, cost image, T_odom_base, T_odom_cam)."""
    if "frames" in _S4_CACHE:
        return _S4_CACHE["frames"], _S4_CACHE["camera"]
    from splatblox_ros.core.robot import load_robot
    from splatblox_ros.core.transforms import apply
    from splatblox_ros.sim import CLASS_TABLE, SKY_ID
    from splatblox_ros.sim.scenarios import make_scenario

    robot = load_robot("ghost")
    sc = make_scenario("S4", 0, robot)
    w, cam = sc.world, robot.camera_model()
    x0, y0, _ = sc.start
    rng = np.random.default_rng(0)
    frames = []
    for k in range(n_frames):
        w.place_robot(robot, x0 + 0.25 * k, y0 + rng.uniform(-1.0, 1.0), rng.uniform(-0.6, 0.6))
        scan = w.lidar_scan(w.T_odom_lidar, k * 100_000_000)
        pts = np.stack([scan["x"], scan["y"], scan["z"]], -1).reshape(-1, 3)
        pts = apply(w.T_odom_lidar, pts[np.isfinite(pts).all(axis=1)]).astype(np.float32)
        fr = w.render(cam, w.T_odom_camera, k * 100_000_000)
        cost = CLASS_TABLE.cost[fr.class_id].astype(np.float32)
        cost[fr.class_id == SKY_ID] = np.nan
        frames.append((pts, cost, w.T_odom_base.copy(), w.T_odom_camera.copy()))
    _S4_CACHE["frames"], _S4_CACHE["camera"] = frames, cam
    return frames, cam


def _s4_mapper(shipped: bool = False):
    """A TraversabilityMapper on the gsplat backend whose map holds 100k Gaussians (built once per
    process and setting). ``shipped``: the gsplat_mapper node's shipped YAML (config/gsplat_mapper.yaml:
    mapper, gsplat, traversability, ground; its ``max_iterations`` within its ``update_budget_s``),
    else issue #22's fixed work (:func:`_pin_full_views`): one optimisation iteration per update whose
    keyframes each render their full view at the node's default render size (GSplatConfig's
    160 x 120, as config/gsplat_mapper.yaml), whatever the machine's speed; both with a finer spawn
    voxel so a few frames fill the 100k budget."""
    key = "mapper_shipped" if shipped else "mapper"
    if key in _S4_CACHE:
        return _S4_CACHE[key]
    from dataclasses import replace

    from splatblox_ros.core.gsplat import GSplatConfig
    from splatblox_ros.core.traversability.pipeline import MapperConfig, TraversabilityMapper
    from splatblox_ros.core.traversability.volume import make_cost_volume

    frames, cam = _s4_frames()
    if shipped:
        from splatblox_ros.navbench.shipped import load_shipped

        sh = load_shipped()
        gs = replace(sh.gsplat, max_gaussians=N_GAUSSIANS, spawn_resolution=0.03)
        m = TraversabilityMapper(make_cost_volume("gsplat", gs), replace(sh.mapper, backend="gsplat"), sh.traversability,
                                 sh.ground)
    else:
        # The node's render size and keyframes per iteration (GSplatConfig defaults), one iteration,
        # the budget the longest the config allows: the windows are pinned (_pin_full_views), not timed.
        gs = GSplatConfig(max_gaussians=N_GAUSSIANS, spawn_resolution=0.03, update_budget_s=FIXED_WORK_BUDGET_S,
                          max_iterations=1)
        m = TraversabilityMapper(make_cost_volume("gsplat", gs), MapperConfig(backend="gsplat"))
    k = 0
    while m.volume.size < N_GAUSSIANS and k < 6 * len(frames):
        pts, cost, T_base, T_cam = frames[k % len(frames)]
        m.volume.integrate(pts + np.float32(0.013 * (k // len(frames))), k, cost, cam, T_cam)  # shift: new voxels
        k += 1
    if not shipped:
        _pin_full_views(m)
    _S4_CACHE[key] = m
    return m


def _pin_full_views(m) -> None:
    """Make every later ``m.update`` of the one-iteration mapper ``m`` render the full view of each
    keyframe of its iteration, whatever the wall time, so the row times fixed work.

    ``GaussianMapper.optimise`` sizes each keyframe's window from its cost model (the time left of
    ``update_budget_s`` at the rates it has timed) and the model's extrapolation guard (at most
    ``PAIRS_GROWTH`` times the most pairs a timed render had); the mapper's first iteration is a
    probe window. Here the budget is ``FIXED_WORK_BUDGET_S`` (the config's longest), the guard is
    lifted (``cost_model.max_pairs`` infinite) and the probe runs now (one optimise call on the
    map, before the row times anything), so the plan of every timed iteration is the full view of
    the newest keyframe and of ``keyframes_per_iteration - 1`` random older ones. :func:`_update_100k`
    checks that each timed update did exactly that."""
    gsm = m.volume.mapper
    gsm.cost_model.max_pairs = math.inf
    stats = gsm.optimise()
    if stats.iterations != 1:
        raise RuntimeError(f"the probe iteration did not run ({stats.stop})")


def _check_fixed_work(m) -> None:
    """Raise unless the latest update of ``m`` ran one iteration of full views (``_pin_full_views``)."""
    st, cfg = m.volume.last_optimise, m.volume.cfg
    views = min(cfg.keyframes_per_iteration, len(m.volume.mapper.keyframes))
    if st.iterations != 1 or st.full_views != views or st.pixels > views * cfg.render_width * cfg.render_height:
        raise RuntimeError(f"not the fixed work: {st.iterations} iterations, {st.full_views} of {views} full views "
                           f"({st.pixels} px, stop {st.stop!r})")


def _next_frame():
    frames, cam = _s4_frames()
    i = _S4_CACHE.get("i", 0)
    _S4_CACHE["i"] = i + 1
    return frames[i % len(frames)], cam


@benchmark("gsplat_mapper.update_100k_gaussians", reference=UNIT_REFERENCE, target_ms=500.0, repeats=9, warmup=1)
def _update_100k():
    """Issue #22's figure, fixed work: one whole ``TraversabilityMapper.update`` (gsplat backend) of a
    simulated S4 frame on a 100k-Gaussian map: spawn (the scan and its 640 x 480 cost image), one
    keyframe optimisation iteration that renders the full 160 x 120 view (the node's default render
    size) of the newest keyframe and of one random older one (``keyframes_per_iteration`` 2, the
    default), with their work tables, loss, backward and one Adam step, then sampling (8 points per
    Gaussian), the ground estimate and the grid + ESDF. The windows do not depend on wall time
    (``_pin_full_views``; each update is checked), so the time in machine units measures the code;
    the node's shipped update (windows within its 0.2 s budget) is ``update_100k_gaussians_shipped``."""
    m = _s4_mapper()

    def run():
        (pts, cost, T_base, T_cam), cam = _next_frame()
        out = m.update(pts, 0, T_base, cost, cam, T_cam)
        _check_fixed_work(m)
        return out

    return run, machine_unit()


def _grid_esdf_stage(m, fraction: float):
    """The grid + ESDF stage of mapper ``m`` alone, as a callable, on its own samples of the map
    (``fraction``) and the ground of the next S4 frame."""
    from splatblox_ros.core.traversability import cost_volume_esdf

    (pts, _, T_base, _), _ = _next_frame()
    xyz, c, o = m.volume.sample_points(fraction)
    ground = m.estimate_ground(pts, T_base)
    return lambda: cost_volume_esdf(xyz, c, o, T_base, ground, m.trav)


@benchmark("gsplat_mapper.update_100k_gaussians_shipped",
           reference="the grid + ESDF stage alone (cost_volume_esdf on the same sampled points)", target_ms=500.0,
           repeats=5, warmup=1)
def _update_100k_shipped():
    """Issue #16's figure: the node's whole update on 100k Gaussians with the shipped optimisation
    (config/gsplat_mapper.yaml: up to ``gsplat.max_iterations`` within ``gsplat.update_budget_s``)."""
    m = _s4_mapper(shipped=True)

    def run():
        (pts, cost, T_base, T_cam), cam = _next_frame()
        return m.update(pts, 0, T_base, cost, cam, T_cam)

    return run, _grid_esdf_stage(m, m.cfg.sample_fraction)


@benchmark("gsplat_mapper.grid_esdf_100k_gaussians",
           reference="scipy.ndimage.distance_transform_edt on the same front grid's lethal mask", target_ms=100.0,
           repeats=10)
def _grid_esdf_100k():
    from scipy import ndimage

    m = _s4_mapper()
    stage = _grid_esdf_stage(m, 1.0)
    lethal = np.nan_to_num(stage().cost.data) >= m.trav.lethal_threshold
    return stage, (lambda: ndimage.distance_transform_edt(~lethal))
