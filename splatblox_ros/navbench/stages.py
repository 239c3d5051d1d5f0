"""Pipeline stages in simulated time: each node's update rate and latency, modelled.

A :class:`Stage` wraps one processing step (a mapper update, a fusion, a DWA cycle). It holds at
most one waiting input (the newest; a newer one replaces it, as keep-last-1 subscriptions do).
When the stage is free it starts on the waiting input, runs the step at once in wall time, and
makes the result available ``latency`` later in simulated time; until then it is busy and inputs
only replace the waiting one. So a stage's output rate is ``min(input rate, 1 / latency)``: the
rate the mapper achieves, not one update per tick. ``latency`` is either fixed or the wall time
the step took (``measured``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from splatblox_ros.core.units import NS


@dataclass
class StageStats:
    """Per-stage counters: runs, inputs dropped while busy, wall times [ms] of each run."""

    runs: int = 0
    dropped: int = 0
    wall_ms: list[float] = field(default_factory=list)


class Stage:
    """One modelled processing stage (see the module docstring).

    Args:
        name: for statistics.
        fn: ``fn(stamp_ns, payload) -> result``; called when the stage starts on an input.
        latency_s: [s] fixed latency (ignored when ``measured``).
        measured: use the wall time of each call as its latency.
    """

    def __init__(self, name: str, fn: Callable[[int, object], object], latency_s: float, measured: bool = False) -> None:
        self.name = name
        self.fn = fn
        self.latency_ns = int(round(latency_s * NS))
        self.measured = measured
        self.stats = StageStats()
        self._busy_until = -(1 << 62)
        self._waiting: tuple[int, int, object] | None = None  # (arrival ns, stamp ns, payload)
        self._ready: list[tuple[int, int, object]] = []  # (available ns, stamp ns, result)

    def submit(self, now_ns: int, stamp_ns: int, payload: object) -> None:
        """An input arrives at ``now_ns`` (its data stamped ``stamp_ns``)."""
        if self._waiting is not None:
            self.stats.dropped += 1
        self._waiting = (now_ns, stamp_ns, payload)

    def busy_at(self, now_ns: int) -> bool:
        """True while a started run has not finished by ``now_ns``."""
        return self._busy_until > now_ns

    def poll(self, now_ns: int) -> list[tuple[int, object]]:
        """Start on the waiting input if the stage is free by ``now_ns``; return the results
        available at ``now_ns`` as ``[(stamp_ns, result)]`` (oldest first)."""
        if self._waiting is not None and self._busy_until <= now_ns:
            arrived, stamp, payload = self._waiting
            self._waiting = None
            start = max(arrived, self._busy_until)
            t0 = time.perf_counter()
            result = self.fn(stamp, payload)
            wall = time.perf_counter() - t0
            self.stats.runs += 1
            self.stats.wall_ms.append(wall * 1e3)
            lat = int(round(wall * NS)) if self.measured else self.latency_ns
            self._busy_until = start + lat
            self._ready.append((self._busy_until, stamp, result))
        out = [(s, r) for (t, s, r) in self._ready if t <= now_ns]
        if out:
            self._ready = [x for x in self._ready if x[0] > now_ns]
        return out
