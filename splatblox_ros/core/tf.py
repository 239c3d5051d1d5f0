"""A small transform buffer built from odometry plus static extrinsics (no tf2 needed).

The tree has one fixed frame (``odom``), one moving frame whose pose the odometry reports
(``base_link``, or the LiDAR frame for LIO-SAM, which reports the LiDAR pose) and any number of
static frames attached anywhere below it. ``lookup(target, source, stamp_ns)`` returns
``T_target_source`` at that time, interpolating the odometry (linear position, SLERP rotation)
between the bracketing samples. Times are integer nanoseconds.

Time going backwards (``add_odometry``): one sample older than the newest is dropped and counted
(``drops["out_of_order"]``: a late or corrupt message must not wipe the history four consumers
rely on). A *run* of ``jump_samples`` consecutive samples, each newer than the one before, that
all lie more than ``jump_min_ns`` behind the newest is a new timeline (a looped bag, a restarted
simulator, a clock reset): the history is cleared, the run becomes the buffer, ``resets`` counts
it and ``add_odometry`` returns ``RESET``. A pose that is not finite or not a rigid transform is
dropped and counted (``drops["bad_pose"]``).
"""

from __future__ import annotations

import bisect
from collections import Counter, deque

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.transforms import interpolate, invert


class TransformError(Exception):
    """Base class of the buffer's errors."""


class FrameLookupError(TransformError):
    """A frame that the buffer does not know."""


class ExtrapolationError(TransformError):
    """A stamp outside the buffered odometry window (never guessed)."""


#: What :meth:`OdometryTfBuffer.add_odometry` did with a sample.
ADDED, DROPPED, RESET = "added", "dropped", "reset"


def is_rigid(T: np.ndarray, tol: float = 1e-3) -> bool:
    """True for a finite 4x4 rigid transform (orthonormal rotation with det +1, last row 0 0 0 1)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        return False
    R = T[:3, :3]
    return bool(np.abs(R.T @ R - np.eye(3)).max() < tol and abs(np.linalg.det(R) - 1.0) < tol
                and np.abs(T[3] - (0.0, 0.0, 0.0, 1.0)).max() < tol)


class OdometryTfBuffer:
    """Odometry poses over a time window plus a static tree.

    Args:
        fixed_frame: the odometry's parent frame (``odom``).
        odom_child_frame: the frame whose pose the odometry reports.
        window_ns: how much odometry history to keep [ns].
        tolerance_ns: how far past the newest (or before the oldest) sample a lookup may reach
            and still get the nearest sample's pose [ns]; beyond it, ``ExtrapolationError``.
        jump_samples: consecutive backward samples that make a new timeline (>= 1; 1: the first
            sample far enough back resets).
        jump_min_ns: how far behind the newest sample such a run must lie [ns] (a reordered burst
            of a few late samples is not a clock jump).
    """

    def __init__(
        self,
        fixed_frame: str = "odom",
        odom_child_frame: str = "base_link",
        window_ns: int = 10_000_000_000,
        tolerance_ns: int = 50_000_000,
        jump_samples: int = 3,
        jump_min_ns: int = 1_000_000_000,
    ) -> None:
        check_range("window_ns", window_ns, 0, lo_open=True, unit="ns")
        check_range("tolerance_ns", tolerance_ns, 0, unit="ns")
        check_range("jump_samples", jump_samples, 1)
        check_range("jump_min_ns", jump_min_ns, 0, unit="ns")
        self.jump_samples = int(jump_samples)
        self.jump_min_ns = int(jump_min_ns)
        self._behind: list[tuple[int, np.ndarray]] = []  # a run of backward samples: a new timeline?
        self.drops: Counter[str] = Counter()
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

    def add_odometry(self, stamp_ns: int, T_fixed_child: np.ndarray) -> str:
        """Add one odometry sample; returns ``ADDED``, ``DROPPED`` (bad pose, or out of order) or
        ``RESET`` (it completed a run of backward samples: a new timeline; see the module docstring)."""
        stamp_ns = int(stamp_ns)
        T = np.asarray(T_fixed_child, dtype=np.float64)
        if not is_rigid(T):
            self.drops["bad_pose"] += 1
            return DROPPED
        if self._stamps and stamp_ns < self._stamps[-1]:
            return self._behind_sample(stamp_ns, T)
        self._behind.clear()  # the old timeline goes on: what lay behind it was late, not a jump
        if self._stamps and stamp_ns == self._stamps[-1]:
            self._poses[-1] = T
        else:
            self._stamps.append(stamp_ns)
            self._poses.append(T)
        while self._stamps and self._stamps[0] < stamp_ns - self.window_ns:
            self._stamps.popleft()
            self._poses.popleft()
        return ADDED

    def _behind_sample(self, stamp_ns: int, T: np.ndarray) -> str:
        far = stamp_ns < self._stamps[-1] - self.jump_min_ns
        if not far or (self._behind and stamp_ns <= self._behind[-1][0]):
            self._behind.clear()
        if far:
            self._behind.append((stamp_ns, T))
        if len(self._behind) < self.jump_samples:
            self.drops["out_of_order"] += 1
            return DROPPED
        run, self._behind = self._behind, []
        self.clear()
        self.resets += 1
        for t, pose in run:
            self._stamps.append(t)
            self._poses.append(pose)
        # the samples held back while the run was unconfirmed were counted as dropped: they are in now
        self.drops["out_of_order"] -= len(run) - 1
        return RESET

    def clear(self) -> None:
        """Forget all odometry (static frames stay)."""
        self._stamps.clear()
        self._poses.clear()
        self._behind.clear()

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
