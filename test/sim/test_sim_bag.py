"""splatblox-sim-bag: topics, stamps, determinism (same arguments, same bytes)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("rclpy")

from splatblox_ros.bag.messages import deserialize
from splatblox_ros.bag.reader import read_bag
from splatblox_ros.tools.sim_bag import main

ARGS = ["--scenario", "S3", "--seed", "1", "--duration", "0.4", "--lidar-columns", "512", "--start-along", "3.0"]


def _bag_bytes(d):
    return b"".join(f.read_bytes() for f in sorted(d.iterdir()))


def test_sim_bag_contents_and_determinism(tmp_path):
    a, b, c = tmp_path / "a" / "bag", tmp_path / "b" / "bag", tmp_path / "c" / "bag"  # same bag name: it is in the files
    for d in (a, b, c):
        d.parent.mkdir()
    assert main([*ARGS, "-o", str(a)]) == 0
    assert main([*ARGS, "-o", str(b)]) == 0
    assert main([*ARGS[:3], "2", *ARGS[4:], "-o", str(c)]) == 0
    assert _bag_bytes(a) == _bag_bytes(b), "same arguments must give the same bytes"
    assert _bag_bytes(a) != _bag_bytes(c), "another seed gives another bag"
    msgs = list(read_bag(a))
    topics = {}
    for m in msgs:
        topics.setdefault(m[0], []).append(m)
    for t in ("/ouster/points", "/camera/image_raw/compressed", "/camera/camera_info", "/lio_sam/mapping/odometry",
              "/sim/ground_truth/odometry", "/sim/ground_truth/class_image/compressed", "/sim/ground_truth/traversability",
              "/sim/scenario", "/sim/goal_pose", "/sim/waypoints"):
        assert t in topics, t
    assert len(topics["/ouster/points"]) == 5  # 0.0, 0.1, ..., 0.4 s at 10 Hz
    stamps = [m[3] for m in topics["/ouster/points"]]
    assert np.allclose(np.diff(stamps), 100_000_000) and stamps[0] == 100_000_000_000
    cloud = deserialize(topics["/ouster/points"][0][2], topics["/ouster/points"][0][1])
    assert (cloud.height, cloud.width, cloud.header.frame_id) == (32, 512, "os_sensor")
    scen = json.loads(deserialize(topics["/sim/scenario"][0][2], "std_msgs/msg/String").data)
    assert scen["name"] == "S3" and scen["geometry_blocked"] is True
    # the scripted drive moves forward along the route
    odo = [deserialize(m[2], m[1]) for m in topics["/lio_sam/mapping/odometry"]]
    xs = [o.pose.pose.position.x for o in odo]
    assert xs[-1] > xs[0] + 0.05


def test_sim_bag_bad_arguments(tmp_path, capsys):
    assert main(["--scenario", "S3", "--seed", "-1", "--duration", "0.1", "-o", str(tmp_path / "x")]) == 2
    assert "seed" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--scenario", "S3", "--duration", "0", "-o", str(tmp_path / "y")])
