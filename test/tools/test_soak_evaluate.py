"""``splatblox-soak``'s RSS check on synthetic samples: swings of a few MB are not growth, a leak is;
and how it finds a node's process (a waiting standby is not the node)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from splatblox_ros.ros.main import STANDBY_LOADING, STANDBY_READY
from splatblox_ros.tools.soak import child_pids, evaluate, markdown, parts_floors, standby_pids


def test_rss_growth_is_the_floor_trend_after_the_warm_up_not_two_short_medians():
    rng = np.random.default_rng(3)
    t0 = 1000.0
    ts = t0 + np.arange(0.0, 120.0, 2.0)
    swings = 144.0 + 0.5 * rng.standard_normal(len(ts))
    swings[rng.random(len(ts)) < 0.2] += 12.0  # spikes as arrays come and go (esdf_fusion: 144-156 MB in 2 min)
    swings[-4:] += 12.0  # spikes just at the end, which the medians of the last half-bucket call growth
    leak = 144.0 * (1.0 + 0.03 * (ts - t0 - 60.0) / 60.0)  # +3 % over the 60 s after the warm-up
    res = evaluate({"swings": [(float(t), float(m)) for t, m in zip(ts, swings)],
                    "leak": [(float(t), float(m)) for t, m in zip(ts, leak)]},
                   [(float(t), 0.1) for t in ts], t0, 120.0, 60.0, 15.0, 0, {})
    assert (res["rss"]["swings"]["end_mb"] - res["rss"]["swings"]["start_mb"]) / res["rss"]["swings"]["start_mb"] > 0.02
    assert abs(res["rss"]["swings"]["growth"]) < 0.02
    assert res["rss"]["leak"]["growth"] == pytest.approx(0.03, abs=1e-3)
    assert not res["checks"]["rss_growth_below_limit"]  # the leak fails the check


def test_a_map_that_swings_up_and_down_is_not_a_leak_but_its_floor_rising_is():
    """gsplat_mapper's RSS swings by tens of MB as its map grows and is pruned with each 8 s loop of
    the bag (measured: 428-493 MB over 6 min, no trend); a trend through every sample follows
    whichever swing is last, the floor trend does not. The same swings on a rising floor (+8 % over
    the window) fail the check."""
    rng = np.random.default_rng(5)
    t0 = 0.0
    ts = np.arange(0.0, 180.0, 3.0)
    swing = 455.0 + 30.0 * np.abs(np.sin(np.pi * ts / 8.0)) + rng.uniform(0.0, 8.0, len(ts))
    swing[ts > 150.0] += 25.0  # the last half-minute at the top of a swing
    rising = swing + 455.0 * 0.08 * np.clip((ts - 60.0) / 120.0, 0.0, None)
    res = evaluate({"swing": [(float(t), float(m)) for t, m in zip(ts, swing)],
                    "rising": [(float(t), float(m)) for t, m in zip(ts, rising)]},
                   [(float(t), 0.1) for t in ts], t0, 180.0, 60.0, 15.0, 0, {}, max_rss_growth=0.05)
    assert abs(res["rss"]["swing"]["growth"]) < 0.05, res["rss"]["swing"]["floors_mb"]
    assert res["rss"]["rising"]["growth"] > 0.05, res["rss"]["rising"]["floors_mb"]
    assert not res["checks"]["rss_growth_below_limit"]


def test_the_heap_and_shared_memory_floors_tell_a_heap_step_from_a_shared_memory_one():
    """lidar_esdf's RSS floor moves in steps (docs/reliability.md): one of the heap (RssAnon), one of
    the Fast DDS segments' pages (RssShmem); the soak keeps both floors per node and says them."""
    t0 = 100.0
    ts = t0 + np.arange(0.0, 240.0, 5.0)
    anon = np.where(ts - t0 < 150.0, 96.0, 98.45) + 0.5 * (np.arange(len(ts)) % 3 == 0)  # a 2.45 MB heap step
    shm = np.full(len(ts), 19.23)
    out = parts_floors({"lidar_esdf": [(float(t), float(a), float(s)) for t, a, s in zip(ts, anon, shm)]},
                       t0, 240.0, 60.0, 60.0)
    assert out["lidar_esdf"]["anon_mb"] == [96.0, 98.45] and out["lidar_esdf"]["shm_mb"] == [19.23, 19.23]
    assert len(out["lidar_esdf"]["samples"]) == len(ts)
    res = evaluate({"lidar_esdf": [(float(t), float(a + s + 56.0)) for t, a, s in zip(ts, anon, shm)]},
                   [(float(t), 0.1) for t in ts], t0, 240.0, 60.0, 60.0, 0, {})
    res.update(minutes=4, warmup_min=1, bucket_s=60.0, rate=1.0, bag="bag", commit="c", machine="m", loadavg="0",
               rss_parts=out)
    assert "lidar_esdf heap 96.0 -> 98.45, shared memory 19.23 -> 19.23" in markdown(res)


def test_child_pids_does_not_count_a_waiting_standby_as_the_node():
    """Children whose command line names ``splatblox_ros.nodes.<node>`` are that node, unless their
    ``/proc/<pid>/comm`` says they are a waiting standby (``splatblox-launch``); a standby that is
    told to start takes the node's name back and is the node from then on."""
    code = ("import sys, time\n"
            "name = sys.argv[1]\n"
            "if name != '-': open('/proc/self/comm', 'w').write(name)\n"
            "sys.stdin.readline()\n"
            "open('/proc/self/comm', 'w').write('python')\n"
            "time.sleep(30)\n")
    procs = {key: subprocess.Popen([sys.executable, "-c", code, comm, f"splatblox_ros.nodes.{node}"], stdin=subprocess.PIPE)
             for key, comm, node in [("node", "-", "lidar_esdf"), ("loading", STANDBY_LOADING, "gsplat_mapper"),
                                     ("ready", STANDBY_READY, "lidar_esdf")]}
    try:
        end = time.monotonic() + 20.0
        while time.monotonic() < end and not all(
                Path(f"/proc/{procs[k].pid}/comm").read_text().strip() == c for k, c in
                [("loading", STANDBY_LOADING), ("ready", STANDBY_READY)]):
            time.sleep(0.02)
        me = os.getpid()
        assert child_pids(me) == {"lidar_esdf": procs["node"].pid}
        assert standby_pids(me) == {"gsplat_mapper": procs["loading"].pid, "lidar_esdf": procs["ready"].pid}
        procs["node"].kill()  # the node dies, its standby is told to start
        procs["node"].wait()
        procs["ready"].stdin.write(b"go\n")
        procs["ready"].stdin.flush()
        end = time.monotonic() + 20.0
        while time.monotonic() < end and child_pids(me) != {"lidar_esdf": procs["ready"].pid}:
            time.sleep(0.02)
        assert child_pids(me) == {"lidar_esdf": procs["ready"].pid}
        assert standby_pids(me) == {"gsplat_mapper": procs["loading"].pid}
    finally:
        for p in procs.values():
            p.kill()
            p.wait()
