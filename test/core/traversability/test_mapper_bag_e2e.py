"""The gsplat_mapper with the segmentation node over real DDS on the bundled simulator bag.

Both nodes run as separate processes (as ``splatblox-launch`` starts them, with the shipped YAML),
the bag plays from the test process, and ``/gsplat/esdf`` comes out: at a steady rate, each stamped
with one of the bag's scan stamps, in ``odom``, with the splat optimisation on and within its
per-update time budget (read from the mapper's ``/diagnostics``).
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Image, PointCloud2

from splatblox_ros.bag.messages import read_messages
from splatblox_ros.convert.esdf import esdf_from_cloud
from splatblox_ros.convert.time import stamp_to_ns
from splatblox_ros.core.robot import config_dir
from splatblox_ros.ros.graph import Graph, bag_node_params, node_command
from splatblox_ros.ros.qos import MAP_QOS, SENSOR_QOS
from splatblox_ros.tools.demo import default_bag
from splatblox_ros.tools.replay import ReplayOptions, replay

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.serial]
RATE = 0.5  # half speed: two nodes and the player share two cores
INPUTS = ("/ouster/points", "/camera/image_raw/compressed", "/camera/camera_info", "/lio_sam/mapping/odometry")
NODES = ("segmentation", "gsplat_mapper")


def _latest_diag(diags: list, node: str) -> dict[str, str]:
    for _, msg in reversed(diags):
        for st in msg.status:
            if st.name == f"splatblox/{node}":
                return {kv.key: kv.value for kv in st.values}
    return {}


@pytest.fixture
def graph(tmp_path):
    bag = default_bag()
    extra = bag_node_params(bag)
    g = Graph(tmp_path / "logs")
    for n in NODES:
        params = extra.get(n, []) + (["backend:=color"] if n == "segmentation" else [])
        g.start(n, node_command(n, "ghost", config_dir(), True, params))
    yield g
    g.stop()


def test_bag_in_gsplat_esdf_out_at_a_steady_rate(ros, graph):
    bag = default_bag()
    scan_stamps = {stamp_to_ns(m.header.stamp) for _, m, _ in read_messages(bag, ["/ouster/points"])}
    budget_s = float(yaml.safe_load((config_dir() / "gsplat_mapper.yaml").read_text())
                     ["gsplat_mapper"]["ros__parameters"]["gsplat.update_budget_s"])
    esdf = ros.subscribe(PointCloud2, "/gsplat/esdf", MAP_QOS)
    costs = ros.subscribe(Image, "/traversability/cost_image", SENSOR_QOS)
    diags = ros.subscribe(DiagnosticArray, "/diagnostics", MAP_QOS)

    def logs() -> str:
        return "\n".join(f"--- {c.name} (exit {c.proc.poll()}):\n{c.last_lines(20)}" for c in graph.children)

    # both nodes are up (subscribed) before the bag plays: torch imports take seconds
    up = ros.wait_for(lambda: all(ros.probe.count_subscribers(t) >= 1 for t in (*INPUTS, "/traversability/cost_image")),
                      timeout=60.0)
    assert up and not graph.dead(), f"nodes did not come up:\n{logs()}"
    stats = replay(bag, ReplayOptions(rate=RATE, clock_hz=100.0, topics=INPUTS, delay_s=1.0, progress=False),
                   context=ros.context)
    assert stats.error is None and stats.published.get("/ouster/points", 0) >= 20
    ros.wait_for(lambda: False, timeout=2.0)  # let the last update through
    assert not graph.dead(), f"a node died:\n{logs()}"
    d = _latest_diag(diags, "gsplat_mapper")
    drops = {k: v for k, v in d.items() if k.startswith("dropped/")}
    assert len(esdf) >= 6, f"{len(esdf)} ESDFs for {stats.published['/ouster/points']} scans; diagnostics {d}\n{logs()}"
    stamps = [stamp_to_ns(m.header.stamp) for _, m in esdf]
    assert set(stamps) <= scan_stamps and all(m.header.frame_id == "odom" for _, m in esdf)
    assert stamps == sorted(stamps)
    # Steady: the mapper works on the newest cost image whenever it is free (cost images that arrive
    # while it is busy are replaced by newer ones, by design), so in bag time its output has no
    # silence longer than 1 s, or than the segmentation's own.
    cost_stamps = np.array(sorted(stamp_to_ns(m.header.stamp) for _, m in costs))
    gaps_s = np.diff(np.array(stamps[2:])) * 1e-9  # after the first two updates (torch warm-up)
    cost_gaps_s = np.diff(cost_stamps[cost_stamps >= stamps[2]]) * 1e-9
    assert gaps_s.max() <= max(1.0, cost_gaps_s.max() + 0.5), (
        f"gaps between ESDFs [s]: {np.round(gaps_s, 2)}, between cost images: {np.round(cost_gaps_s, 2)}; drops {drops}")
    # The optimisation ran in (nearly) every update and kept to its budget: the median call within it
    # plus scheduling noise; it never stalls the node.
    # (/diagnostics runs on the bag's clock, so its last message is from just before the bag ended)
    updates, optimised = int(d["updates"]), int(d["updates_optimised"])
    assert updates >= 0.8 * len(esdf) and optimised >= 0.8 * updates, (
        f"{optimised} of {updates} updates optimised for {len(esdf)} ESDFs; stops {d.get('optimise_stops')}; "
        f"optimise median {d.get('time/optimise median [ms]')} ms, total {d.get('time/total median [ms]')} ms; "
        f"skipped calls' smallest iteration {d.get('time/optimise_skipped_needed median [ms]')} ms predicted")
    opt_ms = float(d["time/optimise median [ms]"])
    assert opt_ms <= 1e3 * budget_s * 1.25, d
    g = esdf_from_cloud(esdf[-1][1])
    assert np.isfinite(g.data).sum() > 500 and (g.data[np.isfinite(g.data)] > 0).any()
    # Scan stamp to publish, in bag time (the bag plays at RATE, so a wall second is RATE bag seconds).
    latency_ms = float(d["time/latency_scan_to_publish median [ms]"])
    assert 0 < latency_ms < 1000.0 * RATE * 2.0, f"median latency {latency_ms:.0f} ms (bag time)"
    print(f"\nbag e2e: {len(esdf)} ESDFs for {len(cost_stamps)} cost images and {stats.published['/ouster/points']} scans "
          f"(bag at {RATE}x); update rate {d.get('rate/update [Hz]')} Hz wall; optimise median {opt_ms:.0f} ms "
          f"(budget {1e3 * budget_s:.0f}), {optimised}/{updates} updates optimised; total {d.get('time/total median [ms]')} ms; "
          f"latency {latency_ms:.0f} ms bag time (= {latency_ms / RATE:.0f} ms wall); drops {drops}")
