"""``/diagnostics`` for a node: input rates, per-stage processing times, drops, free-form values."""

from __future__ import annotations

import time
from collections import defaultdict, deque

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

OK, WARN, ERROR, STALE = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE


class Diagnostics:
    """Collects counters and timings; publishes one DiagnosticStatus named ``name`` at ``period_s``."""

    def __init__(self, node: Node, name: str, period_s: float = 1.0, window: int = 50) -> None:
        self._node = node
        self._name = name
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._ticks: dict[str, deque] = defaultdict(lambda: deque(maxlen=window))
        self._timings: dict[str, deque] = defaultdict(lambda: deque(maxlen=window))
        self.drops: dict[str, int] = defaultdict(int)
        self._values: dict[str, str] = {}
        self._level, self._message = OK, "ok"
        self._timer = node.create_timer(period_s, self.publish)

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

    def publish(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        st = DiagnosticStatus(level=self._level, name=f"splatblox/{self._name}", message=self._message,
                              hardware_id=self._node.get_fully_qualified_name())
        st.values = [KeyValue(key=k, value=v) for k, v in self.summary().items()]
        msg.status = [st]
        self._pub.publish(msg)
