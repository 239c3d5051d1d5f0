"""One range check for every config dataclass of the package (ROS-free)."""

from __future__ import annotations

import math


def check_range(name: str, value, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                hi_open: bool = False, unit: str = "") -> None:
    """Raise ``ValueError("<name> must be in [lo, hi] <unit>, got <value>")`` unless ``value`` is a
    finite number (not a bool) within the bounds; ``None`` leaves a side unbounded, ``lo_open`` /
    ``hi_open`` exclude the bound itself. The message names the parameter and the allowed range, as
    the nodes report it at start-up."""
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        left = ("(" if lo_open else "[") + ("-inf" if lo is None else str(lo))
        right = ("inf" if hi is None else str(hi)) + (")" if hi_open else "]")
        raise ValueError(f"{name} must be in {left}, {right}{' ' + unit if unit else ''}, got {value!r}")
