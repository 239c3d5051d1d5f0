"""Tables of trials: which (scenario, method, variant, seed) combinations a benchmark run is made of.

A :class:`Job` is one trial's recipe (plain data, so it can go to a worker process). The tables
(seeds: the test range of ``config.TEST_SEEDS`` / ``TEST_SEEDS_LONG`` unless told otherwise):

- ``short``: S1-S4 x methods x seeds (the paper's Table I).
- ``long``: L1-L2 x methods x seeds, waypoints every 25 m (Table II).
- ``fraction``: S3 (or ``scenarios``, e.g. T1's thin structures), ours with sample fraction 0, 0.25,
  0.5, 0.75, 1 (ablation).
- ``depth``: S3, ours_all with front grid depth 1, 2, 3, 4 m (ablation).
- ``optimisation``: S1-S4, ours_all with the GSplat optimisation off (ablation: the shipped method
  optimises).
- ``robustness``: S1-S4, ours_all with the segmentation corrupted (``CORRUPTIONS``: flipped classes,
  blurred boundaries, persistent wrong-class blobs), each with the GSplat optimisation on (shipped)
  and off, so the table shows what the optimisation does under each corruption (issue #16).
- ``thin``: T1 (thin rigid stakes and a wire fence with a gap among grass) x methods.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace

from splatblox_ros.navbench.config import (
    EXTRA_SCENARIOS,
    LONG_RANGE,
    METHODS,
    SHORT_RANGE,
    BenchConfig,
    CorruptionConfig,
)
from splatblox_ros.navbench.metrics import TrialResult

TABLES = ("short", "long", "fraction", "depth", "optimisation", "robustness", "thin")
ABLATION_TABLES = ("fraction", "depth", "optimisation", "robustness")
FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)
DEPTHS = (1.0, 2.0, 3.0, 4.0)
#: the robustness table's corruptions by name (``--corruptions``); blobs: persistent wrong-class blobs (issue #16)
CORRUPTIONS = {"flip10": CorruptionConfig(flip_fraction=0.1), "flip30": CorruptionConfig(flip_fraction=0.3),
               "blur4": CorruptionConfig(blur_px=4), "blobs": CorruptionConfig(blob_count=4)}


@dataclass(frozen=True)
class Job:
    """One trial to run: ``table`` it belongs to, ``variant`` label within the table."""

    table: str
    scenario: str
    method: str
    seed: int
    cfg: BenchConfig
    variant: str = ""


def jobs_for(table: str, cfg: BenchConfig, seeds: Sequence[int], scenarios: Iterable[str] | None = None,
             methods: Iterable[str] | None = None, corruptions: Iterable[str] | None = None) -> list[Job]:
    """The jobs of one table (see the module docstring) over ``seeds``; ``scenarios`` / ``methods`` /
    ``corruptions`` (names in ``CORRUPTIONS``, robustness only) filter (for ``fraction`` / ``depth``,
    ``scenarios`` replaces S3)."""
    if table not in TABLES:
        raise ValueError(f"table must be one of {TABLES}, got {table!r}")
    corruptions = tuple(CORRUPTIONS if corruptions is None else corruptions)
    unknown = [c for c in corruptions if c not in CORRUPTIONS]
    if unknown:
        raise ValueError(f"corruptions must be among {tuple(CORRUPTIONS)}, got {unknown}")
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("seeds must not be empty")
    methods = tuple(METHODS if methods is None else methods)
    out: list[Job] = []

    def pick(names: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(s for s in names if scenarios is None or s in scenarios)

    if table in ("short", "long", "thin"):
        names = pick({"short": SHORT_RANGE, "long": LONG_RANGE, "thin": EXTRA_SCENARIOS}[table])
        for sc in names:  # scenario-major, seed-middle: a partial run still covers every method
            for seed in seeds:
                out += [Job(table, sc, m, seed, cfg) for m in methods]
    elif table in ("fraction", "depth"):
        names = ("S3",) if scenarios is None else tuple(scenarios)
        values = FRACTIONS if table == "fraction" else DEPTHS
        for v in values:
            if table == "fraction":
                c, method, label = replace(cfg, method=replace(cfg.method, sample_fraction=v)), "ours", f"sample fraction {v:g}"
            else:
                c, method, label = replace(cfg, method=replace(cfg.method, front_depth=v)), "ours_all", f"front depth {v:g} m"
            out += [Job(table, sc, method, seed, c, label) for sc in names for seed in seeds]
    elif table == "optimisation":
        c = replace(cfg, method=replace(cfg.method, optimisation=False))
        out += [Job(table, sc, "ours_all", seed, c, "optimisation off") for sc in pick(SHORT_RANGE) for seed in seeds]
    else:
        for name in corruptions:
            corr = CORRUPTIONS[name]
            for opt in (True, False):
                c = replace(cfg, method=replace(cfg.method, corruption=corr, optimisation=opt))
                label = corr.label() if opt else f"{corr.label()}, optimisation off"
                for sc in pick(SHORT_RANGE):
                    out += [Job(table, sc, "ours_all", seed, c, label) for seed in seeds]
    return out


def run_job(job: Job) -> tuple[Job, TrialResult]:
    """Run one job (in this process); torch uses one thread (the machine is shared)."""
    import torch  # noqa: PLC0415 - only where a trial runs

    torch.set_num_threads(1)
    from splatblox_ros.navbench.runner import make_trial, run_trial  # noqa: PLC0415 - after torch.set_num_threads(1), and only where a trial runs

    trial = make_trial(job.scenario, job.seed, job.method, job.cfg, variant=job.variant)
    try:
        return job, run_trial(trial)
    except Exception as exc:  # noqa: BLE001 - a crashed trial is reported as such, the run goes on
        return job, TrialResult(job.scenario, job.seed, job.method, job.cfg.robot, "error", f"{type(exc).__name__}: {exc}",
                                0.0, 0.0, 0.0, 0.0, variant=job.variant)


def run_jobs(jobs: list[Job], jobs_in_parallel: int = 1,
             on_result: Callable[[Job, TrialResult], None] | None = None) -> list[tuple[Job, TrialResult]]:
    """Run every job (in order, or with a process pool of ``jobs_in_parallel``); ``on_result`` is
    called as each finishes (the progress bar). Returns (job, result) pairs in job order."""
    done: list[tuple[Job, TrialResult]] = []
    if jobs_in_parallel <= 1:
        for j in jobs:
            pair = run_job(j)
            done.append(pair)
            if on_result:
                on_result(*pair)
        return done

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    with ProcessPoolExecutor(jobs_in_parallel, mp_context=mp.get_context("spawn")) as pool:
        futs = {pool.submit(run_job, j): i for i, j in enumerate(jobs)}
        by_index = {}
        for f in as_completed(futs):
            pair = f.result()
            by_index[futs[f]] = pair
            if on_result:
                on_result(*pair)
    return [by_index[i] for i in range(len(jobs))]


class Progress:
    """A progress line: trials done / total, elapsed and remaining time, running SR per method."""

    def __init__(self, total: int, stream, tty: bool | None = None) -> None:
        self.total = total
        self.stream = stream
        self.tty = stream.isatty() if tty is None else tty
        self.done = 0
        self.ok: dict[str, list[int]] = {}
        self.t0 = time.monotonic()

    def line(self, job: Job, res: TrialResult) -> str:
        self.done += 1
        key = job.method if not job.variant else f"{job.method} ({job.variant})"
        s = self.ok.setdefault(key, [0, 0])
        s[0] += int(res.success)
        s[1] += 1
        el = time.monotonic() - self.t0
        eta = el / self.done * (self.total - self.done)
        width = 24
        fill = int(round(width * self.done / max(self.total, 1)))
        rates = "  ".join(f"{k} {100 * a / b:.0f}%" for k, (a, b) in self.ok.items())
        return (f"[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} trials, {el / 60:.1f} min, "
                f"~{eta / 60:.1f} min left | {job.table} {job.scenario} {key} seed {job.seed}: {res.outcome} | SR {rates}")

    def __call__(self, job: Job, res: TrialResult) -> None:
        text = self.line(job, res)
        if self.tty:
            self.stream.write("\r\x1b[2K" + text)
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
