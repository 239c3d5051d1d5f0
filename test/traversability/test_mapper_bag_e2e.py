"""The gsplat_mapper with the segmentation node over real DDS on the bundled simulator bag.

Bag in (camera, LiDAR, camera info, odometry), segmentation's cost images in between, and
``/gsplat/esdf`` out: at a steady rate, each stamped with one of the bag's scan stamps, in ``odom``.
"""

from __future__ import annotations

import numpy as np
import pytest
from sensor_msgs.msg import Image, PointCloud2

from splatblox_ros.convert.esdf import esdf_from_cloud
from splatblox_ros.convert.time import stamp_to_ns
from splatblox_ros.nodes.gsplat_mapper import GSplatMapperNode
from splatblox_ros.nodes.segmentation import SegmentationNode
from splatblox_ros.ros.qos import MAP_QOS, SENSOR_QOS
from splatblox_ros.tools.bagio import read_bag
from splatblox_ros.tools.demo import default_bag
from splatblox_ros.tools.replay import ReplayOptions, replay

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.serial]
RATE = 0.5  # half speed: both nodes, the player and the test share two cores in one process


def test_bag_in_gsplat_esdf_out_at_a_steady_rate(ros):
    bag = default_bag()
    scan_stamps = set()
    for topic, _, raw, _ in read_bag(bag):
        if topic == "/ouster/points":
            from rclpy.serialization import deserialize_message

            scan_stamps.add(stamp_to_ns(deserialize_message(raw, PointCloud2).header.stamp))
    # Simulated time from the player's /clock, so stamps and the latency diagnostic share one clock.
    ros.make(SegmentationNode, {"compressed": True, "backend": "color", "use_sim_time": True})
    # Optimisation off: its time is the splat core's (issue #5, benchmarked there), and on a shared
    # 2-core machine one iteration can take seconds; this test is about the node's data flow and rate.
    mapper = ros.make(GSplatMapperNode, {"gsplat.max_iterations": 0, "use_sim_time": True})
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
    g = esdf_from_cloud(esdf[-1][1])
    assert np.isfinite(g.data).sum() > 500 and (g.data[np.isfinite(g.data)] > 0).any()
    summary = mapper._diag.summary()
    # Scan stamp to publish, in bag time (the bag plays at RATE, so a wall second is RATE bag seconds).
    latency_ms = float(summary["time/latency_scan_to_publish median [ms]"])
    assert 0 < latency_ms < 1000.0 * RATE * 2.0, f"median latency {latency_ms:.0f} ms (bag time)"
    print(f"\nbag e2e: {len(esdf)} ESDFs for {len(cost_stamps)} cost images, rate/update {summary.get('rate/update [Hz]')} Hz (wall, bag at {RATE}x), "
          f"total {summary.get('time/total median [ms]')} ms, latency {latency_ms:.0f} ms bag time "
          f"(= {latency_ms / RATE:.0f} ms wall), drops {drops}")
