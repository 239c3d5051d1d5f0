"""Write a benchmark run's outputs: report.md, results.json, figures; optionally the docs/ copy."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np

from splatblox_ros.navbench.config import LONG_RANGE, METHODS, SHORT_RANGE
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

MODEL_NOTES = """\
How the simulation models the real system (docs/navbench.md has the details):

- Closed loop in simulated time: physics and the controllers at {control} Hz, LiDAR (OS1-32, {cols} columns)
  and odometry at {lidar} Hz, camera at {camera} Hz rendered at {cw}x{ch} px (segmented at that size; GSplat
  keyframes rendered at {rw}x{rh} px). Odometry is exact (the LIO-SAM stand-in has no drift here).
- Every mapping stage runs at the rate it achieves, not every tick: it takes the newest input when free and
  its output appears after its latency ({latency}). LiDAR ESDF {l_esdf:.0f} ms and fusion {l_fus:.0f} ms are
  medians measured on this CPU; the segmentation + GSplat chain uses {l_gs:.0f} ms = 1 / 2.09 Hz, the paper's
  whole-system rate (slower than this CPU's measured GSplat update, so it is not flattering).
- "Ours" segments with the weight-free colour backend (CLIPSeg weights are not available here), GSplat with
  {iters} optimisation iteration(s) per update, d_max = {dmax} m; front region {fw:.0f} m x {fd:.0f} m.
- Same MPPI follower (Nav2-style, batch {batch}) and the same {infl} m inflation for the LiDAR-only baseline
  and both "ours" variants; DWA is the classic laser-scan baseline (core/dwa.py).
- {na}
"""


def _cfg_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def _timing_table(results: list[TrialResult]) -> str:
    lines = ["| method | trials | mean wall per trial (s) | mean simulated per trial (s) | simulated / wall | stage medians (ms wall) |",
             "|---|---:|---:|---:|---:|---|"]
    for m in METHODS:
        rs = [r for r in results if r.method == m and r.scenario in SHORT_RANGE and not r.variant and r.wall_s > 0]
        if not rs:
            continue
        wall = float(np.mean([r.wall_s for r in rs]))
        sim = float(np.mean([r.time_s for r in rs]))
        stages = {}
        for r in rs:
            for k, v in r.stage_ms.items():
                stages.setdefault(k, []).append(v)
        st = ", ".join(f"{k} {np.median(v):.0f}" for k, v in stages.items())
        lines.append(f"| {m} | {len(rs)} | {wall:.1f} | {sim:.1f} | {sim / wall:.2f} | {st} |")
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
    cfg = meta["config"]
    t, m = cfg.timing, cfg.method
    notes = MODEL_NOTES.format(
        control=t.control_rate_hz, cols=t.lidar_columns, lidar=t.lidar_rate_hz, camera=t.camera_rate_hz, cw=t.camera_width,
        ch=t.camera_height, rw=t.render_width, rh=t.render_height,
        latency="measured wall time" if t.measured_latency else "fixed", l_esdf=1e3 * t.lidar_esdf_latency_s,
        l_fus=1e3 * t.fusion_latency_s, l_gs=1e3 * t.gsplat_latency_s, iters=m.gsplat_iterations, dmax=m.gsplat_d_max,
        fw=m.front_width, fd=m.front_depth, batch=m.mppi_batch_size, infl=m.inflation_radius, na=NOT_AVAILABLE)
    md = ["# Closed-loop navigation benchmark (issue #9)", "",
          f"- command: `{meta['command']}`", f"- commit: `{meta['commit']}`", f"- date: {meta['date']}",
          f"- robot: {meta['robot']}; {len(results)} trials in {meta['wall_s'] / 60:.1f} min wall with {meta['jobs']} "
          "worker process(es) on a 2-core machine shared with other jobs (wall times are noisy)", "", notes]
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
    if "fraction" in sums or "depth" in sums:
        md += ["## Ablations on S3", ""]
        if "fraction" in sums:
            md += [variant_table(sums["fraction"], "sample fraction"), ""]
        if "depth" in sums:
            md += [variant_table(sums["depth"], "front grid depth"), ""]
        if figures and "fraction" in sums and "depth" in sums:
            fig_dir.mkdir(exist_ok=True)
            ablation_figure(fig_dir / "ablations.png", sums["fraction"], sums["depth"])
            md += ["![ablations](figures/ablations.png)", ""]
    if "robustness" in sums:
        clean = [s for s in sums.get("short", []) if s.method == "ours_all"]
        md += ["## Segmentation robustness (ours_all, corrupted segmentation)", "",
               variant_table(clean + sums["robustness"], "segmentation"), ""]
    md += ["## Cost of a trial", "", "Wall time of one short-range trial and the simulated-to-wall time ratio (one process, shared CPU):", "",
           _timing_table(results), ""]
    if figures:
        from splatblox_ros.core.robot import load_robot  # noqa: PLC0415
        from splatblox_ros.sim.scenarios import make_scenario  # noqa: PLC0415

        fig_dir.mkdir(exist_ok=True)
        robot = load_robot(meta["robot"])
        md += ["## Trajectories (first seed of each scenario)", ""]
        for table in ("short", "long"):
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
    if docs:
        root = Path(__file__).resolve().parents[2] / "docs"
        (root / "benchmark").mkdir(parents=True, exist_ok=True)
        (root / "benchmark.md").write_text(text.replace("](figures/", "](benchmark/"))
        shutil.copy(out / "results.json", root / "benchmark.json")
        if fig_dir.exists():
            for f in fig_dir.glob("*.png"):
                shutil.copy(f, root / "benchmark" / f.name)
    return violations
