"""``ros.pending.PendingPose``: hold inputs newer than the odometry, retry them, drop with a counted reason.

The helper runs against small stand-ins for the node's tf buffer, diagnostics and logger (no
executor): the test plays the odometry by moving the buffer's newest stamp and calls ``poll``.
"""

from __future__ import annotations

import time
from collections import defaultdict

import pytest

from splatblox_ros.core.tf import ExtrapolationError
from splatblox_ros.ros.pending import POSE_GAP, POSE_TIMEOUT, RESET, SUPERSEDED, PendingPose

TOL = 10


class _Tf:
    """The RosTfBuffer surface PendingPose uses; poses exist for stamps in [oldest, latest + TOL]."""

    def __init__(self) -> None:
        self.oldest: int | None = None
        self.latest: int | None = None
        self.listeners: list = []
        self.reset_listeners: list = []

    def add_listener(self, fn) -> None:
        self.listeners.append(fn)

    def add_reset_listener(self, fn) -> None:
        self.reset_listeners.append(fn)

    def is_ahead(self, stamp_ns: int) -> bool:
        return self.latest is None or stamp_ns > self.latest + TOL

    def odometry(self, stamp_ns: int) -> None:
        self.oldest = stamp_ns if self.oldest is None else self.oldest
        self.latest = stamp_ns
        for fn in self.listeners:
            fn()

    def reset(self) -> None:
        self.oldest = self.latest = None
        for fn in self.reset_listeners:
            fn()

    def lookup(self, stamp_ns: int) -> int:
        if self.latest is None or not self.oldest - TOL <= stamp_ns <= self.latest + TOL:
            raise ExtrapolationError(f"no pose at {stamp_ns}")
        return stamp_ns


class _Diag:
    def __init__(self) -> None:
        self.drops: dict[str, int] = defaultdict(int)
        self.sources: list = []

    def drop(self, reason: str) -> None:
        self.drops[reason] += 1

    def add_source(self, fn) -> None:
        self.sources.append(fn)


class _Log:
    def warn(self, key: str, message: str) -> None:
        pass


class Rig:
    def __init__(self, capacity=1, timeout_s=10.0, deferred=False, refuse=()):
        self.tf, self.diag, self.used = _Tf(), _Diag(), []
        self.refuse = set(refuse)  # stamps the node drops for a reason of its own

        def process(stamp: int) -> bool:
            self.tf.lookup(stamp)
            if stamp in self.refuse:
                return False
            self.used.append(stamp)
            return True

        self.pending = PendingPose(None, self.tf, self.diag, _Log(), process, timeout_s, capacity=capacity,
                                   what="scan", period_s=None, deferred=deferred)

    def offer(self, stamp: int) -> None:
        self.pending.offer(stamp, stamp)

    def values(self) -> dict[str, str]:
        return self.diag.sources[0]()[0]


def test_in_order_inputs_with_their_odometry_pass_straight_through():
    rig = Rig(capacity=4)
    for t in (100, 200, 300):
        rig.tf.odometry(t)
        rig.offer(t)
    assert rig.used == [100, 200, 300] and not rig.pending and not rig.diag.drops


def test_an_input_ahead_of_the_odometry_waits_and_is_used_when_it_lands():
    rig = Rig(capacity=4)
    rig.tf.odometry(100)
    rig.offer(200)
    rig.offer(300)
    assert rig.used == [] and rig.pending.items == [200, 300] and rig.values() == {"pending": "2"}
    rig.tf.odometry(250)  # the odometry listener retries: 200 goes, 300 still waits
    assert rig.used == [200] and rig.pending.items == [300]
    rig.pending.poll()
    assert rig.pending.items == [300]
    rig.tf.odometry(300)
    assert rig.used == [200, 300] and not rig.pending and not rig.diag.drops


def test_capacity_keeps_the_newest_and_counts_the_others():
    rig = Rig(capacity=2)
    for t in (10, 20, 30, 40):
        rig.offer(t)
    assert rig.pending.items == [30, 40] and rig.diag.drops == {SUPERSEDED: 2}


def test_a_newer_input_used_first_makes_older_waiting_ones_stale():
    rig = Rig(capacity=4)
    rig.tf.odometry(100)
    rig.offer(500)  # waits
    rig.tf.latest = 1000  # the odometry moved on without telling (the listener not called)
    rig.tf.oldest = 600  # ... and 500 fell out of its window
    rig.offer(700)  # used at once: the waiting 500 is stale
    assert rig.used == [700] and not rig.pending and rig.diag.drops == {SUPERSEDED: 1}


def test_an_input_the_node_refuses_does_not_make_older_ones_stale():
    rig = Rig(capacity=4, refuse={150})
    rig.tf.odometry(100)
    rig.offer(200)  # waits
    rig.tf.latest = 160
    rig.offer(150)  # the node drops it for a reason of its own (e.g. an unknown frame)
    assert rig.pending.items == [200] and not rig.diag.drops


def test_no_odometry_within_the_timeout_is_a_pose_timeout():
    rig = Rig(timeout_s=0.05)
    rig.offer(100)
    rig.pending.poll()
    assert rig.pending.items == [100]
    time.sleep(0.06)
    rig.pending.poll()
    assert not rig.pending and rig.diag.drops == {POSE_TIMEOUT: 1}


def test_an_input_behind_the_odometry_without_a_pose_is_a_pose_gap_at_once():
    rig = Rig()
    rig.tf.odometry(1000)
    rig.offer(500)  # before the oldest sample: its pose never comes
    assert not rig.pending and rig.diag.drops == {POSE_GAP: 1} and rig.used == []


def test_time_going_backwards_drops_what_waits():
    rig = Rig(capacity=4)
    rig.offer(100)
    rig.offer(200)
    rig.tf.reset()
    assert not rig.pending and rig.diag.drops == {RESET: 2}


def test_deferred_inputs_are_tried_only_when_the_node_polls():
    rig = Rig(deferred=True)
    rig.tf.odometry(100)
    rig.offer(100)
    rig.offer(110)  # the newest replaces the one not tried yet
    assert rig.used == [] and rig.pending.items == [110] and rig.diag.drops == {SUPERSEDED: 1}
    rig.pending.poll()
    assert rig.used == [110] and not rig.pending
    rig.offer(200)
    rig.tf.odometry(150)  # no retry inside the odometry callback
    assert rig.used == [110]
    rig.pending.poll()
    assert rig.used == [110] and rig.pending.items == [200]  # still ahead: it waits
    rig.tf.odometry(200)
    rig.pending.poll()
    assert rig.used == [110, 200] and not rig.pending


def test_capacity_must_be_positive():
    with pytest.raises(ValueError, match="capacity"):
        Rig(capacity=0)
