"""Closed-loop trials in the simulator (slow): the runner's outcomes and the CI smoke ordering."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from splatblox_ros.navbench.config import BenchConfig, TimingConfig, TrialConfig
from splatblox_ros.navbench.runner import make_trial, run_trial
from splatblox_ros.navbench.shipped import load_shipped
from splatblox_ros.tools.navbench import main

pytestmark = pytest.mark.slow

#: the shipped configuration with the smoke run's reduced sensors (--reduced-sensors: CI time)
REDUCED = TimingConfig(lidar_columns=512, camera_width=160, camera_height=120)


def test_lidar_only_baseline_cannot_cross_the_s3_hedge():
    """S3's only route crosses low shrubs: geometry alone sees a wall and must not reach the goal
    (the paper's S2/S3 mechanism), nor touch the rigid hedge."""
    cfg = replace(BenchConfig(timing=REDUCED), trial=TrialConfig(time_limit_s=40.0, time_per_metre=0.0))
    r = run_trial(make_trial("S3", 0, "lidar_esdf", cfg))
    assert r.outcome in ("frozen", "timeout"), (r.outcome, r.detail)
    xb = 6.0 + 0.4  # the hedge's centre line lies within 6 +- 0.4 m
    assert r.trajectory[:, 1].max() < xb - 0.5  # never got through the hedge
    assert r.stage_runs["lidar_esdf"] > 0.8 * r.time_s * cfg.timing.lidar_rate_hz  # a fast stage: every scan


def test_dwa_reaches_a_goal_in_open_space_of_s4_detour_corridor():
    """The runner ends a trial as reached: DWA drives the free strip beside S4's grass field."""
    cfg = replace(BenchConfig(timing=REDUCED), trial=TrialConfig(time_limit_s=40.0, time_per_metre=0.0))
    t = make_trial("S4", 0, "dwa", cfg)
    # a mission along the open strip left of the start (no vegetation within 2 m of the line)
    start = np.array(t.scenario.start[:2])
    goal = start + np.array([2.5, 0.0])
    t.scenario.goal = (float(goal[0]), float(goal[1]), 0.0)
    t.scenario.waypoints = goal[None]
    r = run_trial(t)
    assert r.outcome == "reached", (r.outcome, r.detail)
    tol = cfg.trial.goal_tolerance
    assert 2.5 - tol - 0.05 <= r.path_length < 1.6 * 2.5 and r.time_s < 15.0  # it stops within the tolerance


def test_smoke_ordering_holds(tmp_path):
    """The CI smoke run: S2 and S3 (no geometric route), 3 test seeds, dwa, lidar_esdf, ours_all (45 s
    time limit) on the shipped configuration (config/*.yaml, optimisation on, the odometry error; reduced
    sensors, said in the report); ``splatblox-navbench --smoke`` exits 1 when ours_all is worse than a
    baseline anywhere."""

    rc = main(["--smoke", "--out", str(tmp_path), "--no-figures", "--quiet"])
    doc = json.loads((tmp_path / "results.json").read_text())
    assert len(doc["trials"]) == 18 and {r["method"] for r in doc["records"]} == {"dwa", "lidar_esdf", "ours_all"}
    assert {r["scenario"] for r in doc["trials"]} == {"S2", "S3"}
    assert {r["seed"] for r in doc["trials"]} == {1000, 1001, 1002}  # test seeds, not tuning ones
    partial = [json.loads(line) for line in (tmp_path / "trials.jsonl").read_text().splitlines()]  # as each finished
    assert sorted((r["scenario"], r["method"], r["outcome"]) for r in partial) == \
        sorted((r["scenario"], r["method"], r["outcome"]) for r in doc["trials"])
    method = doc["meta"]["config"]["method"]
    assert method["optimisation"] and method["sample_fraction"] == 1.0 and method["front_depth"] == 0.0
    assert not doc["meta"]["config"]["odometry"]["scale_std"] == 0.0
    assert load_shipped().gsplat.max_iterations > 0  # what runs optimises
    report = (tmp_path / "report.md").read_text()
    assert "**reduced** below the preset's" in report and "Read this first: what the segmentation is" in report
    assert rc == 0, report
