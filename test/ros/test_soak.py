"""The 3-minute CI version of ``splatblox-soak`` (the 30-minute run is a benchmark, docs/reliability.md):
the graph on the bundled bag looped at rate 1.0, with the benchmark's own checks: RSS floor growth per
node over the 2 min after the warm-up < 10 %, no /fused_esdf bucket below 80 % of the median, no
restart. 10 %, not the benchmark's 2 %: gsplat_mapper's RSS swings by +-7 % over minutes (428-493 MB
in a 6-min run, no trend), so 2 judged minutes resolve only a gross leak (a scan kept per message is
hundreds of MB a minute); in that run the worst 2-min window of this measure was +4.2 %."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from test.ros.reliability_log import record

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.serial]


def test_two_minute_soak_meets_the_benchmark_checks(tmp_path):
    out = tmp_path / "soak"
    p = subprocess.run([sys.executable, "-m", "splatblox_ros.tools.soak", "--minutes", "3", "--warmup-min", "1",
                        "--bucket-s", "15", "--max-rss-growth", "0.10", "--out", str(out)], capture_output=True, text=True, timeout=480)
    assert (out / "soak.json").is_file(), f"no soak.json:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    res = json.loads((out / "soak.json").read_text())
    growth = {n: r["growth"] for n, r in res["rss"].items()}
    record("3-min soak (CI): RSS floor per node after a 1-min warm-up", "growth < 10 % per node",
           ", ".join(f"{n} {100 * g:+.2f} %" for n, g in growth.items() if g is not None), res["checks"]["rss_growth_below_limit"])
    record("3-min soak (CI): /fused_esdf rate per 15 s bucket", "no bucket below 80 % of the median",
           f"median {res['rate_median_hz']} Hz, lowest {res['rate_min_hz']} Hz; latency p95 per bucket "
           f"{', '.join(str(b['latency_p95_s']) for b in res['buckets'])} s",
           res["checks"]["rate_no_bucket_below_80pct_of_median"])
    record("3-min soak (CI): restarts", "0", str(res["restarts"]), res["checks"]["no_restarts"])
    assert set(res["rss"]) == {"segmentation", "lidar_esdf", "gsplat_mapper", "esdf_fusion"}, res["rss"]
    summary = {n: (r["growth"], r.get("floors_mb")) for n, r in res["rss"].items()}
    assert res["passed"] and p.returncode == 0, (res["checks"], summary, res["buckets"])
