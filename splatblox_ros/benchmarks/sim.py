"""Simulator benchmarks (issue: outdoor simulator). Reference: one numpy pass over the same number
of rays (a ray-plane intersection: one division and a mask per ray). Target: a LiDAR scan plus a
camera frame within 100 ms on one core (10 Hz each, real time): 20 ms + 80 ms."""

from __future__ import annotations

import numpy as np

from splatblox_ros.benchmarks import benchmark


def _scene():
    from splatblox_ros.core.robot import load_robot
    from splatblox_ros.sim import make_scenario

    robot = load_robot("ghost")
    sc = make_scenario("S3", 0, robot)
    return robot, sc.world


def _plane_pass(n: int):
    rng = np.random.default_rng(0)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    o = np.array([0.0, 0.0, 0.5], np.float32)

    def run():
        t = (0.0 - o[2]) / d[:, 2]
        return np.where(t > 0, t, np.inf)

    return run


@benchmark("sim.lidar_scan_32x1024", reference="one numpy ray-plane pass over 32768 rays", target_ms=20.0, repeats=10)
def _lidar():
    robot, w = _scene()
    T = w.T_odom_lidar
    state = {"k": 0}

    def run():
        state["k"] += 1
        return w.lidar_scan(T, state["k"])

    return run, _plane_pass(32 * 1024)


@benchmark("sim.camera_frame_640x480", reference="one numpy ray-plane pass over 307200 rays", target_ms=80.0, repeats=8)
def _camera():
    robot, w = _scene()
    cam = robot.camera_model()
    T = w.T_odom_camera
    w.render(cam, T, 0)  # builds the pixel-ray bundle once (cached per camera model)
    state = {"k": 0}

    def run():
        state["k"] += 1
        return w.render(cam, T, state["k"])

    return run, _plane_pass(cam.width * cam.height)
