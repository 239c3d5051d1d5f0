"""Pair each cost image with the LiDAR scan closest in time (ROS-free, no message_filters).

The mapper works on the newest data only: a cost image waits for at most one decision and a newer
image replaces a waiting one, so stale pairs never queue up behind a slow update.

Rules, with ``tolerance`` the largest accepted |t_image - t_scan|:
- Scans are kept in a short history (``history`` behind the newest, at most ``max_scans``).
- When an image arrives and a scan at or after its stamp is already there, the closest scan is
  final (scans arrive in stamp order, later ones are farther away): the pair is emitted if it is
  within tolerance, otherwise the image is dropped (``no_scan_within_tolerance``).
- Otherwise a later scan may still be closer: the image waits (only the newest such image; an
  older waiting one is dropped as ``superseded``) and is decided by the next scan, or by
  :meth:`flush` (a timer in the node, for a LiDAR that stopped).
- An image not newer than the last paired image is ``stale`` and dropped; a scan older than the
  newest scan means time went backwards (bag loop, sim reset): history and state are cleared.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from splatblox_ros.core.checks import check_range

ScanT = TypeVar("ScanT")
ImageT = TypeVar("ImageT")

DropCallback = Callable[[str, int], None]


@dataclass(frozen=True)
class SyncConfig:
    """Settings of :class:`NearestScanSync`.

    Attributes:
        tolerance: largest accepted |t_image - t_scan| [s], [0, 10].
        history: how far behind the newest scan scans are kept [s], (0, 60].
        max_scans: most scans kept, [1, 1000].
    """

    tolerance: float = 0.06
    history: float = 3.0
    max_scans: int = 40

    def __post_init__(self) -> None:
        check_range("tolerance", self.tolerance, 0.0, 10.0, unit="s")
        check_range("history", self.history, 1e-3, 60.0, unit="s")
        check_range("max_scans", self.max_scans, 1, 1000, integer=True)

    @property
    def tolerance_ns(self) -> int:
        return int(round(self.tolerance * 1e9))

    @property
    def history_ns(self) -> int:
        return int(round(self.history * 1e9))


@dataclass(frozen=True)
class Pair(Generic[ImageT, ScanT]):
    """A cost image and the scan closest to it in time (stamps in int ns)."""

    image_stamp_ns: int
    image: ImageT
    scan_stamp_ns: int
    scan: ScanT

    @property
    def dt_ns(self) -> int:
        """t_image - t_scan [ns]."""
        return self.image_stamp_ns - self.scan_stamp_ns


class NearestScanSync(Generic[ImageT, ScanT]):
    """Pairs cost images with the nearest LiDAR scan; see the module docstring for the rules."""

    def __init__(self, cfg: SyncConfig = SyncConfig(), on_drop: DropCallback | None = None) -> None:
        self.cfg = cfg
        self._on_drop = on_drop
        self._scans: deque[tuple[int, ScanT]] = deque()
        self._pending: tuple[int, ImageT] | None = None
        self._last_paired_image_ns: int | None = None
        self.drops: Counter[str] = Counter()
        self.resets = 0

    # -- inputs ------------------------------------------------------------------------------------
    def add_scan(self, stamp_ns: int, scan: ScanT) -> Pair[ImageT, ScanT] | None:
        """Store a scan; returns the pair it completes for a waiting image, if any."""
        stamp_ns = int(stamp_ns)
        if self._scans and stamp_ns < self._scans[-1][0]:
            self.reset()
        elif self._scans and stamp_ns == self._scans[-1][0]:
            self._scans.pop()  # a duplicate stamp replaces the older copy
        self._scans.append((stamp_ns, scan))
        while len(self._scans) > self.cfg.max_scans or stamp_ns - self._scans[0][0] > self.cfg.history_ns:
            self._scans.popleft()
        if self._pending is not None and stamp_ns >= self._pending[0]:
            t, image = self._pending
            self._pending = None
            return self._decide(t, image)
        return None

    def add_image(self, stamp_ns: int, image: ImageT) -> Pair[ImageT, ScanT] | None:
        """Offer a cost image; returns its pair now, or None (waiting, or dropped: see ``drops``)."""
        stamp_ns = int(stamp_ns)
        if self._last_paired_image_ns is not None and stamp_ns <= self._last_paired_image_ns:
            self._drop("stale", stamp_ns)
            return None
        if self._pending is not None:
            if stamp_ns <= self._pending[0]:
                self._drop("stale", stamp_ns)
                return None
            self._drop("superseded", self._pending[0])
            self._pending = None
        if self._scans and self._scans[-1][0] >= stamp_ns:
            return self._decide(stamp_ns, image)
        self._pending = (stamp_ns, image)
        return None

    def flush(self) -> Pair[ImageT, ScanT] | None:
        """Decide a waiting image with the scans there are now (no later scan will come soon)."""
        if self._pending is None:
            return None
        t, image = self._pending
        self._pending = None
        return self._decide(t, image)

    def reset(self) -> None:
        """Forget every scan, the waiting image and the last paired stamp (time went backwards)."""
        self._scans.clear()
        self._pending = None
        self._last_paired_image_ns = None
        self.resets += 1

    # -- state -------------------------------------------------------------------------------------
    @property
    def waiting(self) -> bool:
        return self._pending is not None

    @property
    def scan_count(self) -> int:
        return len(self._scans)

    @property
    def newest_scan_ns(self) -> int | None:
        return self._scans[-1][0] if self._scans else None

    # -- internals ---------------------------------------------------------------------------------
    def _decide(self, stamp_ns: int, image: ImageT) -> Pair[ImageT, ScanT] | None:
        if not self._scans:
            self._drop("no_scan_within_tolerance", stamp_ns)
            return None
        # A handful of scans at most: min() over the short history is no per-point loop.
        t_scan, scan = min(self._scans, key=lambda s: abs(s[0] - stamp_ns))
        if abs(t_scan - stamp_ns) > self.cfg.tolerance_ns:
            self._drop("no_scan_within_tolerance", stamp_ns)
            return None
        self._last_paired_image_ns = stamp_ns
        return Pair(stamp_ns, image, t_scan, scan)

    def _drop(self, reason: str, stamp_ns: int) -> None:
        self.drops[reason] += 1
        if self._on_drop is not None:
            self._on_drop(reason, stamp_ns)
