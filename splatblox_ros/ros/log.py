"""Throttled logging per cause: a malformed message stream logs once per cause per period."""

from __future__ import annotations

import time


class Throttled:
    """``warn(cause, msg)`` logs at most once per ``period_s`` for each distinct ``cause``."""

    def __init__(self, logger, period_s: float = 5.0) -> None:
        self._logger = logger
        self._period = period_s
        self._last: dict[str, float] = {}
        self.counts: dict[str, int] = {}

    def _due(self, cause: str) -> bool:
        self.counts[cause] = self.counts.get(cause, 0) + 1
        now = time.monotonic()
        last = self._last.get(cause)
        if last is not None and now - last < self._period:
            return False
        self._last[cause] = now
        return True

    def warn(self, cause: str, msg: str) -> None:
        if self._due(cause):
            n = self.counts[cause]
            self._logger.warning(f"{msg}" + (f" ({n} so far)" if n > 1 else ""))

    def error(self, cause: str, msg: str) -> None:
        if self._due(cause):
            self._logger.error(msg)
