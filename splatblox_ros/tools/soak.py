"""``splatblox-soak``: the graph on the bundled bag, looped, for N minutes; memory, rate, latency, restarts.

    splatblox-soak [--minutes 30] [--warmup-min 2] [--bucket-s 60] [--max-rss-growth 0.02] [--rate 1.0] [--bag DIR] [--out DIR]

A benchmark, not a CI test (CI runs a 3-minute version with the same checks, test/ros/test_soak.py,
and a 10 % RSS limit: gsplat_mapper's RSS swings by +-7 % over minutes as its map grows and is
pruned, so 2 minutes of judged samples cannot resolve 2 %; only the long run can).
``splatblox-launch --bag BAG --loop`` runs the shipped graph (every node its own process, the
shipped YAML, supervision on); this process listens on DDS and every ``SAMPLE_S`` (at most a fifth of
a bucket) reads each node's
resident memory (``/proc/<pid>/status`` VmRSS; the launcher's waiting standbys are not the nodes:
their RSS is reported beside, not judged). Checks (each printed with its figure):

1. RSS per node: growth after the warm-up < ``--max-rss-growth`` (2 %): the Theil-Sen linear
   trend of the RSS floor (the lowest sample of each bucket after the warm-up), across that window, relative to the trend's
   value at its start (the medians of the first and last half-bucket are reported beside it; every
   sample is in ``soak.json``);
2. ``/fused_esdf`` rate per bucket after the warm-up: no bucket below 80 % of their median;
3. latency (sim time at receipt minus the scan stamp), p95 per bucket: reported;
4. restarts (the launcher's) = 0; drops: the nodes' ``dropped/*`` counters at the end, reported.

Beside each RSS sample the heap and stack part (``RssAnon``) and the shared-memory part (``RssShmem``:
the Fast DDS segments' pages the node has touched) are kept: their floors after the warm-up and at
the end tell a heap step from a shared-memory one (docs/reliability.md: lidar_esdf's RSS steps).

Writes ``soak.json`` (every figure, the machine and the commit) and ``soak.md`` into ``--out``;
exit code 0 when every check passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import stats

from splatblox_ros.ros.main import STANDBY_LOADING, STANDBY_READY

NODES = ("segmentation", "lidar_esdf", "gsplat_mapper", "esdf_fusion")
SAMPLE_S = 5.0
RATE_MIN_FRACTION = 0.8


def child_pids(pid: int) -> dict[str, int]:
    """node name -> pid among the children of ``pid`` (from /proc: only the launcher's own children);
    a node's standby (``splatblox-launch``: its ``/proc/<pid>/comm`` says so while it waits) is not the node."""
    return _node_children(pid, standby=False)


def standby_pids(pid: int) -> dict[str, int]:
    """node name -> pid of its waiting standby among the children of ``pid`` (see :func:`child_pids`)."""
    return _node_children(pid, standby=True)


def _node_children(pid: int, standby: bool) -> dict[str, int]:
    out = {}
    try:
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return out
    for k in kids:
        try:
            parts = Path(f"/proc/{k}/cmdline").read_bytes().split(b"\0")
            comm = Path(f"/proc/{k}/comm").read_text().strip()
        except OSError:
            continue
        if (comm in (STANDBY_LOADING, STANDBY_READY)) != standby:
            continue
        for part in parts:
            if part.startswith(b"splatblox_ros.nodes."):
                out[part.decode().rsplit(".", 1)[1]] = int(k)
    return out


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def rss_parts_mb(pid: int) -> tuple[float, float] | None:
    """(RssAnon, RssShmem) of ``pid`` [MB]: heap and stacks, and the shared-memory pages it touched."""
    try:
        fields = dict(line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in line)
        return int(fields["RssAnon"].split()[0]) / 1024.0, int(fields["RssShmem"].split()[0]) / 1024.0
    except (OSError, KeyError, ValueError, IndexError):
        return None


def parts_floors(parts: dict[str, list[tuple[float, float, float]]], t0: float, duration_s: float, warmup_s: float,
                 bucket_s: float) -> dict:
    """node -> the floors (lowest samples) of RssAnon and RssShmem [MB] in the first bucket after the
    warm-up and in the last bucket, with every sample ``[t - t0, anon, shm]``."""
    out = {}
    for node, samples in sorted(parts.items()):
        first = [(a, sh) for t, a, sh in samples if warmup_s <= t - t0 < warmup_s + bucket_s]
        last = [(a, sh) for t, a, sh in samples if t - t0 >= duration_s - bucket_s]
        if not first or not last:
            continue
        out[node] = {"anon_mb": [round(min(a for a, _ in first), 2), round(min(a for a, _ in last), 2)],
                     "shm_mb": [round(min(sh for _, sh in first), 2), round(min(sh for _, sh in last), 2)],
                     "samples": [[round(t - t0, 1), round(a, 2), round(sh, 2)] for t, a, sh in samples]}
    return out


def p95(values: list[float]) -> float:
    if not values:
        return float("nan")
    s = sorted(values)
    return s[min(len(s) - 1, int(round(0.95 * (len(s) - 1))))]


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).resolve().parents[2]).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


class Listener:
    """/fused_esdf receipts (wall time, latency in sim time) and the newest /diagnostics per node."""

    def __init__(self) -> None:
        import rclpy  # noqa: PLC0415 - rclpy only in the listener (the report side needs no ROS)
        from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415 - rclpy only in the listener (the report side needs no ROS)
        from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415 - rclpy only in the listener (the report side needs no ROS)
        from rclpy.node import Node  # noqa: PLC0415 - rclpy only in the listener (the report side needs no ROS)
        from rclpy.parameter import Parameter  # noqa: PLC0415 - rclpy only in the listener (the report side needs no ROS)
        from sensor_msgs.msg import PointCloud2  # noqa: PLC0415 - rclpy only in the listener (the report side needs no ROS)

        from splatblox_ros.convert.time import stamp_to_ns  # noqa: PLC0415 - rclpy only in the listener (the report side needs no ROS)
        from splatblox_ros.ros.qos import MAP_QOS  # noqa: PLC0415 - rclpy only in the listener (the report side needs no ROS)

        self._ctx = rclpy.Context()
        rclpy.init(context=self._ctx)
        self.node = Node("splatblox_soak", context=self._ctx,
                         parameter_overrides=[Parameter("use_sim_time", value=True)])
        self.fused: list[tuple[float, float]] = []  # (wall time, latency [s])
        self.diag: dict[str, dict[str, str]] = {}
        self._lock = threading.Lock()

        def on_fused(msg) -> None:
            now = self.node.get_clock().now().nanoseconds
            with self._lock:
                self.fused.append((time.monotonic(), (now - stamp_to_ns(msg.header.stamp)) * 1e-9))

        def on_diag(msg) -> None:
            for st in msg.status:
                if st.name.startswith("splatblox/"):
                    self.diag[st.name.split("/", 1)[1]] = {kv.key: kv.value for kv in st.values} | {"_message": st.message}

        self.node.create_subscription(PointCloud2, "/fused_esdf", on_fused, MAP_QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
        self._exec = SingleThreadedExecutor(context=self._ctx)
        self._exec.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self._ctx.ok():
            self._exec.spin_once(timeout_sec=0.1)

    def close(self) -> None:
        import rclpy  # noqa: PLC0415 - rclpy only in the listener (the report side needs no ROS)

        self._stop.set()
        self._thread.join(timeout=5)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._ctx)


def evaluate(rss: dict[str, list[tuple[float, float]]], fused: list[tuple[float, float]], t0: float, duration_s: float,
             warmup_s: float, bucket_s: float, restarts: int, drops: dict, max_rss_growth: float = 0.02) -> dict:
    """Every figure and check from the samples (times are time.monotonic(); ``t0`` the start)."""
    half = bucket_s / 2.0
    out: dict = {"rss": {}, "buckets": [], "checks": {}}
    n_buckets = int((duration_s - warmup_s) // bucket_s)
    for node, samples in sorted(rss.items()):
        start = [mb for t, mb in samples if warmup_s <= t - t0 < warmup_s + half]
        end = [mb for t, mb in samples if t - t0 >= duration_s - half]
        after = [(t - t0, mb) for t, mb in samples if t - t0 >= warmup_s]
        if not start or not end or len(after) < 3:
            out["rss"][node] = {"start_mb": None, "end_mb": None, "growth": None}
            continue
        # Growth = the Theil-Sen trend (median of the pairwise slopes) of the RSS floor: the lowest
        # sample of each bucket after the warm-up, across that window, relative to the trend's start.
        # Arrays that come and go spike RSS by several MB (esdf_fusion 130-156 MB within 2 min) and a
        # trend through every sample followed those spikes, not a leak; a leak lifts the floor.
        floors = []
        for i in range(n_buckets):
            lo = warmup_s + i * bucket_s
            inside = [mb for t, mb in after if lo <= t < lo + bucket_s]
            if inside:
                floors.append((lo + bucket_s / 2.0, min(inside)))
        growth = None
        if len(floors) >= 2:
            ts, mbs = np.array(floors).T
            slope, icpt, _, _ = stats.theilslopes(mbs, ts)
            growth = round(float(slope * (duration_s - warmup_s) / (slope * warmup_s + icpt)), 4)
        out["rss"][node] = {"start_mb": round(statistics.median(start), 1), "end_mb": round(statistics.median(end), 1),
                            "growth": growth, "max_mb": round(max(mb for _, mb in samples), 1),
                            "floors_mb": [round(mb, 1) for _, mb in floors],
                            "samples": [[round(t - t0, 1), round(mb, 1)] for t, mb in samples]}
    for i in range(n_buckets):
        lo = t0 + warmup_s + i * bucket_s
        inside = [lat for t, lat in fused if lo <= t < lo + bucket_s]
        out["buckets"].append({"start_s": round(warmup_s + i * bucket_s, 1), "messages": len(inside),
                               "rate_hz": round(len(inside) / bucket_s, 2), "latency_p95_s": round(p95(inside), 3),
                               "latency_median_s": round(statistics.median(inside), 3) if inside else None})
    rates = [b["rate_hz"] for b in out["buckets"]]
    med = statistics.median(rates) if rates else 0.0
    growths = {n: r["growth"] for n, r in out["rss"].items()}
    out["checks"] = {
        "rss_growth_below_limit": bool(growths) and all(g is not None and g < max_rss_growth for g in growths.values()),
        "rate_no_bucket_below_80pct_of_median": bool(rates) and med > 0 and min(rates) >= RATE_MIN_FRACTION * med,
        "no_restarts": restarts == 0,
    }
    out["rate_median_hz"] = round(med, 2)
    out["rate_min_hz"] = round(min(rates), 2) if rates else None
    out["restarts"] = restarts
    out["rss_growth_limit"] = max_rss_growth
    out["drops"] = drops
    out["passed"] = all(out["checks"].values())
    return out


def markdown(res: dict) -> str:
    lines = [f"Soak: {res['minutes']:g} min of `{res['bag']}` looped at rate {res['rate']} (warm-up {res['warmup_min']:g} min, "
             f"buckets of {res['bucket_s']:g} s), commit {res['commit']}, {res['machine']}, load average at the end "
             f"{res['loadavg']}.", "",
             "| node | RSS after warm-up [MB] | RSS at the end [MB] | growth | max [MB] |", "|---|---|---|---|---|"]
    for node, r in res["rss"].items():
        g = "n/a" if r["growth"] is None else f"{100 * r['growth']:+.2f} %"
        lines.append(f"| {node} | {r['start_mb']} | {r['end_mb']} | {g} | {r.get('max_mb')} |")
    if res.get("rss_parts"):
        lines += ["", "Floors of the first and the last judged bucket [MB]: "
                  + "; ".join(f"{n} heap {p['anon_mb'][0]} -> {p['anon_mb'][1]}, shared memory {p['shm_mb'][0]} -> "
                              f"{p['shm_mb'][1]}" for n, p in res["rss_parts"].items()) + "."]
    if res.get("standby_rss_mb"):
        lines += ["", "The launcher's standbys (a process per node that waits with its imports done; not judged), RSS "
                  "median [MB]: " + ", ".join(f"{n} {mb}" for n, mb in res["standby_rss_mb"].items()) + "."]
    lines += ["", "| bucket start [s] | /fused_esdf [Hz] | latency p95 [s] | latency median [s] |", "|---|---|---|---|"]
    for b in res["buckets"]:
        lines.append(f"| {b['start_s']:g} | {b['rate_hz']} | {b['latency_p95_s']} | {b['latency_median_s']} |")
    lines += ["", f"Rate median {res['rate_median_hz']} Hz, lowest bucket {res['rate_min_hz']} Hz; restarts {res['restarts']}; "
              f"drops at the end: {json.dumps(res['drops'], sort_keys=True) if res['drops'] else 'none'}.", "",
              "| check | result |", "|---|---|"]
    lines += [f"| {k} | {'pass' if v else 'FAIL'} |" for k, v in res["checks"].items()]
    lines += ["", f"RSS growth limit: {100 * res['rss_growth_limit']:g} % per node."]
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="splatblox-soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="how long the graph runs (after start-up)")
    ap.add_argument("--warmup-min", type=float, default=2.0, help="minutes before RSS and rate are judged")
    ap.add_argument("--bucket-s", type=float, default=60.0, help="rate / latency bucket [s] (the CI version: 15)")
    ap.add_argument("--max-rss-growth", type=float, default=0.02,
                    help="RSS growth limit per node over the judged window, a fraction (the CI version: 0.10)")
    ap.add_argument("--rate", type=float, default=1.0, help="bag replay rate")
    ap.add_argument("--bag", default=None, help="bag to loop (default: the bundled bags/sim_s3_seed0)")
    ap.add_argument("--out", type=Path, default=Path("soak_output"), help="soak.json, soak.md and the node logs")
    ap.add_argument("--startup-timeout", type=float, default=180.0, help="[s] for the first /fused_esdf")
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    from splatblox_ros.tools.demo import default_bag  # noqa: PLC0415 - the bundled bag's path

    bag = a.bag or str(default_bag())
    duration_s, warmup_s = a.minutes * 60.0, a.warmup_min * 60.0
    if not (duration_s > warmup_s + a.bucket_s and a.bucket_s > 0):
        print("--minutes must exceed --warmup-min by at least one bucket", file=sys.stderr)
        return 2
    if not 0.0 < a.max_rss_growth < 1.0:
        print(f"--max-rss-growth must be a fraction in (0, 1), got {a.max_rss_growth}", file=sys.stderr)
        return 2
    a.out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    launcher = subprocess.Popen(
        [sys.executable, "-m", "splatblox_ros.tools.launch", "--bag", bag, "--loop", "--rate", str(a.rate),
         "--log-dir", str(a.out / "logs")],
        stdout=open(a.out / "launch.log", "w"), stderr=subprocess.STDOUT, env=env, start_new_session=True)  # noqa: SIM115
    listener = Listener()
    rss: dict[str, list[tuple[float, float]]] = defaultdict(list)
    parts: dict[str, list[tuple[float, float, float]]] = defaultdict(list)  # (t, RssAnon, RssShmem)
    standby_rss: dict[str, list[float]] = defaultdict(list)  # the launcher's waiting standbys (not judged)
    stopped = {"now": False}
    signal.signal(signal.SIGINT, lambda *_: stopped.update(now=True))
    try:
        end = time.monotonic() + a.startup_timeout
        while not listener.fused and time.monotonic() < end and launcher.poll() is None and not stopped["now"]:
            time.sleep(0.5)
        if not listener.fused:
            print(f"no /fused_esdf within {a.startup_timeout:.0f} s (see {a.out / 'launch.log'})", file=sys.stderr)
            return 1
        t0 = time.monotonic()
        print(f"[splatblox-soak] graph up; running {a.minutes:g} min (warm-up {a.warmup_min:g} min)", flush=True)
        next_report = t0 + 60.0
        while time.monotonic() - t0 < duration_s and launcher.poll() is None and not stopped["now"]:
            now = time.monotonic()
            for node, pid in child_pids(launcher.pid).items():
                mb = rss_mb(pid)
                if mb is not None:
                    rss[node].append((now, mb))
                anon_shm = rss_parts_mb(pid)
                if anon_shm is not None:
                    parts[node].append((now, *anon_shm))
            for node, pid in standby_pids(launcher.pid).items():
                mb = rss_mb(pid)
                if mb is not None:
                    standby_rss[node].append(mb)
            if now >= next_report:
                n = sum(1 for t, _ in listener.fused if t > now - 60.0)
                print(f"[splatblox-soak] {(now - t0) / 60:.0f} min: /fused_esdf {n / 60.0:.1f} Hz over the last minute", flush=True)
                next_report += 60.0
            time.sleep(min(SAMPLE_S, a.bucket_s / 5.0))
        elapsed = time.monotonic() - t0
        drops = {node: {k.split("/", 1)[1]: int(v) for k, v in d.items() if k.startswith("dropped/") and v.isdigit()}
                 for node, d in listener.diag.items()}
        drops = {n: d for n, d in drops.items() if d}
    finally:
        launcher.send_signal(signal.SIGINT)
        try:
            launcher.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(launcher.pid, signal.SIGKILL)
            launcher.wait()
        listener.close()
    restarts = (a.out / "launch.log").read_text(errors="replace").count("restarted '")
    res = evaluate(rss, listener.fused, t0, min(duration_s, elapsed), warmup_s, a.bucket_s, restarts, drops,
                   a.max_rss_growth)
    res.update(minutes=a.minutes, warmup_min=a.warmup_min, bucket_s=a.bucket_s, rate=a.rate, bag=str(bag), commit=_commit(),
               machine=f"{platform.node()} {platform.machine()}, {os.cpu_count()} CPUs",
               loadavg=" ".join(f"{x:.1f}" for x in os.getloadavg()), completed=elapsed >= duration_s - 1.0,
               rss_parts=parts_floors(parts, t0, min(duration_s, elapsed), warmup_s, a.bucket_s),
               standby_rss_mb={n: round(statistics.median(v), 1) for n, v in sorted(standby_rss.items())})
    res["passed"] = res["passed"] and res["completed"]
    (a.out / "soak.json").write_text(json.dumps(res, indent=1))
    md = markdown(res)
    (a.out / "soak.md").write_text(md)
    print(md)
    return 0 if res["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
