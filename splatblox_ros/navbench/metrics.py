"""Trial outcomes and the paper's metrics.

- **SR** (success rate, %): the robot reached the goal without touching a rigid object.
- **FR** (freezing rate, %): the robot got stuck or oscillated for more than 10 s (no progress
  toward the goal for ``freeze_time_s``; method-independent, judged from the true trajectory).
- **NTL** (normalised trajectory length): path length over the straight-line start-goal distance,
  successful trials only.
- **TRG** (time to reach the goal, s): successful trials only.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

OUTCOMES = ("reached", "collision", "frozen", "timeout", "error")


class FreezeMonitor:
    """Frozen when the best distance to the goal has not shrunk by ``progress`` metres for
    ``window_s`` seconds (stuck in place, or oscillating without getting closer)."""

    def __init__(self, window_s: float, progress: float) -> None:
        self.window_ns = int(round(window_s * 1e9))
        self.progress = progress
        self._best = math.inf
        self._t_best: int | None = None

    def update(self, now_ns: int, dist_to_goal: float) -> bool:
        if self._t_best is None or dist_to_goal <= self._best - self.progress:
            self._best, self._t_best = dist_to_goal, now_ns
            return False
        return now_ns - self._t_best > self.window_ns


@dataclass
class TrialResult:
    """One trial.

    Attributes:
        scenario, seed, method, robot: what ran.
        outcome: one of ``OUTCOMES``; ``detail`` says more (the object hit, the freeze place).
        time_s: [s] simulated time at the end; path_length: [m] travelled (true trajectory);
        straight_line: [m] start-goal distance; wall_s: [s] wall time of the trial.
        trajectory: [T, 3] (t [s], x, y) subsampled true poses (for figures; not in the JSON records).
        stage_ms: median wall time per pipeline stage [ms]; stage_runs: updates per stage.
    """

    scenario: str
    seed: int
    method: str
    robot: str
    outcome: str
    detail: str
    time_s: float
    path_length: float
    straight_line: float
    wall_s: float
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)
    stage_ms: dict = field(default_factory=dict)
    stage_runs: dict = field(default_factory=dict)
    variant: str = ""

    @property
    def success(self) -> bool:
        return self.outcome == "reached"

    @property
    def frozen(self) -> bool:
        return self.outcome == "frozen"

    @property
    def ntl(self) -> float:
        return self.path_length / self.straight_line if self.straight_line > 0 else math.nan

    def record(self) -> dict:
        d = asdict(self)
        d.pop("trajectory")
        d["ntl"] = self.ntl
        return d


@dataclass
class Summary:
    """Aggregate of the trials of one (scenario, method[, variant]) cell; sr, fr in percent."""

    scenario: str
    method: str
    robot: str
    trials: int
    sr: float
    fr: float
    ntl: float | None
    trg: float | None
    collisions: int
    timeouts: int
    variant: str = ""

    def record(self) -> dict:
        d = {"scenario": self.scenario, "method": self.method, "robot": self.robot, "trials": self.trials,
             "sr": self.sr, "fr": self.fr, "ntl": self.ntl, "trg": self.trg, "collisions": self.collisions,
             "timeouts": self.timeouts}
        if self.variant:
            d["variant"] = self.variant
        return d


def summarise(results: list[TrialResult]) -> Summary:
    """SR / FR [%], mean NTL and TRG over successful trials (None when none succeeded)."""
    if not results:
        raise ValueError("summarise needs at least one trial")
    r0 = results[0]
    n = len(results)
    ok = [r for r in results if r.success]
    return Summary(
        r0.scenario, r0.method, r0.robot, n,
        sr=100.0 * len(ok) / n,
        fr=100.0 * sum(r.frozen for r in results) / n,
        ntl=float(np.mean([r.ntl for r in ok])) if ok else None,
        trg=float(np.mean([r.time_s for r in ok])) if ok else None,
        collisions=sum(r.outcome == "collision" for r in results),
        timeouts=sum(r.outcome == "timeout" for r in results),
        variant=r0.variant,
    )


def group(results: list[TrialResult]) -> dict[tuple[str, str, str], list[TrialResult]]:
    """Trials by (scenario, method, variant), in first-seen order."""
    out: dict[tuple[str, str, str], list[TrialResult]] = {}
    for r in results:
        out.setdefault((r.scenario, r.method, r.variant), []).append(r)
    return out
