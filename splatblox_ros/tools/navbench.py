"""``splatblox-navbench``: the closed-loop navigation benchmark (issue #9), ROS-free, in simulated time.

Every method runs the shipped configuration (config/*.yaml, ``navbench.shipped``) with the robot
preset's sensors and the benchmark's LIO-SAM-like odometry error; trials use the held-out test
seeds (``config.TEST_SEEDS``) unless ``--seeds`` says otherwise.

Examples::

    splatblox-navbench                                  # Table I: S1-S4 x 4 methods x 20 test seeds
    splatblox-navbench --tables short,long,fraction,depth,optimisation,robustness,thin --jobs 2 --docs
    splatblox-navbench --smoke                          # CI: S2, S3 x 3 test seeds, ordering check
    splatblox-navbench --scenarios S3 --methods lidar_esdf,ours_all --seeds dev --trials 2 --robot jackal

Writes ``<out>/report.md``, ``<out>/results.json`` and figures; exit code 1 when ``--check`` (on by
default with ``--smoke``) finds ours_all worse than a baseline somewhere, 2 on a usage error.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from splatblox_ros.core.robot import load_robot
from splatblox_ros.navbench.config import (
    DEV_SEEDS,
    EXTRA_SCENARIOS,
    GSPLAT_BUDGETS,
    LONG_RANGE,
    METHODS,
    SHORT_RANGE,
    TEST_SEEDS,
    TEST_SEEDS_LONG,
    BenchConfig,
    MethodConfig,
    TimingConfig,
    TrialConfig,
)
from splatblox_ros.navbench.ros_mode import ROS_METHODS, comparison_markdown, records_json, run_ros_trial
from splatblox_ros.navbench.shipped import load_shipped
from splatblox_ros.navbench.suite import CORRUPTIONS, TABLES, Job, Progress, jobs_for, run_job, run_jobs
from splatblox_ros.sim.odometry import OdometryConfig

#: --reduced-sensors: OS1 512 columns, camera 160 x 120 (below the presets' 1024 / 640 x 480)
REDUCED_SENSORS = {"lidar_columns": 512, "camera_width": 160, "camera_height": 120}
#: --smoke: what CI runs. S2 and S3 are the scenarios without a geometric route, where the ordering
#: is decided by the method, not by a detour; reduced sensors and a 45 s time limit bound its time.
#: Three test seeds, not one: at the shipped wall-clock GSplat budget a trial is not repeatable (the
#: iterations per update follow the CPU's load), and ours_all fails about one S3 trial in four
#: (2026-12-17, this smoke's settings: seed 1000 2 of 15 trials, seeds 1001-1004 3 of 8), so one
#: trial decided the ordering by chance (a CI run failed so); three fail it together about 2 % of runs.
SMOKE_SEEDS = (1000, 1001, 1002)
SMOKE_SCENARIOS = ("S2", "S3")


def _csv(text: str, allowed: tuple[str, ...], what: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in items if t not in allowed]
    if bad or not items:
        raise argparse.ArgumentTypeError(f"{what} must be a comma-separated subset of {','.join(allowed)}, got {text!r}")
    return items


def parse_seeds(text: str) -> tuple[int, ...] | None:
    """``test`` (None: each table's test range), ``dev``, ``A-B`` (inclusive) or ``A,B,C``."""
    text = text.strip()
    if text == "test":
        return None
    if text == "dev":
        return DEV_SEEDS
    try:
        if "-" in text and "," not in text:
            a, b = (int(x) for x in text.split("-", 1))
            seeds = tuple(range(a, b + 1))
        else:
            seeds = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        seeds = ()
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"--seeds must be test, dev, A-B or A,B,C (seeds >= 0), got {text!r}")
    return seeds


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="splatblox-navbench", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tables", default="short", type=lambda s: _csv(s, TABLES, "--tables"),
                   help=f"which tables ({','.join(TABLES)}); default short")
    p.add_argument("--scenarios", type=lambda s: _csv(s, SHORT_RANGE + LONG_RANGE + EXTRA_SCENARIOS, "--scenarios"),
                   default=None, help="restrict the scenarios (default: all of each table; for fraction/depth: S3)")
    p.add_argument("--methods", type=lambda s: _csv(s, METHODS, "--methods"), default=None,
                   help=f"restrict the methods (default {','.join(METHODS)})")
    p.add_argument("--corruptions", type=lambda s: _csv(s, tuple(CORRUPTIONS), "--corruptions"), default=None,
                   help=f"robustness table: which corruptions, any of {','.join(CORRUPTIONS)} (default: all)")
    p.add_argument("--seeds", type=parse_seeds, default=None,
                   help=f"test (default: seeds {TEST_SEEDS[0]}-{TEST_SEEDS[-1]}, long range {TEST_SEEDS_LONG[0]}-"
                        f"{TEST_SEEDS_LONG[-1]}), dev ({DEV_SEEDS[0]}-{DEV_SEEDS[-1]}, for tuning), A-B or A,B,C")
    p.add_argument("--trials", type=int, default=None,
                   help="use only the first N seeds per cell, short range and ablations (default: all; 1 with --ros)")
    p.add_argument("--long-trials", type=int, default=None, help="the first N seeds per long-range cell (default: all)")
    p.add_argument("--ablation-trials", type=int, default=None, help="the first N seeds per ablation / robustness cell "
                   "(default --trials)")
    p.add_argument("--robot", default="ghost", help="robot preset: ghost (default) or jackal")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1; the machine is shared)")
    p.add_argument("--measured-latency", action="store_true",
                   help="stage latency = its wall time on this machine (not deterministic) instead of the fixed values")
    p.add_argument("--reduced-sensors", action="store_true",
                   help="OS1 512 columns and a 160 x 120 camera instead of the robot preset's 1024 / 640 x 480 (reported)")
    p.add_argument("--exact-odometry", action="store_true", help="no odometry error (default: the LIO-SAM-like model)")
    p.add_argument("--config-dir", type=Path, default=None,
                   help="read the nodes' params files from this folder instead of the package's config/ (to try a "
                        "candidate configuration on the dev seeds; the report names the files)")
    p.add_argument("--gsplat-budget", choices=GSPLAT_BUDGETS, default="shipped",
                   help="shipped (default): the shipped wall-clock gsplat.update_budget_s, as the node applies it on this "
                        "machine; iterations: each GSplat update runs the shipped max_iterations (deterministic, ~4x slower)")
    p.add_argument("--smoke", action="store_true",
                   help="CI smoke run: S2 and S3 (no geometric route), 3 test seeds, dwa, lidar_esdf, ours_all, shipped "
                        "configuration, reduced sensors, 45 s time limit, ordering check")
    p.add_argument("--ros", action="store_true",
                   help="run the node graph against the sim node over DDS (real time) for --scenarios x --methods x --trials "
                        "(defaults S1-S4, lidar_esdf,ours_all, 1 trial) and the same trials in process; writes "
                        "<out>/ros_report.md and <out>/ros_results.json")
    p.add_argument("--check", action="store_true", help="exit 1 if ours_all is worse than a baseline in SR (or FR at equal SR)")
    p.add_argument("--out", type=Path, default=Path("navbench_out"), help="output folder (default ./navbench_out)")
    p.add_argument("--docs", action="store_true", help="also write docs/benchmark.md, docs/benchmark.json and docs/benchmark/*.png")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    return p


def _commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=10, check=False)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "splatblox_ros"], capture_output=True, text=True,
                               timeout=10, check=False)
        return out.stdout.strip() + (" (with uncommitted changes under splatblox_ros/)" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError) as exc:
        return f"unknown ({exc})"


def _command_line(argv: list[str] | None) -> str:
    """The command as the reports quote it."""
    return "splatblox-navbench " + " ".join(sys.argv[1:] if argv is None else argv)


def _first(seeds: tuple[int, ...], n: int | None) -> tuple[int, ...]:
    return seeds if n is None else seeds[:n]


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.trials is None and args.ros:
        args.trials = 1
    for name in ("trials", "long_trials", "ablation_trials", "jobs"):
        v = getattr(args, name)
        if v is not None and v < 1:
            print(f"splatblox-navbench: --{name.replace('_', '-')} must be >= 1, got {v}", file=sys.stderr)
            return 2
    try:
        load_robot(args.robot)
        config_dir = "" if args.config_dir is None else str(args.config_dir.resolve())
        load_shipped(config_dir)  # a broken params file fails here, naming it
        sensors = REDUCED_SENSORS if (args.reduced_sensors or args.smoke) else {}
        cfg = BenchConfig(robot=args.robot, timing=TimingConfig(measured_latency=args.measured_latency, **sensors),
                          method=MethodConfig(gsplat_budget=args.gsplat_budget, config_dir=config_dir))
        if args.exact_odometry:
            cfg = replace(cfg, odometry=OdometryConfig())
        if args.smoke:
            cfg = replace(cfg, trial=TrialConfig(time_limit_s=45.0, time_per_metre=0.0))
    except (FileNotFoundError, ValueError) as exc:
        print(f"splatblox-navbench: {exc}", file=sys.stderr)
        return 2
    if args.ros:
        return _ros(args, cfg, argv)
    tables = ["short"] if args.smoke else args.tables
    methods = ["dwa", "lidar_esdf", "ours_all"] if args.smoke and args.methods is None else args.methods
    short = SMOKE_SEEDS if args.smoke else _first(TEST_SEEDS if args.seeds is None else args.seeds, args.trials)
    long = _first(TEST_SEEDS_LONG if args.seeds is None else args.seeds, args.long_trials)
    abl = _first(TEST_SEEDS if args.seeds is None else args.seeds,
                 args.ablation_trials if args.ablation_trials is not None else args.trials)
    jobs = []
    for t in tables:
        seeds = long if t == "long" else short if t in ("short", "thin") else abl
        scenarios = SMOKE_SCENARIOS if args.smoke and args.scenarios is None else args.scenarios
        jobs += jobs_for(t, cfg, seeds, scenarios, methods, args.corruptions)
    if not jobs:
        print("splatblox-navbench: nothing to run for these --tables / --scenarios", file=sys.stderr)
        return 2
    command = _command_line(argv)
    progress = None if args.quiet else Progress(len(jobs), sys.stderr)
    commit = _commit()  # what runs: taken before the trials (the tree may change while they run)
    args.out.mkdir(parents=True, exist_ok=True)
    partial = args.out / "trials.jsonl"  # one line per finished trial: a run cut short keeps what it did
    partial.write_text("")

    def on_result(job, res) -> None:
        with partial.open("a") as f:
            f.write(json.dumps({"table": job.table, "commit": commit, **res.record()}, default=float) + "\n")
        if progress is not None:
            progress(job, res)

    t0 = time.monotonic()
    pairs = run_jobs(jobs, args.jobs, on_result)
    wall = time.monotonic() - t0
    from splatblox_ros.navbench.publish import write_outputs  # noqa: PLC0415 - matplotlib only here

    meta = {
        "command": command, "commit": commit, "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "robot": args.robot, "wall_s": round(wall, 1), "jobs": args.jobs, "config": cfg,
    }
    violations = write_outputs(args.out, pairs, meta, figures=not args.no_figures, docs=args.docs)
    print(f"splatblox-navbench: {len(pairs)} trials in {wall / 60:.1f} min; report in {args.out / 'report.md'}", file=sys.stderr)
    if violations:
        print("ordering violations (ours_all worse than a baseline):\n  " + "\n  ".join(violations), file=sys.stderr)
    return 1 if (args.check or args.smoke) and violations else 0


def _ros(args, cfg: BenchConfig, argv) -> int:
    """``--ros``: each trial through the node graph and in process; a comparison table."""

    methods = args.methods or ["lidar_esdf", "ours_all"]
    bad = [m for m in methods if m not in ROS_METHODS]
    if bad:
        print(f"splatblox-navbench: --ros runs {','.join(ROS_METHODS)} (DWA has no node), got {','.join(bad)}", file=sys.stderr)
        return 2
    scenarios = args.scenarios or list(SHORT_RANGE)
    seeds = _first(TEST_SEEDS if args.seeds is None else args.seeds, args.trials)
    args.out.mkdir(parents=True, exist_ok=True)
    pairs, t0, commit = [], time.monotonic(), _commit()
    for sc in scenarios:
        for seed in seeds:
            for m in methods:
                _, local = run_job(Job("ros", sc, m, seed, cfg))
                try:
                    ros = run_ros_trial(sc, seed, m, cfg, args.out / "logs" / f"{sc}_{seed}_{m}")
                except RuntimeError as exc:
                    print(f"splatblox-navbench --ros: {sc} seed {seed} {m}: {exc}", file=sys.stderr)
                    return 1
                pairs.append((local, ros))
                if not args.quiet:
                    print(f"[ros] {sc} seed {seed} {m}: in process {local.outcome} ({local.time_s:.1f} s), "
                          f"ROS {ros.outcome} ({ros.time_s:.1f} s sim, {ros.wall_s:.0f} s wall) {ros.detail}", file=sys.stderr, flush=True)
    command = _command_line(argv)
    head = (f"# Node graph over DDS vs in process (`--ros`)\n\nRegenerate with:\n\n    {command}\n\n- commit: `{commit}`\n"
            f"- date: {_dt.datetime.now().isoformat(timespec='seconds')}\n- robot: {args.robot}; "
            f"{len(pairs)} trial pairs in {(time.monotonic() - t0) / 60:.1f} min wall\n\n"
            "The ROS trials run every node as its own process with the shipped YAML (plus only the method's own "
            "parameter: ours_means' sample fraction 0), against the sim node (wall clock, camera at the preset's "
            "resolution, the same odometry error), judged from the sim's ground-truth odometry, clock and collision "
            "count by the same rules as the in-process trials.\n\n")
    (args.out / "ros_report.md").write_text(head + comparison_markdown(pairs))
    if args.docs:  # docs/benchmark_ros.md, regenerated by the command at its top
        (Path(__file__).resolve().parents[2] / "docs" / "benchmark_ros.md").write_text(head + comparison_markdown(pairs))
    (args.out / "ros_results.json").write_text(json.dumps({"command": command, "records": records_json(pairs)}, indent=1))
    print(f"splatblox-navbench --ros: report in {args.out / 'ros_report.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
