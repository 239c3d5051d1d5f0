"""``splatblox-sim-bag``: write a rosbag2 MCAP bag of a scripted drive through a scenario.

    splatblox-sim-bag --scenario S3 --seed 0 --duration 10 --robot ghost -o DIR

The robot follows the scenario's safe route (the shortest route that keeps clear of rigid objects,
smoothed) with pure pursuit, through the pliable vegetation. The bag holds the camera
(CompressedImage jpeg), camera info, the OS1 cloud, LIO-SAM-style odometry, and ground truth
(true odometry, png class images, the traversability grid, the scenario as JSON, goal, waypoints);
see docs/sim.md. Same arguments, same bytes: every stamp is simulated time.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from splatblox_ros.sim.planning import smooth_path
from splatblox_ros.sim.runner import PathFollower, SimConfig, Simulator
from splatblox_ros.sim.scenarios import SCENARIOS


def drive_messages(sim: Simulator, duration_s: float, speed: float, start_along: float, msgs):
    """Yield (topic, message, stamp_ns) of a scripted drive of ``duration_s`` seconds."""
    route = sim.scenario.safe_route()
    if route is None:
        raise RuntimeError(f"scenario {sim.cfg.scenario} seed {sim.cfg.seed} has no safe route")
    path = smooth_path(route.path)
    if start_along > 0:
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        i = int(np.searchsorted(s, min(start_along, s[-1] - 1.0)))
        j = min(len(path) - 1, i + 5)
        yaw = float(np.arctan2(path[j, 1] - path[i, 1], path[j, 0] - path[i, 0]))
        sim.world.place_robot(sim.robot, float(path[i, 0]), float(path[i, 1]), yaw)
        path = path[i:]
    follower = PathFollower(path, speed=speed)
    for m in msgs.static_messages(sim.now_ns):
        yield ("/" + m[0], m[1], m[2])
    events = sim.sense()
    end_tick = int(round(duration_s / sim.dt))
    while True:
        for ev in events:
            for topic, msg, stamp in msgs.event_messages(ev):
                yield ("/" + topic, msg, stamp)
        if sim.tick >= end_tick:
            break
        s = sim.world.state
        events = sim.step(follower.command(s.x, s.y, s.yaw))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="splatblox-sim-bag", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="S3", choices=SCENARIOS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=10.0, help="[s] simulated time to record")
    p.add_argument("--robot", default="ghost", help="robot preset (ghost, jackal) or YAML path")
    p.add_argument("--speed", type=float, default=0.8, help="[m/s] cruise speed of the scripted drive")
    p.add_argument("--start-along", type=float, default=0.0, help="[m] start this far along the safe route")
    p.add_argument("--lidar-columns", type=int, default=1024, choices=(512, 1024, 2048))
    p.add_argument("--jpeg-quality", type=int, default=85)
    p.add_argument("--odometry-pose-frame", default="base", choices=("base", "lidar"))
    p.add_argument("-o", "--output", required=True, help="bag directory to create")
    p.add_argument("--overwrite", action="store_true", help="replace an existing bag directory")
    a = p.parse_args(argv)
    if not 0 < a.duration <= 600:
        p.error(f"--duration must be in (0, 600] s, got {a.duration}")
    if not 0 < a.speed <= 2.0:
        p.error(f"--speed must be in (0, 2] m/s, got {a.speed}")
    # imports that need ROS message packages come after argument parsing (fast --help)
    from splatblox_ros.bag.model import BagError  # noqa: PLC0415 - ROS (message types, the bag writer) only when a bag is written
    from splatblox_ros.bag.writer import write_bag  # noqa: PLC0415 - ROS (message types, the bag writer) only when a bag is written
    from splatblox_ros.convert.sim import SimMessages  # noqa: PLC0415 - ROS (message types, the bag writer) only when a bag is written

    try:
        sim = Simulator(SimConfig(scenario=a.scenario, seed=a.seed, robot=a.robot, lidar_columns=a.lidar_columns))
        msgs = SimMessages(sim, compressed=True, jpeg_quality=a.jpeg_quality, odometry_pose_frame=a.odometry_pose_frame)
        out = write_bag(a.output, drive_messages(sim, a.duration, a.speed, a.start_along, msgs), overwrite=a.overwrite)
    except (ValueError, FileNotFoundError, RuntimeError, BagError) as exc:
        print(f"splatblox-sim-bag: {exc}", file=sys.stderr)
        return 2
    size = sum(f.stat().st_size for f in Path(out).iterdir())
    print(f"wrote {out} ({size / 1e6:.1f} MB, {sim.tick * sim.dt:.1f} s simulated, {sim.collisions} collision ticks)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
