"""Offline measurement of the GSplat cost grid under segmentation noise (issue #16).

    python -m splatblox_ros.benchmarks.gsplat_noise [--scenarios S1 S3] [--seeds 0] [--frames 16] [--iterations 10]

Simulator drives (the scenario's start, along its waypoints, a pose every ``--step`` m with a
stamp every 0.2 s, one OS1 scan and one camera frame per pose, true poses) go through the 'ours'
pipeline as the benchmark builds it (``navbench.methods.SplatbloxMethod``: the shipped YAML, the
colour segmentation backend, the corruption applied to its classes) into one front-region cost
grid per update. Each corruption (clean, flips 10 / 30 / 50 %, persistent blobs, 4 px boundary
blur) feeds the same frames, and the same corrupted cost images, to four mappers: estimator
"mean" (before issue #16) or "votes", each with the optimisation off (0 iterations) or on
(``--iterations`` per update, no time budget, so the result does not depend on the load).

Scored against the simulator's ground truth on every update's front grid after the first
``--warmup`` updates, over the cells the grid observed (cost not NaN): **rigid recall** (rigid
cells with cost >= the lethal threshold), **pliable free** (pliable-vegetation cells below it),
**free free** (plain ground cells below it), and the mean absolute cost error per class against
``World.cost_grid``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

VARIANTS = (("mean", False), ("mean", True), ("votes", False), ("votes", True))
CORRUPTIONS = {
    "clean": {},
    "flip 10%": {"flip_fraction": 0.1},
    "flip 30%": {"flip_fraction": 0.3},
    "flip 50%": {"flip_fraction": 0.5},
    "blobs 4 x 0.5 m": {"blob_count": 4},
    "blur 4 px": {"blur_px": 4},
}
STAMP0_NS = 100_000_000_000
FRAME_NS = 200_000_000


def _path_poses(waypoints: np.ndarray, start, step: float, n: int) -> list[tuple[float, float, float]]:
    """``n`` poses (x, y, yaw) every ``step`` m along the polyline start -> waypoints."""
    pts = np.vstack([np.asarray(start[:2], float)[None], np.asarray(waypoints, float).reshape(-1, 2)])
    seg = np.diff(pts, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(length)])
    out = []
    for k in range(n):
        s = min(k * step, cum[-1] - 1e-6)
        i = int(np.searchsorted(cum, s, side="right") - 1)
        f = (s - cum[i]) / max(length[i], 1e-9)
        x, y = pts[i] + f * seg[i]
        out.append((float(x), float(y), float(np.arctan2(seg[i, 1], seg[i, 0]))))
    return out


def _sensor_frames(scenario: str, seed: int, robot, camera, step: float, n: int):
    """[(stamp_ns, points_odom [N, 3] float32, T_odom_base, T_odom_cam, rgb)] of a drive, and the world."""
    from splatblox_ros.sim import make_scenario

    sc = make_scenario(scenario, seed=seed, robot=robot)
    world = sc.world
    frames = []
    for k, (x, y, yaw) in enumerate(_path_poses(sc.waypoints, sc.start, step, n)):
        stamp = STAMP0_NS + k * FRAME_NS
        world.place_robot(robot, x, y, yaw)
        T_ol = world.T_odom_lidar
        scan = world.lidar_scan(T_ol, stamp)
        ok = scan["range"].reshape(-1) > 0
        p = np.stack([scan["x"], scan["y"], scan["z"]], axis=-1).reshape(-1, 3)[ok].astype(np.float64)
        pts = (p @ T_ol[:3, :3].T + T_ol[:3, 3]).astype(np.float32)
        T_oc = world.T_odom_camera
        frames.append((stamp, pts, world.T_odom_base.copy(), T_oc.copy(), world.render(camera, T_oc, stamp).rgb))
    return frames, world


def _score(grid, world, lethal: float, acc: dict) -> None:
    """Add one front cost grid's cells to ``acc`` (per class: observed, below / above lethal, abs error)."""
    from splatblox_ros.sim import PLIABLE, RIGID

    res = grid.resolution
    rows, cols = grid.shape
    x0, y0 = grid.origin[0] - res / 2, grid.origin[1] - res / 2
    bounds = (x0, x0 + (cols - 0.5) * res, y0, y0 + (rows - 0.5) * res)
    truth = world.traversability_grid(res, bounds).data
    gt_cost = world.cost_grid(res, bounds).data
    cost = grid.data
    seen = np.isfinite(cost)
    for name, sel in (("rigid", truth == RIGID), ("pliable", truth == PLIABLE), ("free", (truth != RIGID) & (truth != PLIABLE))):
        m = seen & sel
        a = acc.setdefault(name, [0, 0, 0.0])
        a[0] += int(m.sum())
        a[1] += int((cost[m] >= lethal).sum())
        a[2] += float(np.abs(cost[m] - gt_cost[m]).sum())


def run(scenarios=("S1", "S3"), seeds=(0,), frames: int = 16, step: float = 0.4, iterations: int = 10, warmup: int = 3,
        corruptions=tuple(CORRUPTIONS), render: tuple[int, int] | None = None, median_px: int | None = None,
        variants=VARIANTS, log=print) -> dict:
    """``{(corruption, estimator, optimised): {class: [observed cells, lethal cells, abs error sum]}}``."""
    import torch

    from splatblox_ros.core.robot import load_robot
    from splatblox_ros.core.traversability.pipeline import TraversabilityMapper
    from splatblox_ros.core.traversability.volume import make_cost_volume
    from splatblox_ros.navbench.config import BenchConfig, CorruptionConfig
    from splatblox_ros.navbench.methods import SplatbloxMethod

    torch.set_num_threads(1)
    robot = load_robot("ghost")
    results: dict = {}
    for scenario in scenarios:
        for seed in seeds:
            for corr_name in corruptions:
                cfg = BenchConfig()
                cfg = replace(cfg, method=replace(cfg.method, corruption=CorruptionConfig(seed=seed, **CORRUPTIONS[corr_name])))
                method = SplatbloxMethod(robot, cfg)  # the benchmark's 'ours' pipeline: segmenter, corruption, shipped YAML
                sh = method.shipped
                t0 = time.perf_counter()
                data, world = _sensor_frames(scenario, seed, robot, method.camera, step, frames)
                costs = [method._segment(rgb, stamp, T_oc, T_ob) for stamp, _, T_ob, T_oc, rgb in data]
                t_sense = time.perf_counter() - t0
                mapper_cfg = sh.mapper if median_px is None else replace(sh.mapper, cost_median_px=median_px)
                for estimator, optimised in variants:
                    gs = replace(method.gsplat_cfg, cost_estimator=estimator, max_iterations=iterations if optimised else 0,
                                 update_budget_s=3600.0, num_threads=1, seed=seed)
                    if render:
                        gs = replace(gs, render_width=render[0], render_height=render[1])
                    mapper = TraversabilityMapper(make_cost_volume(sh.mapper.backend, gs), mapper_cfg, method.mapper.trav,
                                                  sh.ground)
                    acc = results.setdefault((corr_name, estimator, optimised), {})
                    one: dict = {}
                    t1 = time.perf_counter()
                    for k, ((stamp, pts, T_ob, T_oc, _), cost) in enumerate(zip(data, costs)):
                        up = mapper.update(pts, stamp, T_ob, cost, method.camera, T_oc)
                        if k >= warmup:
                            _score(up.grids.cost, world, method.mapper.trav.lethal_threshold, one)
                    for name, a in one.items():
                        b = acc.setdefault(name, [0, 0, 0.0])
                        for i in range(3):
                            b[i] += a[i]
                    log(f"{scenario} seed {seed} {corr_name:16s} {estimator:5s} opt {'on ' if optimised else 'off'}: "
                        f"{time.perf_counter() - t1:.1f} s (sensors {t_sense:.1f} s) {one}")
    return results


def table(results: dict) -> str:
    """Markdown table of ``run``'s results."""
    lines = ["| corruption | estimator | optimisation | rigid recall | pliable free | free free | MAE rigid / pliable / free | cells r / p / f |",
             "|---|---|---|---|---|---|---|---|"]
    for (corr, est, opt), acc in results.items():
        r, p, f = (acc.get(k, [0, 0, 0.0]) for k in ("rigid", "pliable", "free"))

        def pct(a, lethal: bool) -> str:
            if a[0] == 0:
                return "-"
            v = a[1] / a[0] if lethal else 1.0 - a[1] / a[0]
            return f"{100 * v:.1f} %"

        mae = " / ".join(f"{a[2] / a[0]:.3f}" if a[0] else "-" for a in (r, p, f))
        lines.append(f"| {corr} | {est} | {'on' if opt else 'off'} | {pct(r, True)} | {pct(p, False)} | {pct(f, False)} | "
                     f"{mae} | {r[0]} / {p[0]} / {f[0]} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", nargs="+", default=["S1", "S3"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--frames", type=int, default=16, help="poses per drive")
    ap.add_argument("--step", type=float, default=0.4, help="[m] between poses")
    ap.add_argument("--iterations", type=int, default=10, help="optimisation iterations per update when on")
    ap.add_argument("--warmup", type=int, default=3, help="updates not scored at the start of a drive")
    ap.add_argument("--corruptions", nargs="+", default=list(CORRUPTIONS), choices=list(CORRUPTIONS))
    ap.add_argument("--render", nargs=2, type=int, metavar=("W", "H"), default=None,
                    help="render / keyframe size [px] instead of the shipped gsplat.render_width x height")
    ap.add_argument("--median", type=int, default=None, metavar="PX",
                    help="mapper.cost_median_px instead of the shipped one (the cost image's median filter)")
    ap.add_argument("--variants", nargs="+", default=None, metavar="EST:OPT",
                    help="e.g. mean:off votes:on (default: all four)")
    a = ap.parse_args(argv)
    variants = VARIANTS if not a.variants else tuple((v.split(":")[0], v.split(":")[1] == "on") for v in a.variants)
    t0 = time.perf_counter()
    res = run(a.scenarios, a.seeds, a.frames, a.step, a.iterations, a.warmup, a.corruptions,
              tuple(a.render) if a.render else None, a.median, variants, log=lambda m: print(m, flush=True))
    print(table(res))
    print(f"\n{a.scenarios} seeds {a.seeds}, {a.frames} poses every {a.step} m, {a.iterations} iterations when on; "
          f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
