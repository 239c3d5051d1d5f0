"""Benchmark registry. A benchmark is a set-up function decorated with :func:`benchmark` that
returns ``(run, reference_run)``: two callables timed alternately in the same process, so the ratio
survives the drift of absolute times on shared machines. Modules in this package register on import.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

#: Where benchmarks on real data find it: ``splatblox-bench --data DIR`` sets this variable (the
#: tests' fixtures read the same one); unset, ``../shared/data`` next to the repository.
DATA_ENV = "SPLATBLOX_SHARED_DATA"


class Skipped(Exception):
    """Raised by a benchmark's set-up when it cannot run on this machine (its data are absent): the
    harness lists it as skipped with this reason, and a skipped benchmark does not fail the run."""


def data_root() -> Path:
    """The real-data folder: ``$SPLATBLOX_SHARED_DATA`` or ``../shared/data`` next to the repository."""
    env = os.environ.get(DATA_ENV)
    return Path(env) if env else Path(__file__).resolve().parents[2].parent / "shared" / "data"


@dataclass(frozen=True)
class Benchmark:
    name: str
    setup: Callable[[], tuple[Callable[[], object], Callable[[], object]]]
    reference: str
    target_ms: float | None
    repeats: int
    warmup: int
    area: str


REGISTRY: dict[str, Benchmark] = {}


def benchmark(name: str, reference: str, target_ms: float | None = None, repeats: int = 15, warmup: int = 2):
    """Register ``setup`` under ``name``; ``reference`` says what the reference callable measures."""

    def deco(setup):
        if name in REGISTRY:
            raise ValueError(f"benchmark '{name}' registered twice")
        REGISTRY[name] = Benchmark(name, setup, reference, target_ms, repeats, warmup, setup.__module__.rsplit(".", 1)[-1])
        return setup

    return deco


def load_all(areas: list[str] | None = None) -> tuple[dict[str, Benchmark], dict[str, str]]:
    """Import the benchmark modules (all, or those named in ``areas``), registering their benchmarks.

    Returns the registry and ``{module: error}`` for modules that failed to import (reported by the
    harness as failed benchmarks, never hidden).
    """
    import importlib
    import pkgutil

    errors = {}
    for mod in pkgutil.iter_modules(__path__):
        if areas is not None and mod.name not in areas:
            continue
        try:
            importlib.import_module(f"{__name__}.{mod.name}")
        except Exception as exc:  # noqa: BLE001 - reported to the caller with the module name
            errors[mod.name] = f"{type(exc).__name__}: {exc}"
    return REGISTRY, errors
