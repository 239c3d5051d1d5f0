"""A small transform buffer built from odometry plus static extrinsics (no tf2 needed).

The tree has one fixed frame (``odom``), one moving frame whose pose the odometry reports
(``base_link``, or the LiDAR frame for LIO-SAM, which reports the LiDAR pose) and any number of
static frames attached anywhere below it. ``lookup(target, source, stamp_ns)`` returns
``T_target_source`` at that time, interpolating the odometry (linear position, SLERP rotation)
between the bracketing samples. Times are integer nanoseconds.
"""

from __future__ import annotations

import bisect
from collections import deque

import numpy as np

from splatblox_ros.core.transforms import interpolate, invert


class TransformError(Exception):
    """Base class of the buffer's errors."""


class FrameLookupError(TransformError):
    """A frame that the buffer does not know."""


class ExtrapolationError(TransformError):
    """A stamp outside the buffered odometry window (never guessed)."""


class OdometryTfBuffer:
    """Odometry poses over a time window plus a static tree.

    Args:
        fixed_frame: the odometry's parent frame (``odom``).
        odom_child_frame: the frame whose pose the odometry reports.
        window_ns: how much odometry history to keep [ns].
        tolerance_ns: how far past the newest (or before the oldest) sample a lookup may reach
            and still get the nearest sample's pose [ns]; beyond it, ``ExtrapolationError``.
    """

    def __init__(
        self,
        fixed_frame: str = "odom",
        odom_child_frame: str = "base_link",
        window_ns: int = 10_000_000_000,
        tolerance_ns: int = 50_000_000,
    ) -> None:
        if window_ns <= 0 or tolerance_ns < 0:
            raise ValueError("window_ns must be > 0 and tolerance_ns >= 0")
        self.fixed_frame = fixed_frame
        self.odom_child_frame = odom_child_frame
        self.window_ns = int(window_ns)
        self.tolerance_ns = int(tolerance_ns)
        self._stamps: deque[int] = deque()
        self._poses: deque[np.ndarray] = deque()
        # static: child -> (parent, T_parent_child)
        self._static: dict[str, tuple[str, np.ndarray]] = {}
        self._aliases: dict[str, str] = {}
        self.resets = 0

    # ---------------------------------------------------------------- building
    def add_static(self, parent: str, child: str, T_parent_child: np.ndarray) -> None:
        """Attach ``child`` to ``parent`` with a fixed transform (4x4)."""
        T = np.asarray(T_parent_child, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"static transform {parent}->{child} must be 4x4, got {T.shape}")
        if child in (self.fixed_frame, self.odom_child_frame):
            # The odometry frame may hang below a static frame only in the other direction:
            # store it inverted so every static edge points away from the odometry frame.
            parent, child, T = child, parent, invert(T)
        self._static[child] = (parent, T)

    def add_alias(self, alias: str, frame: str) -> None:
        """Make ``alias`` name the same frame as ``frame`` (``os_sensor`` for ``lidar_link``)."""
        self._aliases[alias] = frame

    def add_odometry(self, stamp_ns: int, T_fixed_child: np.ndarray) -> bool:
        """Add one odometry sample. Returns False when it jumped back in time and reset the buffer."""
        stamp_ns = int(stamp_ns)
        reset = False
        if self._stamps and stamp_ns < self._stamps[-1]:
            self.clear()
            self.resets += 1
            reset = True
        if self._stamps and stamp_ns == self._stamps[-1]:
            self._poses[-1] = np.asarray(T_fixed_child, dtype=np.float64)
        else:
            self._stamps.append(stamp_ns)
            self._poses.append(np.asarray(T_fixed_child, dtype=np.float64))
        while self._stamps and self._stamps[0] < stamp_ns - self.window_ns:
            self._stamps.popleft()
            self._poses.popleft()
        return not reset

    def clear(self) -> None:
        """Forget all odometry (static frames stay)."""
        self._stamps.clear()
        self._poses.clear()

    # ---------------------------------------------------------------- queries
    @property
    def latest_stamp_ns(self) -> int | None:
        return self._stamps[-1] if self._stamps else None

    @property
    def oldest_stamp_ns(self) -> int | None:
        return self._stamps[0] if self._stamps else None

    def __len__(self) -> int:
        return len(self._stamps)

    def odometry_pose(self, stamp_ns: int) -> np.ndarray:
        """``T_fixed_odomchild`` at ``stamp_ns``, interpolated."""
        if not self._stamps:
            raise ExtrapolationError("no odometry received yet")
        stamps = self._stamps
        stamp_ns = int(stamp_ns)
        if stamp_ns < stamps[0] - self.tolerance_ns or stamp_ns > stamps[-1] + self.tolerance_ns:
            raise ExtrapolationError(
                f"stamp {stamp_ns} ns is outside the odometry window [{stamps[0]}, {stamps[-1]}] ns "
                f"(tolerance {self.tolerance_ns} ns)"
            )
        if stamp_ns <= stamps[0]:
            return self._poses[0].copy()
        if stamp_ns >= stamps[-1]:
            return self._poses[-1].copy()
        i = bisect.bisect_right(stamps, stamp_ns)
        t0, t1 = stamps[i - 1], stamps[i]
        a = (stamp_ns - t0) / (t1 - t0)
        return interpolate(self._poses[i - 1], self._poses[i], a)

    def _resolve(self, frame: str) -> str:
        return self._aliases.get(frame, frame)

    def _T_child_frame(self, frame: str) -> np.ndarray:
        """Static ``T_odomchild_frame`` by walking the static tree up to the odometry frame."""
        T = np.eye(4)
        f = frame
        seen = set()
        while f != self.odom_child_frame:
            if f not in self._static or f in seen:
                raise FrameLookupError(
                    f"unknown frame '{frame}': not connected to '{self.odom_child_frame}' "
                    f"(known: {sorted(self.frames())})"
                )
            seen.add(f)
            parent, T_parent_f = self._static[f]
            T = T_parent_f @ T
            f = parent
        return T

    def frames(self) -> set[str]:
        return {self.fixed_frame, self.odom_child_frame, *self._static, *self._aliases}

    def static_transform(self, target: str, source: str) -> np.ndarray:
        """``T_target_source`` between two frames on the robot (no odometry needed)."""
        target, source = self._resolve(target), self._resolve(source)
        if self.fixed_frame in (target, source) and target != source:
            raise FrameLookupError(f"'{self.fixed_frame}' is not static relative to the robot")
        return invert(self._T_child_frame(target)) @ self._T_child_frame(source)

    def lookup(self, target: str, source: str, stamp_ns: int) -> np.ndarray:
        """``T_target_source`` at ``stamp_ns`` (4x4)."""
        target, source = self._resolve(target), self._resolve(source)
        if target == source:
            return np.eye(4)
        if self.fixed_frame not in (target, source):
            return self.static_transform(target, source)
        other = source if target == self.fixed_frame else target
        T_fixed_other = self.odometry_pose(stamp_ns) @ self._T_child_frame(other)
        return T_fixed_other if target == self.fixed_frame else invert(T_fixed_other)
