"""What the reliability suite observed, for docs/reliability.md (``splatblox-reliability`` collects it).

A test calls :func:`record` with the case, what is expected and what it measured; when the
environment names a file (``SPLATBLOX_RELIABILITY_LOG``, set by the generator) one JSON line is
appended there, otherwise nothing happens. A record is written before the test's own asserts, so
a failing case shows in the table with what was seen.
"""

from __future__ import annotations

import json
import os
import time

ENV = "SPLATBLOX_RELIABILITY_LOG"


def record(case: str, expected: str, observed: str, ok: bool) -> None:
    path = os.environ.get(ENV)
    if not path:
        return
    with open(path, "a") as f:
        f.write(json.dumps({"case": case, "expected": expected, "observed": observed, "ok": bool(ok),
                            "time": time.time()}) + "\n")
