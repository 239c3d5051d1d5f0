"""Inputs waiting for the pose at their stamp: one policy and one set of ``/diagnostics`` keys for every node.

A scan or map often arrives before the odometry for its stamp (LIO-SAM publishes after it has
registered that scan). The node's ``process(item)`` looks the pose up; when it raises
:class:`~splatblox_ros.core.tf.ExtrapolationError`, :class:`PendingPose` decides:

1. **Hold** the input while its stamp (the newest one it needs a pose for) is newer than the
   odometry buffer's newest sample (``RosTfBuffer.is_ahead``: its odometry is still on the way),
   at most ``capacity`` of them, oldest first; a new input beyond that replaces the oldest.
2. **Retry** the held inputs, oldest first, stopping at the first that still waits: after every
   odometry sample and on a steady-clock timer (``period_s``; a frozen ``/clock`` must not keep
   them). A ``deferred`` node (heavy work: the GSplat update) tries its inputs only when it calls
   :meth:`poll` from its own timer, never inside a subscription callback, so a burst queued during
   an update ends with the newest only.
3. **Drop** with a counted reason: ``pose_timeout`` (no odometry for it within ``timeout_s``, wall
   time since it was offered), ``pose_gap`` (the odometry is already past its stamp: outside the
   buffered window, it never comes), ``superseded_while_pending`` (a newer input replaced it, or
   was used first: the older one is stale), ``pending_reset`` (time went backwards: it belongs to
   the old timeline; the node's tf buffer calls :meth:`clear` on every reset, the node may too).

``/diagnostics``: those four as ``dropped/<reason>`` (through the node's ``Diagnostics``) and
``pending`` (inputs held now).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from splatblox_ros.core.tf import ExtrapolationError
from splatblox_ros.ros.diagnostics import Diagnostics
from splatblox_ros.ros.log import Throttled
from splatblox_ros.ros.tf import RosTfBuffer

T = TypeVar("T")

#: the drop reasons (``dropped/<reason>`` in ``/diagnostics``)
POSE_TIMEOUT, POSE_GAP, SUPERSEDED, RESET = "pose_timeout", "pose_gap", "superseded_while_pending", "pending_reset"


@dataclass
class _Held(Generic[T]):
    item: T
    stamp_ns: int  # the newest stamp whose pose the item needs [ns]
    since: float  # time.monotonic() when it was offered


class PendingPose(Generic[T]):
    """Hold, retry and drop inputs whose pose has not arrived yet (the module docstring's policy).

    Args:
        node: the node (for the timer).
        tf: its odometry buffer: retries after each sample, clears on each reset.
        diag, log: the node's diagnostics (drop counters, ``pending``) and throttled logger.
        process: ``process(item) -> bool`` does the node's work; it raises ``ExtrapolationError``
            when a pose is not there (yet), returns True when the item was used (older held items
            are then stale) and False when the node dropped it for a reason of its own.
        timeout_s: how long an input may wait for its pose [s] (wall time).
        capacity: inputs held at most (``lidar_esdf`` keeps a few scans, the others the newest one).
        what: the input in log messages ("scan", "lidar_esdf/esdf", "cost image").
        period_s: retry timer period [s]; None: the node calls :meth:`poll` from its own timer.
        deferred: try inputs only in :meth:`poll`, not when offered nor after odometry.
    """

    def __init__(self, node: Node, tf: RosTfBuffer, diag: Diagnostics, log: Throttled, process: Callable[[T], bool],
                 timeout_s: float, capacity: int = 1, what: str = "input", period_s: float | None = 0.02,
                 deferred: bool = False) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self._tf = tf
        self._diag = diag
        self._log = log
        self._process = process
        self.timeout_s = float(timeout_s)
        self.capacity = int(capacity)
        self._what = what
        self._deferred = deferred
        self._held: deque[_Held[T]] = deque()
        tf.add_reset_listener(self.clear)
        if not deferred:
            tf.add_listener(self.poll)
        diag.add_source(lambda: ({"pending": str(len(self._held))}, ""))
        self._timer = None
        if period_s is not None:
            # wall clock: the timeout is wall time, and a frozen /clock must not stop the retries
            self._timer = node.create_timer(period_s, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def __len__(self) -> int:
        return len(self._held)

    @property
    def items(self) -> list[T]:
        """The held inputs, oldest first."""
        return [h.item for h in self._held]

    def offer(self, item: T, stamp_ns: int) -> None:
        """A new input; ``stamp_ns``: the newest stamp whose pose it needs. Tried at once unless deferred."""
        held = _Held(item, int(stamp_ns), time.monotonic())
        if self._deferred or not self._attempt(held):
            self._hold(held)

    def poll(self) -> None:
        """Retry the held inputs, oldest first, until one still waits; drop those past their time."""
        while self._held:
            held = self._held.popleft()
            if not self._attempt(held):
                self._held.appendleft(held)
                return

    def clear(self, reason: str = RESET) -> None:
        """Drop every held input (time went backwards), counted as ``reason``."""
        for _ in range(len(self._held)):
            self._diag.drop(reason)
        self._held.clear()

    def _hold(self, held: _Held[T]) -> None:
        while len(self._held) >= self.capacity:
            old = self._held.popleft()
            self._drop(SUPERSEDED, old, f"a newer {self._what} replaced it while it waited for its pose")
        self._held.append(held)

    def _attempt(self, held: _Held[T]) -> bool:
        """Try ``held``: True when it is done with (used, dropped by the node or here), False to keep waiting."""
        try:
            used = self._process(held.item)
        except ExtrapolationError as exc:
            if not self._tf.is_ahead(held.stamp_ns):
                self._drop(POSE_GAP, held, f"no pose at its stamp and the odometry is past it: {exc}")
                return True
            if time.monotonic() - held.since > self.timeout_s:
                self._drop(POSE_TIMEOUT, held, f"no odometry for its stamp within {self.timeout_s} s")
                return True
            return False
        if used:
            while self._held and self._held[0].stamp_ns < held.stamp_ns:
                self._drop(SUPERSEDED, self._held.popleft(), "a newer one was used first")
        return True

    def _drop(self, reason: str, held: _Held[T], why: str) -> None:
        self._diag.drop(reason)
        self._log.warn(reason, f"dropping {self._what} at {held.stamp_ns} ns: {why}")


__all__ = ["POSE_GAP", "POSE_TIMEOUT", "RESET", "SUPERSEDED", "PendingPose"]
