"""Time constants of the cores: time is ``int`` nanoseconds everywhere (STYLE.md rule 6)."""

from __future__ import annotations

NS = 1_000_000_000  # [ns] per second: ``stamp_ns = round(t_s * NS)``, ``t_s = stamp_ns / NS``
