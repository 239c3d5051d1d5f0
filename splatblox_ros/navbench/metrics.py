"""Trial outcomes and the paper's metrics.

- **SR** (success rate, %): the robot reached the goal without touching a rigid object.
- **FR** (freezing rate, %): the robot got stuck or oscillated for more than 10 s
  (:class:`FreezeMonitor`, judged from the true trajectory, the same for every method), or the
  follower itself declared the mission failed. A detour is not a freeze.
- **NTL** (normalised trajectory length), as the paper: path length over the straight-line
  start-goal distance, for a path that reaches the goal (the tables: successful trials only). A
  per-trial record of a trial that did not reach the goal counts the rest of the way as the straight
  line from where it ended to the goal (``TrialResult.ntl``: a lower bound of what it would have
  needed), so every record has one.
- **TRG** (time to reach the goal, s): successful trials only.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, field

import numpy as np

OUTCOMES = ("reached", "collision", "frozen", "timeout", "error")


class FreezeMonitor:
    """Frozen = stuck or oscillating for ``window_s`` (the paper's 10 s), judged on the true trajectory.

    Only the robot's own motion counts, not the distance to the goal, so a detour that leads away
    from the goal is not a freeze:

    - **stuck**: every position of the last ``window_s`` lies within ``stuck_radius`` of the
      window's first position (standing still, creeping, or turning in place back and forth: the
      reason says which, from the heading travelled);
    - **oscillating**: the path travelled in the window is at least ``oscillation_ratio`` times the
      diameter of the region it stayed in (back and forth, or circling, without net travel along
      its own path: 1.5 round trips or more at the default 3). A straight or curved detour has a
      ratio near 1; driving into a dead end and back out, about 2.

    ``update`` returns the reason ("" while not frozen). Positions are kept every ``sample_period_s``
    (the path length uses every update).
    """

    def __init__(self, window_s: float, stuck_radius: float, oscillation_ratio: float,
                 sample_period_s: float = 0.1) -> None:
        if window_s <= 0 or stuck_radius <= 0 or oscillation_ratio <= 1 or sample_period_s <= 0:
            raise ValueError("FreezeMonitor needs window_s > 0, stuck_radius > 0, oscillation_ratio > 1, "
                             f"sample_period_s > 0; got {window_s}, {stuck_radius}, {oscillation_ratio}, {sample_period_s}")
        self.window_ns = int(round(window_s * 1e9))
        self.stuck_radius = stuck_radius
        self.ratio = oscillation_ratio
        self.sample_ns = int(round(sample_period_s * 1e9))
        self._samples: deque[tuple[int, float, float, float, float]] = deque()  # (t, x, y, path s, heading travel)
        self._last: tuple[int, float, float, float | None] | None = None
        self._s = 0.0
        self._turn = 0.0

    def update(self, now_ns: int, x: float, y: float, yaw: float | None = None) -> str:
        """Add the true pose at ``now_ns``; the freeze reason, or "" while the robot is not frozen."""
        if self._last is not None:
            _, lx, ly, lyaw = self._last
            self._s += math.hypot(x - lx, y - ly)
            if yaw is not None and lyaw is not None:
                self._turn += abs(math.remainder(yaw - lyaw, math.tau))
        self._last = (now_ns, x, y, yaw)
        if not self._samples or now_ns - self._samples[-1][0] >= self.sample_ns:
            self._samples.append((now_ns, x, y, self._s, self._turn))
        # keep exactly one sample at or before the window's start
        while len(self._samples) >= 2 and self._samples[1][0] <= now_ns - self.window_ns:
            self._samples.popleft()
        t0, x0, y0, s0, turn0 = self._samples[0]
        if now_ns - t0 < self.window_ns:
            return ""
        pts = np.array([(sx, sy) for _, sx, sy, _, _ in self._samples] + [(x, y)])
        r_first = float(np.max(np.hypot(pts[:, 0] - x0, pts[:, 1] - y0)))
        secs = (now_ns - t0) / 1e9
        if r_first <= self.stuck_radius:
            turned = self._turn - turn0
            if turned > math.pi / 2:
                return (f"turning in place: {turned:.1f} rad of heading change within {self.stuck_radius:g} m of "
                        f"({x0:.2f}, {y0:.2f}) for {secs:.0f} s")
            return f"stuck: within {self.stuck_radius:g} m of ({x0:.2f}, {y0:.2f}) for {secs:.0f} s"
        path = self._s - s0
        if path < self.ratio * r_first:  # the diameter is at least r_first: the ratio cannot be reached
            return ""
        d = pts[:, None, :] - pts[None, :, :]
        diameter = float(np.sqrt(np.max(np.einsum("ijk,ijk->ij", d, d))))
        if path >= self.ratio * diameter:
            return (f"oscillating: {path:.1f} m of travel within a region {diameter:.2f} m across near "
                    f"({x0:.2f}, {y0:.2f}) for {secs:.0f} s")
        return ""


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
        final_distance: [m] true distance from the end pose to the goal.
        odom_error: [m] odometry position error at the end (estimate minus truth).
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
    final_distance: float = math.nan
    odom_error: float = math.nan

    @property
    def success(self) -> bool:
        return self.outcome == "reached"

    @property
    def frozen(self) -> bool:
        return self.outcome == "frozen"

    @property
    def ntl(self) -> float:
        """Path length / straight-line distance; a trial that did not reach the goal adds the straight
        line from its end to the goal (the paper's NTL is that of successful trials only)."""
        if not self.straight_line > 0:
            return math.nan
        rest = 0.0 if self.success or not math.isfinite(self.final_distance) else self.final_distance
        return (self.path_length + rest) / self.straight_line

    @property
    def collisions(self) -> int:
        """Rigid contacts (a trial ends at the first)."""
        return int(self.outcome == "collision")

    @property
    def freeze_reason(self) -> str:
        return self.detail if self.frozen else ""

    def record(self) -> dict:
        """The per-trial JSON record: what ran, the outcome and why, the metrics."""
        d = asdict(self)
        d.pop("trajectory")
        d.update(ntl=self.ntl, collisions=self.collisions, freeze_reason=self.freeze_reason, success=self.success)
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
