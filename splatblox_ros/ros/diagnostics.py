"""``/diagnostics`` for a node: input rates, per-stage processing times, drops, free-form values.

The publish timer runs on the steady (wall) clock, also under ``use_sim_time``: a frozen or
stopped ``/clock`` is exactly when the drop counters and "input lost" messages must still go out.
Sources (:meth:`Diagnostics.add_source`, e.g. the odometry buffer's) add values and, when they see
a problem, raise the level to WARN with their message in front of the node's own.

A subscriber does not wait a period for its first status: when one matches, a status goes out at
once and twice more ``REPEAT_S`` apart (Fast DDS may report the match a moment before the
subscriber takes samples). So a (re)started node is seen as soon as it is up and discovered, not
up to ``period_s`` later (the launcher's respawn check, issue #20); otherwise statuses come every
``period_s`` (also, from the start, with an RMW that has no match events).
"""

from __future__ import annotations

import time
from collections import defaultdict, deque
from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node

#: [s] between the statuses sent when a subscriber matches (see the module docstring)
REPEAT_S = 0.1
REPEATS = 2

OK, WARN, ERROR, STALE = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE


def _rank(level) -> int:
    """A DiagnosticStatus level (a one-byte ``bytes`` in rclpy) as an int, for ordering."""
    return level[0] if isinstance(level, bytes) else int(level)


class Diagnostics:
    """Collects counters and timings; publishes one DiagnosticStatus named ``name`` at ``period_s``."""

    def __init__(self, node: Node, name: str, period_s: float = 1.0, window: int = 50) -> None:
        self._node = node
        self._name = name
        try:
            self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10,
                                              event_callbacks=PublisherEventCallbacks(matched=self._on_matched))
        except UnsupportedEventTypeError:  # an RMW without match events: the first status comes with the timer
            self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._ticks: dict[str, deque] = defaultdict(lambda: deque(maxlen=window))
        self._timings: dict[str, deque] = defaultdict(lambda: deque(maxlen=window))
        self.drops: dict[str, int] = defaultdict(int)
        self._values: dict[str, str] = {}
        self._level, self._message = OK, "ok"
        self._sources: list[Callable[[], tuple[dict[str, str], str]]] = []
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = node.create_timer(period_s, self.publish, clock=self._steady)
        self._repeat_timer = node.create_timer(REPEAT_S, self._on_repeat, clock=self._steady)  # after a match
        self._repeat_timer.cancel()
        self._repeats_left = 0

    def expect(self, key: str, timeout_s: float, what: str) -> None:
        """Say "no <what> for N s" (WARN) when ``tick(key)`` has not come for ``timeout_s`` (wall
        time; counted from start-up until the first one)."""
        started = time.monotonic()

        def check() -> tuple[dict[str, str], str]:
            t = self._ticks.get(key)
            last = t[-1] if t else started
            silent = time.monotonic() - last
            if silent <= timeout_s:
                return {}, ""
            return {}, f"no {what} for {silent:.1f} s" if t else f"no {what} received yet ({silent:.1f} s)"

        self._sources.append(check)

    def add_source(self, fn: Callable[[], tuple[dict[str, str], str]]) -> None:
        """``fn() -> (values, problem)`` is merged into every status; a non-empty ``problem`` makes
        it at least WARN and leads its message."""
        self._sources.append(fn)

    def tick(self, key: str) -> None:
        """Count one event of ``key`` (e.g. a received message) for a rate estimate."""
        self._ticks[key].append(time.monotonic())

    def timing(self, stage: str, ms: float) -> None:
        self._timings[stage].append(float(ms))

    def drop(self, reason: str) -> None:
        self.drops[reason] += 1

    def set(self, key: str, value) -> None:
        self._values[key] = str(value)

    def status(self, level: int, message: str) -> None:
        self._level, self._message = level, message

    def rate(self, key: str) -> float:
        t = self._ticks.get(key)
        if not t or len(t) < 2:
            return 0.0
        span = time.monotonic() - t[0]
        return (len(t) - 1) / span if span > 0 else 0.0

    def summary(self) -> dict[str, str]:
        out = {}
        for k in self._ticks:
            out[f"rate/{k} [Hz]"] = f"{self.rate(k):.2f}"
        for k, v in self._timings.items():
            s = sorted(v)
            out[f"time/{k} median [ms]"] = f"{s[len(s) // 2]:.1f}"
        for k, v in self.drops.items():
            out[f"dropped/{k}"] = str(v)
        out.update(self._values)
        return out

    def current(self) -> tuple[int, str, dict[str, str]]:
        """The level, message and values that the next status will carry."""
        level, message, values = self._level, self._message, self.summary()
        problems = []
        for fn in self._sources:
            extra, problem = fn()
            values.update(extra)
            if problem:
                problems.append(problem)
        if problems:
            level = max(level, WARN, key=_rank)
            message = "; ".join([*problems, message])
        return level, message, values

    def _on_matched(self, info) -> None:
        """A ``/diagnostics`` subscriber matched (or left): it gets a status now and ``REPEATS`` more."""
        if info.current_count_change <= 0:
            return
        self.publish()
        self._repeats_left = REPEATS
        self._repeat_timer.reset()

    def _on_repeat(self) -> None:
        if self._repeats_left > 0:
            self._repeats_left -= 1
            self.publish()
        if self._repeats_left == 0:
            self._repeat_timer.cancel()

    def publish(self) -> None:
        level, message, values = self.current()
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        st = DiagnosticStatus(level=level, name=f"splatblox/{self._name}", message=message,
                              hardware_id=self._node.get_fully_qualified_name())
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg.status = [st]
        self._pub.publish(msg)
