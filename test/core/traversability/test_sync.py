"""NearestScanSync: nearest scan within tolerance, newest only, nothing stale queued."""

from __future__ import annotations

import pytest

from splatblox_ros.core.sync import NearestScanSync, SyncConfig

MS = 1_000_000


def make(tol_ms=60, **kw):
    drops = []
    s = NearestScanSync(SyncConfig(tolerance=tol_ms * 1e-3, **kw), on_drop=lambda r, t: drops.append((r, t)))
    return s, drops


def test_late_image_pairs_with_nearest_scan_immediately():
    s, drops = make()
    for k in range(10):
        assert s.add_scan(k * 100 * MS, f"scan{k}") is None
    p = s.add_image(432 * MS, "img")
    assert p is not None and p.scan == "scan4" and p.scan_stamp_ns == 400 * MS and p.dt_ns == 32 * MS
    p = s.add_image(478 * MS, "img2")
    assert p is not None and p.scan == "scan5"
    assert drops == []


def test_image_beyond_tolerance_is_dropped():
    s, drops = make(tol_ms=20)
    for k in range(5):
        s.add_scan(k * 100 * MS, k)
    assert s.add_image(250 * MS, "img") is None
    assert drops == [("no_scan_within_tolerance", 250 * MS)]
    assert s.drops["no_scan_within_tolerance"] == 1


def test_early_image_waits_for_the_next_scan_and_takes_the_closer_one():
    s, drops = make()
    s.add_scan(0, "a")
    s.add_scan(100 * MS, "b")
    assert s.add_image(160 * MS, "img") is None and s.waiting
    p = s.add_scan(200 * MS, "c")
    assert p is not None and p.scan == "c" and p.image == "img"
    assert not s.waiting and drops == []


def test_early_image_keeps_earlier_scan_when_it_is_closer():
    s, _ = make()
    s.add_scan(100 * MS, "b")
    assert s.add_image(120 * MS, "img") is None
    p = s.add_scan(200 * MS, "c")
    assert p is not None and p.scan == "b"


def test_newer_waiting_image_supersedes_older_one():
    s, drops = make()
    s.add_scan(100 * MS, "b")
    s.add_image(130 * MS, "old")
    s.add_image(160 * MS, "new")
    assert drops == [("superseded", 130 * MS)]
    p = s.add_scan(200 * MS, "c")
    assert p is not None and p.image == "new" and p.scan == "c"


def test_stale_images_are_dropped_not_queued():
    s, drops = make()
    for k in range(5):
        s.add_scan(k * 100 * MS, k)
    assert s.add_image(300 * MS, "x") is not None
    assert s.add_image(250 * MS, "older") is None
    assert s.add_image(300 * MS, "same") is None
    assert [r for r, _ in drops] == ["stale", "stale"]


def test_flush_decides_a_waiting_image_when_scans_stop():
    s, drops = make()
    s.add_scan(100 * MS, "b")
    s.add_image(140 * MS, "img")
    p = s.flush()
    assert p is not None and p.scan == "b"
    assert s.flush() is None
    s.add_image(400 * MS, "late")
    assert s.flush() is None and drops[-1] == ("no_scan_within_tolerance", 400 * MS)


def test_history_is_bounded_and_time_going_back_resets():
    s, _ = make(history=0.25, max_scans=100)
    for k in range(10):
        s.add_scan(k * 100 * MS, k)
    assert s.scan_count == 3  # 700, 800, 900 ms (within 250 ms of the newest)
    s2, _ = make(max_scans=4)
    for k in range(10):
        s2.add_scan(k * 100 * MS, k)
    assert s2.scan_count == 4
    s.add_image(900 * MS, "img")
    s.add_scan(50 * MS, "restart")
    assert s.resets == 1 and s.scan_count == 1 and s.newest_scan_ns == 50 * MS
    # After the reset an image at an earlier stamp than the last paired one is accepted again.
    p = s.add_image(40 * MS, "img-after-reset")
    assert p is not None and p.scan == "restart"


def test_no_scans_at_all_drops_on_flush():
    s, drops = make()
    assert s.add_image(5 * MS, "img") is None
    assert s.flush() is None
    assert drops == [("no_scan_within_tolerance", 5 * MS)]


@pytest.mark.parametrize("field,value", [("tolerance", -1.0), ("max_scans", 0), ("history", 0.0), ("max_scans", 2.5), ("tolerance", float("nan"))])
def test_invalid_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SyncConfig(**{field: value})
