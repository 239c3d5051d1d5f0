"""The validation helpers every config dataclass of the package uses (ROS-free).

Each raises ``ValueError`` with a message that starts with the parameter's name, so that
``ros.params.config_error`` can name the full parameter at a node's start-up.
"""

from __future__ import annotations

import math
from collections.abc import Collection

import numpy as np


def check_range(name: str, value, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                hi_open: bool = False, unit: str = "", integer: bool = False, hint: str = "") -> None:
    """Raise ``ValueError("<name> must be in [lo, hi] <unit>, got <value>")`` unless ``value`` is a
    finite number (not a bool; numpy scalars count) within the bounds; ``None`` leaves a side
    unbounded, ``lo_open`` / ``hi_open`` exclude the bound itself. ``integer`` also requires an
    integer (``"<name> must be an integer in ..."``); ``hint`` is appended in parentheses (where a
    bound comes from, what to do). The message names the parameter and the allowed range, as the
    nodes report it at start-up."""
    kinds = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    ok = isinstance(value, kinds) and not isinstance(value, bool | np.bool_) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        left = ("(" if lo_open else "[") + ("-inf" if lo is None else str(lo))
        right = ("inf" if hi is None else str(hi)) + (")" if hi_open else "]")
        raise ValueError(f"{name} must be {'an integer ' if integer else ''}in {left}, {right}"
                         f"{' ' + unit if unit else ''}, got {value!r}{f' ({hint})' if hint else ''}")


def check_choice(name: str, value, choices: Collection, *, hint: str = "") -> None:
    """Raise ``ValueError("<name> must be one of [<choices>], got <value>")`` unless ``value`` is one
    of ``choices`` (names of backends, runtimes, models); ``hint`` is appended in parentheses."""
    try:
        ok = value in choices
    except (TypeError, ValueError):  # unhashable against a set or dict; an array's ambiguous ==
        ok = False
    if not ok:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}{f' ({hint})' if hint else ''}")
