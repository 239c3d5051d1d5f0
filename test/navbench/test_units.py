"""navbench units without a simulator: stage timing, freeze monitor, metrics, corruption, report marks, config."""

from __future__ import annotations

import argparse
import io
import math
import time
from dataclasses import replace

import numpy as np
import pytest

from splatblox_ros.navbench.config import (
    BENCH_ODOMETRY,
    DEV_SEEDS,
    TEST_SEEDS,
    TEST_SEEDS_LONG,
    BenchConfig,
    CorruptionConfig,
    MethodConfig,
    TimingConfig,
    TrialConfig,
)
from splatblox_ros.navbench.corruption import corrupt_classes
from splatblox_ros.navbench.metrics import FreezeMonitor, TrialResult, summarise
from splatblox_ros.navbench.report import _marks, ordering_violations, paper_table, summaries
from splatblox_ros.navbench.stages import NS, Stage
from splatblox_ros.navbench.suite import Job, Progress, jobs_for
from splatblox_ros.tools.navbench import main, parse_seeds
from test.sim.test_sensors import _odometry_errors


def _run_stage(latency_s: float, input_period_s: float, duration_s: float, tick_s: float = 0.05):
    calls = []
    st = Stage("x", lambda stamp, p: calls.append(stamp) or p, latency_s)
    outs = []
    t = 0
    next_in = 0
    while t <= duration_s * NS:
        if t >= next_in:
            st.submit(t, t, t)
            next_in += int(input_period_s * NS)
        outs += [(t, s, r) for s, r in st.poll(t)]
        t += int(tick_s * NS)
    return st, calls, outs


def test_stage_runs_at_the_rate_its_latency_allows_and_keeps_the_newest_input():
    st, calls, outs = _run_stage(latency_s=0.5, input_period_s=0.1, duration_s=10.0)
    # a 0.5 s stage fed at 10 Hz runs ~2 times a second, not 10
    assert 19 <= st.stats.runs <= 21
    assert st.stats.dropped > 60
    # each output appears no earlier than its input's stamp + latency
    assert all(t_avail - stamp >= 0.5 * NS - 1 for t_avail, stamp, _ in outs)
    # the input it starts on is the newest one: within one input period of the start time
    starts = np.diff([stamp for _, stamp, _ in outs])
    assert np.all(starts >= 0.5 * NS - 1) and np.all(starts <= 0.6 * NS + 1)


def test_fast_stage_processes_every_input_with_its_latency():
    st, calls, outs = _run_stage(latency_s=0.02, input_period_s=0.1, duration_s=3.0)
    assert st.stats.dropped == 0
    assert st.stats.runs == len(calls) == 31
    lags = [t - s for t, s, _ in outs]
    assert max(lags) <= 0.05 * NS  # the next tick after 20 ms


def test_measured_stage_uses_wall_time():
    st = Stage("slow", lambda s, p: time.sleep(0.03), latency_s=5.0, measured=True)
    st.submit(0, 0, None)
    assert st.poll(0) == []
    assert st.poll(int(0.02 * NS)) == []
    assert len(st.poll(int(1.0 * NS))) == 1  # not the fixed 5 s
    assert st.stats.wall_ms[0] >= 25


def _first_freeze(traj, window_s=10.0, stuck_radius=0.5, ratio=3.0, rate_hz=20.0):
    """Feed a synthetic true trajectory ``traj(t) -> (x, y, yaw)`` at ``rate_hz`` for 40 s; the
    (time, reason) of the first freeze, or (None, "")."""
    f = FreezeMonitor(window_s, stuck_radius, ratio)
    for k in range(int(40 * rate_hz) + 1):
        t = k / rate_hz
        why = f.update(int(round(t * NS)), *traj(t))
        if why:
            return t, why
    return None, ""


def test_freeze_monitor_a_detour_away_from_the_goal_is_not_a_freeze():
    # goal at (+20, 0): drive 12 s away from it (-x), 10 s sideways, then toward it, at 0.8 m/s
    def detour(t):
        if t < 12:
            return -0.8 * t, 0.0, math.pi
        if t < 22:
            return -9.6, 0.8 * (t - 12), math.pi / 2
        return -9.6 + 0.8 * (t - 22), 8.0, 0.0

    assert _first_freeze(detour) == (None, "")
    # into a dead end (4 m) and back out past the start: about twice the region's diameter, not a freeze
    dead_end = lambda t: (0.8 * t if t < 5 else 8.0 - 0.8 * t, 0.0, 0.0)  # noqa: E731
    assert _first_freeze(dead_end) == (None, "")
    # slow but steady progress (0.1 m/s through dense grass): 1 m per window, not stuck
    assert _first_freeze(lambda t: (0.1 * t, 0.0, 0.0)) == (None, "")


def test_freeze_monitor_stuck_is_frozen_after_the_window_not_before():
    rng = np.random.default_rng(0)
    t, why = _first_freeze(lambda t: (3.0 + 0.05 * rng.standard_normal(), -1.0 + 0.05 * rng.standard_normal(), 0.2))
    assert t is not None and 10.0 <= t <= 10.2 and why.startswith("stuck"), (t, why)
    # creeping 0.4 m in 10 s (slower than the 0.5 m stuck radius per window): still stuck
    t, why = _first_freeze(lambda t: (0.04 * t, 0.0, 0.0))
    assert t is not None and why.startswith("stuck")
    # driving 8 s then stopping: frozen 10 s after it stopped, not 10 s after the start
    t, why = _first_freeze(lambda t: (min(t, 8.0), 0.0, 0.0))
    assert t is not None and 17.5 <= t <= 18.3 and why.startswith("stuck"), (t, why)


@pytest.mark.parametrize("span", [1.0, 3.0])
def test_freeze_monitor_oscillation_between_two_points_is_frozen(span):
    # back and forth between two points `span` m apart at 0.5 / 1 m/s (triangle wave)
    v = 0.5 if span == 1.0 else 1.0
    period = 2 * span / v

    def osc(t):
        ph = (t % period) / period
        x = span * (2 * ph if ph < 0.5 else 2 - 2 * ph)
        return x, 2.0, 0.0 if ph < 0.5 else math.pi

    t, why = _first_freeze(osc)
    assert t is not None and 10.0 <= t <= 10.2 and why.startswith("oscillating"), (t, why)


def test_freeze_monitor_turning_in_place_back_and_forth_is_frozen():
    t, why = _first_freeze(lambda t: (1.0, 1.0, 1.2 * math.sin(0.8 * t)))
    assert t is not None and 10.0 <= t <= 10.2 and why.startswith("turning in place"), (t, why)
    with pytest.raises(ValueError, match="oscillation_ratio"):
        FreezeMonitor(10.0, 0.5, 1.0)


def _res(sc, m, outcome, t=20.0, length=15.0, variant=""):
    return TrialResult(sc, 0, m, "ghost", outcome, "", t, length, 12.0, 1.0, variant=variant)


def test_summary_metrics_follow_the_paper_definitions():
    rs = [_res("S1", "ours_all", "reached", 20.0, 13.2), _res("S1", "ours_all", "reached", 30.0, 15.6),
          _res("S1", "ours_all", "frozen"), _res("S1", "ours_all", "collision")]
    s = summarise(rs)
    assert s.sr == 50.0 and s.fr == 25.0 and s.collisions == 1
    assert s.ntl == pytest.approx((13.2 / 12 + 15.6 / 12) / 2)
    assert s.trg == pytest.approx(25.0)
    none = summarise([_res("S2", "dwa", "frozen")])
    assert none.sr == 0 and none.ntl is None and none.trg is None
    assert set(s.record()) >= {"scenario", "method", "robot", "trials", "sr", "fr", "ntl", "trg"}


def test_marks_and_table_best_second():
    assert _marks([90.0, 50.0, 90.0, 10.0], True) == ["best", "second", "best", ""]
    assert _marks([1.3, None, 1.1, 1.2], False) == ["", "", "best", "second"]
    rs = [_res("S1", "dwa", "frozen"), _res("S1", "lidar_esdf", "reached", 25.0, 18.0), _res("S1", "ours_all", "reached", 20.0, 14.0)]
    sums = summaries(rs)
    md = paper_table(sums, ["S1"], ["dwa", "lidar_esdf", "ours_all"])
    row = next(line for line in md.splitlines() if line.startswith("| Ours, all"))
    assert "**100**" in row and "**1.17**" in row and "**20.0**" in row
    assert ordering_violations(sums, ["S1"]) == []
    worse = summaries([_res("S1", "dwa", "reached"), _res("S1", "ours_all", "frozen")])
    assert len(ordering_violations(worse, ["S1"])) == 1


def test_corruption_flips_the_requested_share_to_other_classes():
    rng = np.random.default_rng(0)
    cls = np.zeros((120, 160), np.uint8)
    cls[:, 80:] = 4
    cls[:10] = 255
    out = corrupt_classes(cls, 5, CorruptionConfig(flip_fraction=0.3), rng)
    changed = out != cls
    known = cls != 255
    assert 0.27 < changed[known].mean() < 0.33
    assert out[known & changed].max() < 5  # a valid class
    assert np.all(out[(cls == 0) & changed] != 0)


def test_corruption_blur_touches_only_boundary_pixels():
    rng = np.random.default_rng(1)
    cls = np.zeros((60, 80), np.uint8)
    cls[:, 40:] = 3
    out = corrupt_classes(cls, 5, CorruptionConfig(blur_px=3), rng)
    cols_changed = np.nonzero((out != cls).any(axis=0))[0]
    assert cols_changed.size > 0 and cols_changed.min() >= 36 and cols_changed.max() <= 43
    assert set(np.unique(out)) <= {0, 3}
    assert CorruptionConfig().label() == "clean" and "flip 10%" in CorruptionConfig(flip_fraction=0.1).label()


@pytest.mark.parametrize(("cls", "kw", "field"), [
    (TimingConfig, {"lidar_rate_hz": 7.0}, "lidar_rate_hz"),
    (TimingConfig, {"lidar_columns": 100}, "lidar_columns"),
    (TimingConfig, {"camera_width": 8, "camera_height": 6}, "camera_width"),
    (MethodConfig, {"gsplat_budget": "fast"}, "gsplat_budget"),
    (TrialConfig, {"freeze_time_s": 0.0}, "freeze_time_s"),
    (TrialConfig, {"oscillation_ratio": 1.0}, "oscillation_ratio"),
    (MethodConfig, {"sample_fraction": 1.5}, "sample_fraction"),
    (MethodConfig, {"front_depth": 0.1}, "front_depth"),
    (CorruptionConfig, {"flip_fraction": -0.1}, "flip_fraction"),
])
def test_config_errors_name_the_field(cls, kw, field):
    with pytest.raises(ValueError, match=f"^{field} must"):
        cls(**kw)


def test_jobs_for_tables():
    cfg = BenchConfig()
    seeds = range(1000, 1010)
    short = jobs_for("short", cfg, seeds)
    assert len(short) == 4 * 10 * 4 and {j.scenario for j in short} == {"S1", "S2", "S3", "S4"}
    assert {j.seed for j in short} == set(seeds)
    assert len(jobs_for("long", cfg, [1000, 1001, 1002])) == 2 * 3 * 4
    frac = jobs_for("fraction", cfg, [1, 2])
    assert sorted({j.cfg.method.sample_fraction for j in frac}) == [0.0, 0.25, 0.5, 0.75, 1.0] and {j.scenario for j in frac} == {"S3"}
    assert {j.scenario for j in jobs_for("fraction", cfg, [1], scenarios=["T1"])} == {"T1"}
    depth = jobs_for("depth", cfg, [1])
    assert sorted(j.cfg.method.front_depth for j in depth) == [1.0, 2.0, 3.0, 4.0]
    opt = jobs_for("optimisation", cfg, [1])
    assert len(opt) == 4 and not any(j.cfg.method.optimisation for j in opt) and cfg.method.optimisation
    rob = jobs_for("robustness", cfg, [1], scenarios=["S2"])
    assert {j.method for j in rob} == {"ours_all"} and all(j.cfg.method.corruption.active for j in rob)
    assert len(rob) == 4 * 2 and sum(j.cfg.method.optimisation for j in rob) == 4  # each corruption, optimisation on and off
    assert len({j.variant for j in rob}) == 8
    flips = jobs_for("robustness", cfg, [1, 2], corruptions=["flip30"])
    assert len(flips) == 4 * 2 * 2 and {j.cfg.method.corruption.flip_fraction for j in flips} == {0.3}
    with pytest.raises(ValueError, match="corruptions must be"):
        jobs_for("robustness", cfg, [1], corruptions=["flip99"])
    assert {j.scenario for j in jobs_for("thin", cfg, [1], methods=["lidar_esdf"])} == {"T1"}
    with pytest.raises(ValueError, match="table must be"):
        jobs_for("nope", cfg, [1])


def test_seed_ranges_are_disjoint_and_the_cli_defaults_to_the_test_range():
    assert not set(DEV_SEEDS) & (set(TEST_SEEDS) | set(TEST_SEEDS_LONG))
    assert len(TEST_SEEDS) >= 20 and len(TEST_SEEDS_LONG) >= 5 and len(TEST_SEEDS) > len(DEV_SEEDS)
    assert parse_seeds("test") is None and parse_seeds("dev") == DEV_SEEDS
    assert parse_seeds("3-5") == (3, 4, 5) and parse_seeds("7,2") == (7, 2)

    with pytest.raises(argparse.ArgumentTypeError):
        parse_seeds("a-b")


def test_trial_record_has_the_per_trial_fields_and_ntl_counts_the_rest_of_the_way():
    ok = TrialResult("S1", 1003, "dwa", "ghost", "reached", "", 20.0, 15.0, 12.0, 1.0, final_distance=0.3)
    stuck = TrialResult("S1", 1004, "dwa", "ghost", "frozen", "stuck: within 0.5 m of (1.00, 2.00) for 10 s", 30.0, 6.0, 12.0,
                        1.0, final_distance=8.0)
    hit = TrialResult("S1", 1005, "dwa", "ghost", "collision", "hit tree", 9.0, 4.0, 12.0, 1.0, final_distance=8.5)
    assert ok.ntl == pytest.approx(15.0 / 12.0)  # the paper's: path / straight line
    assert stuck.ntl == pytest.approx((6.0 + 8.0) / 12.0)  # the rest of the way as a straight line
    rec = stuck.record()
    for key in ("scenario", "seed", "method", "outcome", "path_length", "time_s", "collisions", "freeze_reason", "ntl"):
        assert key in rec, key
    assert rec["freeze_reason"].startswith("stuck") and rec["collisions"] == 0 and not rec["success"]
    assert hit.record()["collisions"] == 1 and hit.record()["freeze_reason"] == ""
    assert summarise([ok, stuck, hit]).ntl == pytest.approx(15.0 / 12.0)  # the table: successful trials only


def test_progress_line_counts_and_running_rates():
    buf = io.StringIO()
    p = Progress(3, buf, tty=False)
    cfg = replace(BenchConfig())
    p(Job("short", "S1", "dwa", 0, cfg), _res("S1", "dwa", "reached"))
    p(Job("short", "S1", "dwa", 1, cfg), _res("S1", "dwa", "frozen"))
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2 and "2/3 trials" in lines[1] and "dwa 50%" in lines[1]


def test_cli_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--methods", "gan_nav"])
    assert exc.value.code == 2
    assert main(["--trials", "0"]) == 2
    assert main(["--robot", "no_such_robot"]) == 2
    assert "robot" in capsys.readouterr().err


def test_the_benchmark_odometry_error_is_of_the_order_lio_sam_shows_outdoors():
    """0.5-1 % of the distance travelled (docs/navbench.md "Odometry"), measured on the model itself."""

    pct20 = 100 * np.mean(_odometry_errors(BENCH_ODOMETRY, 20.0, range(40))) / 20.0
    pct100 = 100 * np.mean(_odometry_errors(BENCH_ODOMETRY, 100.0, range(40))) / 100.0
    assert 0.3 < pct20 < 0.8 and 0.6 < pct100 < 1.4, (pct20, pct100)
    assert BenchConfig().odometry == BENCH_ODOMETRY and not BENCH_ODOMETRY.exact


def test_cost_table_has_a_row_per_variant_also_without_plain_rows():
    """A robustness run holds only variant trials: the cost table still shows them, one row per variant."""
    from splatblox_ros.navbench.publish import _timing_table  # noqa: PLC0415 - the report writer only here

    rs = [_res("S1", "ours_all", "reached", variant="flip 30%"), _res("S2", "ours_all", "frozen", variant="flip 30%"),
          _res("S1", "ours_all", "reached", 40.0, variant="flip 30%, optimisation off"), _res("S1", "dwa", "reached"),
          _res("T1", "ours", "reached", variant="sample fraction 0"), _res("L1", "dwa", "reached", 200.0)]
    rows = _timing_table(rs).splitlines()[2:]
    assert rows[0].startswith("| dwa | - | 1 |"), rows
    assert rows[1].startswith("| ours_all | flip 30% | 2 | 1.0 | 20.0 |"), rows
    assert rows[2].startswith("| ours_all | flip 30%, optimisation off | 1 | 1.0 | 40.0 |"), rows
    assert rows[3].startswith("| ours | sample fraction 0 | 1 |"), rows  # T1 counts; the long-range L1 trial does not
    assert len(rows) == 4
