"""End to end over real DDS: the demo's graph (separate processes) on the bundled bag.

Bring-up on loopback with an isolated domain, replay of the bundled S3 bag, recording of the outputs,
then: /fused_esdf and /fused_costmap at >= 1 Hz with the right frames and stamps; in the front region
the pliable vegetation of the scene is traversable in /fused_costmap while it is blocked in
/lidar_esdf/costmap; rigid objects are blocked in both. The demo exits non-zero if any node died.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from splatblox_ros.bag.messages import read_messages
from splatblox_ros.convert.esdf import esdf_from_cloud
from splatblox_ros.convert.occupancy import occupancy_to_grid
from splatblox_ros.convert.time import stamp_to_ns
from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.traversability.region import FrontRegion
from splatblox_ros.tools.demo import default_bag
from splatblox_ros.tools.demo_report import OCC_BLOCKED, Recording

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.serial]
RATE = 0.5  # the bag at half speed: the graph shares two cores with the test runner


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    env = dict(os.environ)
    env.pop("SPLATBLOX_CLIPSEG_MODEL", None)  # the colour backend, as CI has no weights
    p = subprocess.run([sys.executable, "-m", "splatblox_ros.tools.demo", "--out", str(out), "--rate", str(RATE)],
                       capture_output=True, text=True, timeout=420, env=env)
    assert p.returncode == 0, f"demo failed (a node died?):\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return out, Recording.load(out / "recorded"), p.stdout


def _truth(bag):
    for _, msg, _ in read_messages(bag, ["/sim/ground_truth/traversability"]):
        return occupancy_to_grid(msg)
    pytest.fail("bundled bag has no /sim/ground_truth/traversability")


def test_outputs_arrive_with_frames_and_stamps(demo_run):
    out, rec, stdout = demo_run
    assert "colour backend" in stdout and "DEGRADED" in stdout  # says plainly which backend ran
    for topic in ("/fused_esdf", "/fused_costmap"):
        assert rec.count(topic) >= 3, f"{topic}: {rec.count(topic)} messages"
        # receive times are sim time (the bag's /clock), so the rate is in bag time
        assert rec.rate_hz(topic) >= 1.0, f"{topic} at {rec.rate_hz(topic):.2f} Hz"
        assert all(m.header.frame_id == "odom" for _, _, m in rec.topics[topic])
    scans = {stamp_to_ns(m.header.stamp) for _, m, _ in read_messages(default_bag(), ["/ouster/points"])}
    lidar = {s for _, s, _ in rec.topics["/lidar_esdf/esdf"]}
    fused = {s for _, s, _ in rec.topics["/fused_esdf"]}
    assert lidar <= scans and fused <= scans  # each output carries the stamp of the scan it came from
    assert rec.count("/gsplat/esdf") >= 2 and {s for _, s, _ in rec.topics["/gsplat/esdf"]} <= scans
    assert (out / "overview.png").stat().st_size > 10_000 and (out / "summary.txt").read_text().count("Hz") > 5


def test_pliable_crossing_is_traversable_only_in_the_fused_costmap(demo_run):
    _, rec, _ = demo_run
    robot = load_robot("ghost")
    truth = _truth(default_bag())
    tf = rec.tf(robot)
    region = FrontRegion()
    fused = rec.by_stamp("/fused_costmap")
    lidar = rec.by_stamp("/lidar_esdf/costmap")
    gsplat = rec.topics.get("/gsplat/esdf", [])
    assert gsplat, "no GSplat ESDF was published"
    pliable_stats, rigid_stats, inside = [], [], []
    for s in sorted(set(fused) & set(lidar)):
        hit = rec.nearest("/gsplat/esdf", s, before=True)
        if hit is None or s - hit[0] > 1.5e9:
            continue  # no recent GSplat ESDF: the fusion is LiDAR-only there by design
        T = tf.lookup("odom", "base_link", s)
        footprint = np.vstack([robot.footprint_polygon(), [[0.0, 0.0]]]) @ T[:2, :2].T + T[:2, 3]
        if (truth.sample(footprint, fill=-1) == 50).any():
            # the robot is inside the vegetation: the simulated camera then sees a wall of leaves a
            # few decimetres ahead (docs/sim.md), so the front region is judged on the approach only
            inside.append(s)
            continue
        fg, lg = occupancy_to_grid(fused[s]), occupancy_to_grid(lidar[s])
        X, Y = fg.cell_centres()
        xy = np.stack([X.ravel(), Y.ravel()], 1)
        gt = truth.sample(xy, fill=-1).reshape(fg.shape)
        lv = lg.sample(xy, fill=-1).reshape(fg.shape)
        seen_by_camera = np.isfinite(esdf_from_cloud(hit[1]).sample(xy)).reshape(fg.shape)
        front = region.grid_mask(fg, T) & (fg.data >= 0) & (lv >= 0)
        pliable = front & (gt == 50) & seen_by_camera
        rigid = front & (gt == 100)
        if pliable.sum() >= 50:
            pliable_stats.append((np.mean(lv[pliable] >= OCC_BLOCKED), np.mean(fg.data[pliable] < OCC_BLOCKED)))
        if rigid.sum() >= 20:
            rigid_stats.append((np.mean(fg.data[rigid] >= OCC_BLOCKED), np.mean(lv[rigid] >= OCC_BLOCKED)))
    assert pliable_stats, "no fused costmap whose front region holds camera-observed pliable vegetation"
    assert rigid_stats, "no fused costmap whose front region holds rigid objects"
    lidar_blocks, fused_frees = np.array(pliable_stats).T
    fused_rigid, lidar_rigid = np.array(rigid_stats).T
    # where the camera has seen the pliable crossing, the LiDAR costmap blocks it and the fused one does not
    assert np.median(lidar_blocks) >= 0.6, f"LiDAR should block the vegetation: {lidar_blocks}"
    assert np.median(fused_frees) >= 0.6, f"fused should pass the vegetation: {fused_frees}"
    # rigid objects stay blocked in both
    assert np.median(fused_rigid) >= 0.8 and np.median(lidar_rigid) >= 0.8, (fused_rigid, lidar_rigid)
