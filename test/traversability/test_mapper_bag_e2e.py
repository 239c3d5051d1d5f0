"""The gsplat_mapper with the segmentation node over real DDS on the bundled simulator bag.

Bag in (camera, LiDAR, camera info, odometry), segmentation's cost images in between, and
``/gsplat/esdf`` out: at a steady rate, each stamped with one of the bag's scan stamps, in ``odom``,
with the splat optimisation on and within its per-update time budget.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from sensor_msgs.msg import Image, PointCloud2

from splatblox_ros.convert.esdf import esdf_from_cloud
from splatblox_ros.convert.time import stamp_to_ns
from splatblox_ros.core.robot import config_dir
from splatblox_ros.nodes.gsplat_mapper import GSplatMapperNode
from splatblox_ros.nodes.segmentation import SegmentationNode
from splatblox_ros.ros.qos import MAP_QOS, SENSOR_QOS
from splatblox_ros.tools.bagio import read_bag
from splatblox_ros.tools.demo import default_bag
from splatblox_ros.tools.replay import ReplayOptions, replay

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.serial]
RATE = 0.5  # half speed: both nodes, the player and the test share two cores in one process


@pytest.mark.xfail(strict=False, reason=(
    "intermittent since 14:00 on 2026-12-13, on an idle machine too: with the segmentation node, the mapper "
    "and the bag player sharing one Python process (one GIL, a 4-thread executor), some runs get 1-4 ESDFs "
    "for 81 scans (drops: pose_gap, no_scan_within_tolerance, superseded). The same graph as separate "
    "processes (test/e2e) keeps its rate. Open in issue #6: run the nodes as processes here, or find the stall."))
def test_bag_in_gsplat_esdf_out_at_a_steady_rate(ros):
    bag = default_bag()
    scan_stamps = set()
    for topic, _, raw, _ in read_bag(bag):
        if topic == "/ouster/points":
            from rclpy.serialization import deserialize_message

            scan_stamps.add(stamp_to_ns(deserialize_message(raw, PointCloud2).header.stamp))
    # Simulated time from the player's /clock, so stamps and the latency diagnostic share one clock.
    ros.make(SegmentationNode, {"compressed": True, "backend": "color", "use_sim_time": True})
    # Optimisation on, with the shipped YAML's budget: the splat core sizes each iteration to the
    # time left (a full view of this map can take seconds on the shared 2-core machine).
    budget_s = float(yaml.safe_load((config_dir() / "gsplat_mapper.yaml").read_text())
                     ["gsplat_mapper"]["ros__parameters"]["gsplat.update_budget_s"])
    mapper = ros.make(GSplatMapperNode, {"gsplat.update_budget_s": budget_s, "use_sim_time": True})
    opt_calls: list = []  # (OptimiseStats, wall s) per update
    splats = mapper._mapper.volume.mapper
    optimise = splats.optimise

    def timed_optimise(budget=None):
        t0 = time.perf_counter()
        out = optimise(budget)
        opt_calls.append((out, time.perf_counter() - t0))
        return out

    splats.optimise = timed_optimise
    esdf = ros.subscribe(PointCloud2, "/gsplat/esdf", MAP_QOS)
    costs = ros.subscribe(Image, "/traversability/cost_image", SENSOR_QOS)
    stats = replay(bag, ReplayOptions(rate=RATE, clock_hz=100.0, wait_subscribers_s=10.0, delay_s=0.5,
                                             progress=False),
                   context=ros.context)
    assert stats.error is None and stats.published.get("/ouster/points", 0) >= 20
    ros.wait_for(lambda: False, timeout=2.0)  # let the last update finish
    drops = dict(mapper._diag.drops)
    assert len(esdf) >= 4, f"{len(esdf)} ESDFs for {stats.published.get('/ouster/points')} scans; drops {drops}"
    stamps = [stamp_to_ns(m.header.stamp) for _, m in esdf]
    assert set(stamps) <= scan_stamps and all(m.header.frame_id == "odom" for _, m in esdf)
    assert stamps == sorted(stamps)
    # Steady: the mapper works on the newest cost image whenever it is free (cost images that arrive
    # while it is busy are replaced by newer ones, by design), so in bag time its output has no
    # silence longer than 1 s, or than the segmentation's own (in-process it can be the slow stage).
    cost_stamps = np.array(sorted(stamp_to_ns(m.header.stamp) for _, m in costs))
    assert len(esdf) >= 6, f"{len(esdf)} ESDFs for {len(cost_stamps)} cost images; drops {drops}"
    gaps_s = np.diff(np.array(stamps[2:])) * 1e-9  # after the first two updates (torch warm-up)
    stage_ms = {k: [round(v) for v in mapper._diag._timings[k]] for k in ("spawn", "optimise", "ground", "grid_esdf", "total")}
    print(f"\nper-update stage times [ms]: {stage_ms}")
    cost_gaps_s = np.diff(cost_stamps[cost_stamps >= stamps[2]]) * 1e-9
    assert gaps_s.max() <= max(1.0, cost_gaps_s.max() + 0.5), (
        f"gaps between ESDFs [s]: {np.round(gaps_s, 2)}, between cost images: {np.round(cost_gaps_s, 2)}; drops {drops}; "
        f"first totals [ms] {stage_ms['total'][:5]}, spawn {stage_ms['spawn'][:5]}")
    # The optimisation ran in (nearly) every update and kept to its budget: the median call within
    # it plus scheduling noise (other processes share the two cores); it never stalls the node.
    runs = opt_calls[2:]
    opt_ms = np.array([1e3 * dt for _, dt in runs])
    ran = np.array([st.iterations > 0 for st, _ in runs])
    print(f"\noptimise per update [ms] (budget {1e3 * budget_s:.0f}): median {np.median(opt_ms):.0f}, max {opt_ms.max():.0f}; "
          f"iterations {[st.iterations for st, _ in runs]}")
    assert ran.mean() >= 0.8, [(st.iterations, st.stop, round(st.next_ms), round(1e3 * dt)) for st, dt in runs]
    assert np.median(opt_ms) <= 1e3 * budget_s * 1.25, np.round(opt_ms)
    g = esdf_from_cloud(esdf[-1][1])
    assert np.isfinite(g.data).sum() > 500 and (g.data[np.isfinite(g.data)] > 0).any()
    summary = mapper._diag.summary()
    # Scan stamp to publish, in bag time (the bag plays at RATE, so a wall second is RATE bag seconds).
    latency_ms = float(summary["time/latency_scan_to_publish median [ms]"])
    assert 0 < latency_ms < 1000.0 * RATE * 2.0, f"median latency {latency_ms:.0f} ms (bag time)"
    print(f"\nbag e2e: {len(esdf)} ESDFs for {len(cost_stamps)} cost images, rate/update {summary.get('rate/update [Hz]')} Hz (wall, bag at {RATE}x), "
          f"total {summary.get('time/total median [ms]')} ms, latency {latency_ms:.0f} ms bag time "
          f"(= {latency_ms / RATE:.0f} ms wall), drops {drops}")
