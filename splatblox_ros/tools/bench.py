"""``splatblox-bench [NAME ...] [--json FILE] [--list] [--repeats N] [--data DIR]``: run registered benchmarks.

Each benchmark's ``run`` and ``reference`` callables are timed alternately (so both see the same
machine load) and reported as medians; ``ratio`` = median_ms / reference_ms. A benchmark whose data
are absent (``benchmarks.Skipped``, e.g. the KITTI frames of ``frame.*``) is listed as skipped with
the reason, in the table and the JSON (``{"name", "skipped"}``). Exit code 0 when every benchmark
that could run ran, 1 when one failed (or its module did not import), 2 for an unknown name.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

from splatblox_ros.benchmarks import DATA_ENV, Skipped, load_all


def machine_info() -> dict:
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        import torch  # noqa: PLC0415 - optional torch, for the machine description

        threads = torch.get_num_threads()
    except ImportError:
        threads = None
    return {"cores": os.cpu_count(), "cpu": model, "torch_threads": threads, "python": platform.python_version()}


def _time_ms(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return (time.perf_counter() - t0) * 1e3


def run_one(b, repeats: int | None = None) -> dict:
    run, ref = b.setup()
    n = repeats or b.repeats
    for _ in range(b.warmup):
        run()
        ref()
    ts, rs = [], []
    for _ in range(n):
        rs.append(_time_ms(ref))
        ts.append(_time_ms(run))
    med, rmed = statistics.median(ts), statistics.median(rs)
    return {
        "name": b.name,
        "median_ms": round(med, 4),
        "p90_ms": round(sorted(ts)[min(n - 1, int(0.9 * n))], 4),
        "reference": b.reference,
        "reference_ms": round(rmed, 4),
        "ratio": round(med / rmed, 3) if rmed > 0 else None,
        "target_ms": b.target_ms,
        "meets_target": None if b.target_ms is None else med <= b.target_ms,
        "repeats": n,
        "machine": machine_info(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="splatblox-bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", help="benchmarks (or area prefixes) to run; all by default")
    ap.add_argument("--json", help="write the records to this file")
    ap.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    ap.add_argument("--repeats", type=int, default=None, help="override each benchmark's repeat count")
    ap.add_argument("--data", metavar="DIR", default=None,
                    help=f"real data (a folder with kitti_object/, or KITTI object data itself); default ${DATA_ENV} "
                    "or ../shared/data; benchmarks whose data are absent are skipped")
    a = ap.parse_args(argv)
    if a.data is not None:
        if not os.path.isdir(a.data):
            print(f"--data {a.data}: not a folder", file=sys.stderr)
            return 2
        os.environ[DATA_ENV] = os.path.abspath(a.data)
    # benchmark names are "<module>.<case>": import only the modules that were asked for
    reg, import_errors = load_all(sorted({n.split(".", 1)[0] for n in a.names}) if a.names else None)
    if a.list:
        for b in reg.values():
            print(f"{b.name:40s} [{b.area}] reference: {b.reference}")
        return 0
    names = list(reg) if not a.names else [n for n in reg if any(n == s or n.startswith(s) or reg[n].area == s for s in a.names)]
    unknown = [s for s in a.names if not any(n == s or n.startswith(s) or reg[n].area == s for n in reg)]
    if unknown:
        print(f"unknown benchmark(s): {unknown}; see --list", file=sys.stderr)
        return 2
    records = [{"name": f"{m}.*", "error": f"import failed: {e}"} for m, e in import_errors.items()]
    for r in records:
        print(f"{r['name']:40s} FAILED: {r['error']}", file=sys.stderr)
    print(f"{'benchmark':40s} {'median ms':>10s} {'ref ms':>9s} {'ratio':>8s} {'target':>8s}  reference")
    for n in names:
        try:
            r = run_one(reg[n], a.repeats)
        except Skipped as why:
            print(f"{n:40s} skipped: {why}", flush=True)
            records.append({"name": n, "skipped": str(why), "reference": reg[n].reference})
            continue
        except Exception as exc:  # noqa: BLE001 - one failing benchmark must not hide the others
            print(f"{n:40s} FAILED: {type(exc).__name__}: {exc}", file=sys.stderr)
            records.append({"name": n, "error": f"{type(exc).__name__}: {exc}"})
            continue
        records.append(r)
        tgt = "-" if r["target_ms"] is None else f"{r['target_ms']:g}{'' if r['meets_target'] else '!'}"
        print(f"{n:40s} {r['median_ms']:10.2f} {r['reference_ms']:9.3f} {r['ratio']:8.2f} {tgt:>8s}  {r['reference']}", flush=True)
    failed, skipped = sum("error" in r for r in records), sum("skipped" in r for r in records)
    print(f"{len(records) - failed - skipped} ran, {skipped} skipped, {failed} failed", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(records, f, indent=2)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
