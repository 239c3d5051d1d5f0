"""``ros.diagnostics``: a subscriber that matches gets a status at once, not a period later (a restarted
node is seen as soon as it is discovered: issue #20's "back within 5 s"); the period is unchanged."""

from __future__ import annotations

import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from splatblox_ros.ros.diagnostics import REPEATS, Diagnostics

pytestmark = pytest.mark.ros

PERIOD_S = 30.0  # far longer than the test: every status it sees came from a match


def _times(box, name: str) -> list[float]:
    return [t for t, m in list(box) for st in m.status if st.name == f"splatblox/{name}"]


def test_a_subscriber_gets_a_status_when_it_matches_not_a_period_later(ros):
    node = Node("diag_match", context=ros.context)
    diag = Diagnostics(node, "diag_match", period_s=PERIOD_S)
    diag.set("answer", 42)
    ros.add(node)
    first = ros.subscribe(DiagnosticArray, "/diagnostics", 10)
    t0 = time.monotonic()
    assert ros.wait_for(lambda: _times(first, "diag_match"), 5.0), "no status within 5 s of subscribing"
    assert _times(first, "diag_match")[0] - t0 < 5.0
    status = next(st for _, m in first for st in m.status if st.name == "splatblox/diag_match")
    assert {kv.key: kv.value for kv in status.values} == {"answer": "42"}  # the same keys as a timer status
    ros.wait_for(lambda: False, 1.0)
    assert len(_times(first, "diag_match")) == 1 + REPEATS  # once and the repeats, then the period again

    # a later subscriber gets its own at once too
    later = ros.subscribe(DiagnosticArray, "/diagnostics", 10)
    assert ros.wait_for(lambda: _times(later, "diag_match"), 5.0)
