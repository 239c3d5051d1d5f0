"""Closed-loop benchmark cost (issue #9): two simulated seconds of a trial vs the simulator alone.

``run``: a fresh S3 trial of the method, 2 s of simulated closed loop (sensors, every mapping stage
at its modelled rate, the controller at 20 Hz). ``reference``: the same 2 s of the simulator alone
(physics ticks + the LiDAR scans at 10 Hz, no method). Target: the full short-range table
(160 trials, ~20 s simulated each) in 60 min needs <= ~1.1 s wall per simulated second.
"""

from __future__ import annotations

from dataclasses import replace

from splatblox_ros.benchmarks import benchmark

SIM_S = 2.0


def _setup(method: str):
    import torch

    torch.set_num_threads(1)
    from splatblox_ros.navbench.config import BenchConfig, TrialConfig
    from splatblox_ros.navbench.runner import make_trial, run_trial, scan_points

    cfg = replace(BenchConfig(), trial=TrialConfig(time_limit_s=SIM_S, time_per_metre=0.0))

    def run():
        return run_trial(make_trial("S3", 0, method, cfg))

    def reference():
        t = make_trial("S3", 0, "dwa", cfg)
        w, robot = t.scenario.world, t.robot
        ticks = int(SIM_S * cfg.timing.control_rate_hz)
        for k in range(ticks):
            if k % cfg.timing.ticks_per_lidar == 0:
                scan_points(w.lidar_scan(w.T_odom_base @ robot.T_base_lidar, k))
            w.step((0.5, 0.0, 0.0), 1.0 / cfg.timing.control_rate_hz)

    return run, reference


@benchmark("navbench.two_sim_seconds_dwa", reference="the simulator alone for the same 2 s", target_ms=2200.0, repeats=3, warmup=1)
def two_sim_seconds_dwa():
    return _setup("dwa")


@benchmark("navbench.two_sim_seconds_lidar_esdf", reference="the simulator alone for the same 2 s", target_ms=2200.0, repeats=3, warmup=1)
def two_sim_seconds_lidar_esdf():
    return _setup("lidar_esdf")


@benchmark("navbench.two_sim_seconds_ours_all", reference="the simulator alone for the same 2 s", target_ms=2200.0, repeats=3, warmup=1)
def two_sim_seconds_ours_all():
    return _setup("ours_all")
