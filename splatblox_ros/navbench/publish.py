"""Write a benchmark run's outputs: report.md, results.json, figures; optionally the docs/ copy."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np

from splatblox_ros.core.robot import load_robot
from splatblox_ros.navbench.config import DEV_SEEDS, LONG_RANGE, METHODS, SHORT_RANGE, TEST_SEEDS, TEST_SEEDS_LONG
from splatblox_ros.navbench.metrics import TrialResult
from splatblox_ros.navbench.report import (
    NOT_AVAILABLE,
    ablation_figure,
    ordering_violations,
    outcome_list,
    paper_table,
    summaries,
    trajectory_figure,
    variant_table,
    write_json,
)
from splatblox_ros.navbench.shipped import load_shipped
from splatblox_ros.sim.scenarios import make_scenario

SEGMENTATION_NOTE = """\
**Read this first: what the segmentation is.** "Ours" segments the camera with the shipped weight-free
`color` backend (CLIPSeg weights are not available here). Its rules were tuned on the simulator's
own palette (`config/segmentation.yaml`, `sim/classes.py`: in the simulator the hue carries the class),
so on clean frames it is close to an oracle segmentation. The clean rows therefore show what the
mapping and planning do with a near-perfect segmentation; **the corrupted-segmentation rows (robustness
table) are the ones to read for a real camera.**
"""

MODEL_NOTES = """\
How the simulation models the real system (docs/navbench.md has the details):

- **One configuration**: every method runs the shipped node settings, read from {files}
  (`navbench/shipped.py`); the benchmark adds only what the scenario dictates: the robot preset
  ({robot}: footprint, limits, camera and LiDAR extrinsics) and the sensor rates.
- Sensors: LiDAR (OS1-32) {cols} columns at {lidar} Hz, camera {cw} x {ch} px at {camera} Hz{reduced};
  GSplat keyframes rendered at the shipped {rw} x {rh} px.
- Odometry (LIO-SAM stand-in, the same error for every method): {odom}. The goal is reached as the
  odometry places the robot; collisions and freezes are judged on the true pose.
- GSplat keyframe optimisation: {opt}.
- Closed loop in simulated time: physics and the controllers at {control} Hz. Every mapping stage runs at
  the rate it achieves: it takes the newest input when free and its output appears after its latency
  ({latency}): LiDAR ESDF {l_esdf:.0f} ms, fusion {l_fus:.0f} ms, segmentation + GSplat {l_gs:.0f} ms =
  1 / 2.09 Hz (the paper's whole-system rate).
- Same MPPI follower (shipped `mppi_follower.yaml`, batch {batch}) and the same {infl} m inflation for the
  LiDAR-only baseline and both "ours" variants; DWA is the classic laser-scan baseline (navbench/dwa.py).
- Seeds: {seeds}.
- {na}
"""


def model_notes(cfg, seeds: list[int]) -> str:
    """The "how it is modelled" paragraph for a run with ``cfg`` over ``seeds``."""

    t, m, od = cfg.timing, cfg.method, cfg.odometry
    sh = load_shipped(m.config_dir)
    robot = load_robot(cfg.robot)
    cam = robot.camera_model()
    cols = t.lidar_columns or int(robot.lidar.get("columns", 1024))
    cw, ch = (t.camera_width, t.camera_height) if t.camera_width else (cam.width, cam.height)
    reduced = (" - **reduced** below the preset's (`--reduced-sensors`)" if t.reduced_sensors else " (the robot preset's)")
    if od.exact:
        odom = "exact (`--exact-odometry`)"
    else:
        odom = (f"per-run scale error std {100 * od.scale_std:.1f} %, heading bias std {od.yaw_bias_std * 1e3:.2f} mrad/m, "
                f"random walk {od.drift_xy:g} m/sqrt(m) and {od.drift_yaw:g} rad/sqrt(m), per-pose noise {od.noise_xy:g} m "
                f"and {od.noise_yaw:g} rad (about 0.5 % of the distance after 20 m, 1 % after 100 m)")
    gs = sh.gsplat
    if m.gsplat_budget == "iterations":
        opt = (f"on, the shipped {gs.max_iterations} iterations x {gs.keyframes_per_iteration} keyframes per update, "
               f"every update (`--gsplat-budget iterations`: the shipped wall-clock budget of {gs.update_budget_s:g} s is "
               "not applied, so trials are deterministic)")
    else:
        opt = (f"on, at the node's defaults: at most {gs.max_iterations} iterations x {gs.keyframes_per_iteration} "
               f"keyframes within the shipped wall-clock budget of {gs.update_budget_s:g} s per update, on this machine "
               "(so a trial is not bit-for-bit deterministic; the cost table gives the iterations an update ran)")
    ids = sorted(set(seeds))
    in_test = set(ids) <= set(TEST_SEEDS) | set(TEST_SEEDS_LONG)
    in_dev = set(ids) <= set(DEV_SEEDS)
    if not ids:
        seed_text = "none"
    elif len(ids) > 2 and ids == list(range(ids[0], ids[-1] + 1)):
        seed_text = f"{ids[0]}-{ids[-1]}"
    else:
        seed_text = ", ".join(map(str, ids))
    seed_text += (" (the held-out test range, fixed in advance in docs/navbench.md)" if in_test else
                  " (the **development** range the settings were tuned on)" if in_dev else " (chosen on the command line)")
    return MODEL_NOTES.format(
        files=", ".join(f"`config/{Path(f).name}`" if not m.config_dir else f"`{f}` (**not the package's config/**)"
                        for f in sh.files), robot=cfg.robot, cols=cols, lidar=t.lidar_rate_hz,
        cw=cw, ch=ch, camera=t.camera_rate_hz, reduced=reduced, rw=gs.render_width, rh=gs.render_height, odom=odom, opt=opt,
        control=t.control_rate_hz, latency="measured wall time" if t.measured_latency else "fixed",
        l_esdf=1e3 * t.lidar_esdf_latency_s, l_fus=1e3 * t.fusion_latency_s, l_gs=1e3 * t.gsplat_latency_s,
        batch=sh.mppi.batch_size, infl=sh.fusion_inflation[0], seeds=seed_text, na=NOT_AVAILABLE)


def _cfg_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def _timing_table(results: list[TrialResult]) -> str:
    """One row per method and variant (an ablation or robustness run has only variant rows), over the
    short-range and T1 trials (a long-range trial is of another length)."""
    lines = ["| method | variant | trials | mean wall per trial (s) | mean simulated per trial (s) | simulated / wall | "
             "GSplat iterations per update | stage medians (ms wall) |",
             "|---|---|---:|---:|---:|---:|---:|---|"]
    groups: dict[tuple[str, str], list[TrialResult]] = {}
    for r in results:
        if r.scenario not in LONG_RANGE and r.wall_s > 0:
            groups.setdefault((r.method, r.variant), []).append(r)
    rank = {m: i for i, m in enumerate(METHODS)}  # Table I's order, then any other method ("ours")
    for (m, variant), rs in sorted(groups.items(), key=lambda kv: rank.get(kv[0][0], len(METHODS))):
        wall = float(np.mean([r.wall_s for r in rs]))
        sim = float(np.mean([r.time_s for r in rs]))
        stages = {}
        for r in rs:
            for k, v in r.stage_ms.items():
                stages.setdefault(k, []).append(v)
        st = ", ".join(f"{k} {np.median(v):.0f}" for k, v in stages.items())
        its = [r.stage_runs["gsplat_iterations_mean"] for r in rs if "gsplat_iterations_mean" in r.stage_runs]
        it = f"{np.mean(its):.1f}" if its else "-"
        lines.append(f"| {m} | {variant or '-'} | {len(rs)} | {wall:.1f} | {sim:.1f} | {sim / wall:.2f} | {it} | {st} |")
    return "\n".join(lines)


def write_outputs(out: Path, pairs, meta: dict, figures: bool = True, docs: bool = False) -> list[str]:
    """Write everything; returns the ordering violations of the short and long tables."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = [r for _, r in pairs]
    by_table: dict[str, list[TrialResult]] = {}
    for job, r in pairs:
        by_table.setdefault(job.table, []).append(r)
    sums = {t: summaries(rs) for t, rs in by_table.items()}
    notes = model_notes(meta["config"], [r.seed for r in results])
    md = ["# Closed-loop navigation benchmark (issues #9, #18)", "",
          f"Regenerate everything on this page (tables, figures, docs/benchmark.json) with:\n\n    {meta['command']}\n",
          f"- commit: `{meta['commit']}`", f"- date: {meta['date']}",
          f"- robot: {meta['robot']}; {len(results)} trials in {meta['wall_s'] / 60:.1f} min wall with {meta['jobs']} "
          "worker process(es) on a 2-core machine shared with other jobs (wall times are noisy)", "",
          SEGMENTATION_NOTE, notes]
    violations: list[str] = []
    fig_dir = out / "figures"
    if "short" in sums:
        md += ["## Table I: short range (S1-S4)", "", paper_table(sums["short"], [s for s in SHORT_RANGE if any(x.scenario == s for x in sums["short"])],
                                                                  [x for x in METHODS if any(s.method == x for s in sums["short"])]), ""]
        violations += ordering_violations(sums["short"], list(SHORT_RANGE))
    if "long" in sums:
        md += ["## Table II: long range (L1-L2, 100 m, waypoints every 25 m)", "",
               paper_table(sums["long"], [s for s in LONG_RANGE if any(x.scenario == s for x in sums["long"])],
                           [x for x in METHODS if any(s.method == x for s in sums["long"])]), ""]
        violations += ordering_violations(sums["long"], list(LONG_RANGE))
    md += ["## Acceptance ordering", "", "ours_all at least as good as both baselines (SR, then FR) in every scenario: " +
           ("holds." if not violations else "**violated**:\n\n" + "\n".join(f"- {v}" for v in violations)), ""]
    if "thin" in sums:
        md += ["## T1: thin rigid structures among grass (stakes, a wire fence with a gap)", "",
               "A post-and-rail fence (4 cm rails) inside a wall-to-wall grass band, open at one gap off the straight line, "
               "and thin stakes (5-8 cm): the rails fall between the LiDAR's rings at range; the camera sees them. The sample-fraction ablation runs here with `--tables fraction --scenarios T1`.", "",
               paper_table(sums["thin"], ["T1"], [x for x in METHODS if any(s.method == x for s in sums["thin"])]), ""]
        violations += ordering_violations(sums["thin"], ["T1"])
    if "fraction" in sums or "depth" in sums or "optimisation" in sums:
        md += ["## Ablations", ""]
        if "fraction" in sums:
            md += [variant_table(sums["fraction"], "sample fraction"), ""]
        if "depth" in sums:
            md += [variant_table(sums["depth"], "front grid depth"), ""]
        if figures and "fraction" in sums and "depth" in sums:
            fig_dir.mkdir(exist_ok=True)
            ablation_figure(fig_dir / "ablations.png", sums["fraction"], sums["depth"])
            md += ["![ablations](figures/ablations.png)", ""]
        if "optimisation" in sums:
            clean = [s for s in sums.get("short", []) if s.method == "ours_all"]
            md += ["GSplat keyframe optimisation off (the shipped method optimises; rows without a variant are "
                   "Table I's ours_all):", "", variant_table(clean + sums["optimisation"], "optimisation"), ""]
    if "robustness" in sums:
        clean = [s for s in sums.get("short", []) if s.method == "ours_all"]
        md += ["## Segmentation robustness (ours_all, corrupted segmentation)", "",
               variant_table(clean + sums["robustness"], "segmentation"), ""]
    md += ["## Cost of a trial", "", "Wall time of one short-range trial and the simulated-to-wall time ratio (one process, shared CPU):", "",
           _timing_table(results), ""]
    if figures:
        fig_dir.mkdir(exist_ok=True)
        robot = load_robot(meta["robot"])
        md += ["## Trajectories (first seed of each scenario)", ""]
        for table in ("short", "long", "thin"):
            rs = [r for r in by_table.get(table, []) if not r.variant]
            for sc in dict.fromkeys(r.scenario for r in rs):
                seed = min(r.seed for r in rs if r.scenario == sc)
                sel = [r for r in rs if r.scenario == sc and r.seed == seed]
                trajectory_figure(fig_dir / f"trajectories_{sc}.png", make_scenario(sc, seed, robot), sel)
                md += [f"![{sc}](figures/trajectories_{sc}.png)", ""]
    md += ["## Failed trials", "", outcome_list(results), ""]
    text = "\n".join(md)
    (out / "report.md").write_text(text)
    meta_json = {k: (v if k != "config" else _cfg_dict(v)) for k, v in meta.items()}
    write_json(out / "results.json", sums, meta_json, results)
    if docs:  # docs/benchmark.md (Ghost) or docs/benchmark_<robot>.md, figures in docs/benchmark[/<robot>]/
        root = Path(__file__).resolve().parents[2] / "docs"
        robot = meta["robot"]
        stem, figs = ("benchmark", "benchmark") if robot == "ghost" else (f"benchmark_{robot}", f"benchmark/{robot}")
        (root / figs).mkdir(parents=True, exist_ok=True)
        (root / f"{stem}.md").write_text(text.replace("](figures/", f"]({figs}/"))
        shutil.copy(out / "results.json", root / f"{stem}.json")
        if fig_dir.exists():
            for f in fig_dir.glob("*.png"):
                shutil.copy(f, root / figs / f.name)
    return violations
