"""``splatblox-navbench --ros``: trials with the real node graph against the ``sim`` node over DDS.

The in-process benchmark (``runner.py``) runs the nodes' cores in simulated time; this mode runs
the nodes themselves, as separate processes (``splatblox-launch``'s :class:`~splatblox_ros.ros.graph.Graph`,
the shipped YAML files, ``use_sim_time``), against the ``sim`` node on the wall clock, and judges
each trial by the same rules (``TrialConfig``) from what the sim publishes: the true pose
(``/sim/ground_truth/odometry``), its collision count (its ``/diagnostics``) and its clock. It shows
that the two agree; it is slower (real time or slower) and not deterministic (scheduling).

Methods: ``lidar_esdf`` (LiDAR ESDF -> its costmap -> follower) and ``ours_means`` / ``ours_all``
(segmentation, LiDAR ESDF, GSplat mapper, fusion -> ``/fused_costmap`` -> follower). DWA has no node
(it is a benchmark baseline, ``navbench/dwa.py``), so it has no ROS trial.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from splatblox_ros.core.robot import config_dir, load_robot
from splatblox_ros.core.units import NS
from splatblox_ros.navbench.config import BenchConfig
from splatblox_ros.navbench.metrics import FreezeMonitor, TrialResult
from splatblox_ros.ros.graph import Graph, node_command
from splatblox_ros.sim.scenarios import make_scenario

ROS_METHODS = ("lidar_esdf", "ours_means", "ours_all")


@dataclass(frozen=True)
class GraphNode:
    """One process of a method's graph: node name, ``name:=value`` parameters, ``from:=to`` remaps."""

    node: str
    params: tuple[str, ...] = ()
    remaps: tuple[str, ...] = ()


def graph_for(method: str, cfg: BenchConfig) -> list[GraphNode]:
    """The processes of ``method``'s graph. Every node runs its shipped params file; the only
    parameters added are the method's own (``ours_means``: sample fraction 0) and the optimisation
    knob of ``cfg.method`` (off), as the in-process trials; the front depth is the robot preset's
    (:func:`robot_argument`)."""
    if method not in ROS_METHODS:
        raise ValueError(f"--ros runs one of {ROS_METHODS}, got {method!r} (DWA has no node)")
    m = cfg.method
    follower = GraphNode("mppi_follower", (), ("fused_costmap:=/lidar_esdf/costmap",) if method == "lidar_esdf" else ())
    lidar = GraphNode("lidar_esdf")
    if method == "lidar_esdf":
        return [lidar, follower]
    mapper = ["mapper.sample_fraction:=0.0"] if method == "ours_means" else []
    if not m.optimisation:
        mapper.append("gsplat.max_iterations:=0")
    return [GraphNode("segmentation"), lidar, GraphNode("gsplat_mapper", tuple(mapper)), GraphNode("esdf_fusion"), follower]


def robot_argument(cfg: BenchConfig, out_dir: Path) -> str:
    """The ``robot`` parameter of a trial's nodes: the preset's name, or, for the front-depth ablation,
    a copy of the preset with that ``front_region.depth`` written to ``out_dir`` (the front region is
    the robot preset's setting, shared by the mapper and the fusion)."""
    if not cfg.method.front_depth:
        return load_robot(cfg.robot).name
    src = Path(cfg.robot) if Path(cfg.robot).suffix else config_dir() / "robots" / f"{cfg.robot}.yaml"
    preset = yaml.safe_load(src.read_text())
    preset["front_region"] = {**preset.get("front_region", {}), "depth": float(cfg.method.front_depth)}
    out = Path(out_dir) / f"{preset['name']}_front_depth_{cfg.method.front_depth:g}.yaml"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(yaml.safe_dump(preset, sort_keys=False))
    return str(out)


def sim_params(scenario: str, seed: int, cfg: BenchConfig) -> tuple[str, ...]:
    """The sim node's parameters for a trial: scenario, seed, sensor rates and columns, odometry error."""
    tm, od = cfg.timing, cfg.odometry
    cols = (f"lidar_columns:={tm.lidar_columns}",) if tm.lidar_columns else ()
    return (f"scenario:={scenario}", f"seed:={seed}", *cols, f"lidar_rate_hz:={tm.lidar_rate_hz}",
            f"camera_rate_hz:={tm.camera_rate_hz}",
            *(f"odometry.{f.name}:={float(getattr(od, f.name))}" for f in dataclasses.fields(od)))


def _command(g: GraphNode, robot: str) -> list[str]:
    cmd = node_command(g.node, robot, config_dir(), g.node != "sim", list(g.params))
    for r in g.remaps:
        cmd += ["-r", r]
    return cmd


class _Monitor:
    """What the judge sees over DDS: true poses (sim time), the sim's collision count."""

    def __init__(self, context) -> None:
        from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415 - ROS only when a --ros trial runs
        from nav_msgs.msg import Odometry  # noqa: PLC0415 - ROS only when a --ros trial runs
        from nav_msgs.msg import Path as PathMsg  # noqa: PLC0415 - ROS only when a --ros trial runs
        from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415 - ROS only when a --ros trial runs
        from rclpy.node import Node  # noqa: PLC0415 - ROS only when a --ros trial runs

        from splatblox_ros.ros.qos import GOAL_QOS, MAP_QOS, ODOMETRY_QOS  # noqa: PLC0415 - ROS only when a --ros trial runs

        self.lock = threading.Lock()
        self.poses: list[tuple[int, float, float, float]] = []  # (stamp ns, x, y, yaw)
        self.collisions = 0
        self.follower_state = ""
        self.node = Node("navbench_ros_judge", context=context)
        self.node.create_subscription(Odometry, "/sim/ground_truth/odometry", self._on_odom, ODOMETRY_QOS)
        self.estimate: tuple[float, float] | None = None  # newest odometry (what the robot believes)
        self.node.create_subscription(Odometry, "/lio_sam/mapping/odometry", self._on_estimate, ODOMETRY_QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, MAP_QOS)
        self.waypoints = self.node.create_publisher(PathMsg, "/waypoints", GOAL_QOS)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_odom(self, msg) -> None:
        from splatblox_ros.convert.time import stamp_to_ns  # noqa: PLC0415 - ROS only when a --ros trial runs

        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        with self.lock:
            self.poses.append((stamp_to_ns(msg.header.stamp), float(p.x), float(p.y), yaw))

    def _on_estimate(self, msg) -> None:
        p = msg.pose.pose.position
        with self.lock:
            self.estimate = (float(p.x), float(p.y))

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            if st.name == "splatblox/sim" and "collisions" in values:
                with self.lock:
                    self.collisions = max(self.collisions, int(values["collisions"]))
            elif st.name == "splatblox/mppi_follower":
                self.follower_state = st.message

    def send_waypoints(self, waypoints: np.ndarray, stamp_ns: int) -> None:
        """The scenario's waypoints to the follower (the sim's latched copy reaches only subscribers
        matched before it was published; the follower subscribes volatile, like RViz's goal tool)."""
        from splatblox_ros.convert.navigation import path_msg  # noqa: PLC0415 - ROS only when a --ros trial runs
        from splatblox_ros.convert.time import make_header  # noqa: PLC0415 - ROS only when a --ros trial runs

        self.waypoints.publish(path_msg(np.asarray(waypoints, np.float64)[:, :2], make_header("odom", stamp_ns)))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.executor.remove_node(self.node)
        self.node.destroy_node()


def run_ros_trial(scenario: str, seed: int, method: str, cfg: BenchConfig, log_dir: Path,
                  start_timeout_s: float = 90.0) -> TrialResult:
    """One trial of ``method``'s node graph against the sim node; judged like ``runner.run_trial``.

    ``start_timeout_s``: wall seconds allowed for the nodes to come up, and for the sim's clock to
    advance at all. Raises RuntimeError naming the process and its log tail when a node dies, or
    when the nodes or the sim's clock do not come within that time.
    """
    import rclpy  # noqa: PLC0415 - ROS only when a --ros trial runs

    t_wall = time.perf_counter()
    robot = load_robot(cfg.robot)
    sc = make_scenario(scenario, seed, robot)  # the sim node builds the same scene from (name, seed, robot)
    tr = cfg.trial
    goal, start = np.asarray(sc.goal[:2], float), np.asarray(sc.start[:2], float)
    straight = float(np.hypot(*(goal - start)))
    limit_ns = int(tr.time_limit(straight) * NS)
    graph = Graph(log_dir)
    context = rclpy.Context()
    rclpy.init(context=context)
    judge = _Monitor(context)
    outcome, detail, t_end_ns = "timeout", f"time limit {limit_ns / NS:.0f} s", 0
    try:
        nodes = graph_for(method, cfg)
        robot_arg = robot_argument(cfg, log_dir)
        for g in nodes:
            graph.start(g.node, _command(g, robot_arg))
        # the sim's clock starts with it: start it once every node is up (torch imports take seconds)
        wall_deadline = time.monotonic() + start_timeout_s
        while not {g.node for g in nodes} <= set(judge.node.get_node_names()):
            if graph.dead() or time.monotonic() > wall_deadline:
                missing = sorted({g.node for g in nodes} - set(judge.node.get_node_names()))
                raise RuntimeError(f"nodes {missing} not up within {start_timeout_s:.0f} s; "
                                   + "; ".join(graph.report(c) for c in graph.dead()))
            time.sleep(0.2)
        time.sleep(2.0)  # node names appear at construction; let subscriptions match
        sim = GraphNode("sim", sim_params(scenario, seed, cfg))
        graph.start("sim", _command(sim, robot_arg))
        freeze = FreezeMonitor(tr.freeze_time_s, tr.stuck_radius, tr.oscillation_ratio)
        t0_ns, length, seen, prev = None, 0.0, 0, start
        last_pose_wall = time.monotonic()
        while True:
            time.sleep(0.05)
            dead = graph.dead()
            if dead:
                raise RuntimeError("; ".join(graph.report(c) for c in dead))
            with judge.lock:
                new, collisions, est = judge.poses[seen:], judge.collisions, judge.estimate
                seen = len(judge.poses)
            if not new:  # the sim's clock is the trial's clock: one that stalls is an error, not a result
                if time.monotonic() - last_pose_wall > start_timeout_s:
                    raise RuntimeError(f"no ground-truth odometry from the sim node for {start_timeout_s:.0f} s")
                continue
            last_pose_wall = time.monotonic()
            if t0_ns is None:  # the sim runs and the follower has odometry: the mission starts
                judge.send_waypoints(sc.waypoints, new[0][0])
                t0_ns = new[0][0]
            why = ""
            for stamp, x, y, yaw in new:
                xy = np.array([x, y])
                length += float(np.hypot(*(xy - prev)))
                prev, t_end_ns = xy, stamp - t0_ns
                why = why or freeze.update(stamp, x, y, yaw)
            # the goal is reached as the odometry places the robot (as in process; the truth judges the rest)
            d_goal = float(np.hypot(*(goal - (prev if est is None else np.asarray(est)))))
            if collisions > 0:
                outcome, detail = "collision", f"the sim counted a rigid contact near ({prev[0]:.2f}, {prev[1]:.2f})"
                break
            if d_goal < tr.goal_tolerance:
                outcome, detail = "reached", ""
                break
            if judge.follower_state.startswith("failed"):
                outcome, detail = "frozen", f"follower: {judge.follower_state}"
                break
            if why:
                outcome, detail = "frozen", why
                break
            if t_end_ns > limit_ns:
                break
        with judge.lock:
            traj = np.array([((s - t0_ns) / NS, x, y) for s, x, y, _ in judge.poses[::5]]) if judge.poses else np.zeros((0, 3))
    finally:
        graph.stop()
        judge.close()
        rclpy.try_shutdown(context=context)
    return TrialResult(scenario, seed, method, robot.name, outcome, detail, t_end_ns / NS, length, straight,
                       time.perf_counter() - t_wall, traj, {}, {}, "ros", final_distance=float(np.hypot(*(goal - prev))),
                       odom_error=math.nan if est is None else float(np.hypot(*(np.asarray(est) - prev))))


def comparison_markdown(pairs: list[tuple[TrialResult, TrialResult]]) -> str:
    """A table of (in-process, ROS) results of the same trials, and how often the outcomes agree."""
    lines = ["| scenario | seed | method | in-process outcome | ROS outcome | in-process TRG (s) | ROS TRG (s) | "
             "in-process NTL | ROS NTL | ROS wall (s) |", "|---|---:|---|---|---|---:|---:|---:|---:|---:|"]

    def trg(r: TrialResult) -> str:
        return f"{r.time_s:.1f}" if r.success else "-"

    def ntl(r: TrialResult) -> str:
        return f"{r.ntl:.2f}" if r.success and r.straight_line > 0 else "-"

    for a, b in pairs:
        lines.append(f"| {a.scenario} | {a.seed} | {a.method} | {a.outcome} | {b.outcome} | {trg(a)} | {trg(b)} | "
                     f"{ntl(a)} | {ntl(b)} | {b.wall_s:.0f} |")
    agree = sum(a.outcome == b.outcome for a, b in pairs)
    both = [(a, b) for a, b in pairs if a.outcome == b.outcome == "reached"]
    dt = [abs(a.time_s - b.time_s) for a, b in both]
    lines += ["", f"Outcomes agree in {agree} of {len(pairs)} trials"
              + (f"; where both reached the goal, TRG differs by {np.mean(dt):.1f} s on average (max {max(dt):.1f} s)." if dt else ".")]
    return "\n".join(lines) + "\n"


def records_json(pairs: list[tuple[TrialResult, TrialResult]]) -> list[dict]:
    out = []
    for a, b in pairs:
        for mode, r in (("in_process", a), ("ros", b)):
            out.append({"mode": mode, "scenario": r.scenario, "seed": r.seed, "method": r.method, "robot": r.robot,
                        "outcome": r.outcome, "detail": r.detail, "time_s": round(r.time_s, 2),
                        "path_length": round(r.path_length, 2), "wall_s": round(r.wall_s, 1)})
    return out

