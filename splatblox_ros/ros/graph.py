"""The splatblox graph as child processes: which nodes, their command lines, start/stop and respawn.

Library of ``splatblox-launch`` (:mod:`splatblox_ros.tools.launch`, the CLI), the demo
(:mod:`splatblox_ros.tools.demo`) and the ROS mode of the closed-loop benchmark
(:mod:`splatblox_ros.navbench.ros_mode`). A node runs as ``python -m splatblox_ros.nodes.<node>``
with its ``config/<node>.yaml`` (:func:`node_command`); :class:`Graph` starts children with the
large-data DDS profile (:mod:`.dds`), stops them together (SIGINT, then a kill after a grace period)
and, with a :class:`RespawnPolicy`, restarts a node that died on its own after a back-off, in the
spirit of ros2 launch's ``respawn``.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from splatblox_ros.ros.dds import dds_env

__all__ = ["DEFAULT_NODES", "GRAPH", "Child", "Graph", "RespawnPolicy", "bag_node_params", "node_command"]

#: The graph, in start order. The follower is optional (it needs a goal to do anything).
GRAPH = ["segmentation", "lidar_esdf", "gsplat_mapper", "esdf_fusion", "mppi_follower"]
DEFAULT_NODES = ["segmentation", "lidar_esdf", "gsplat_mapper", "esdf_fusion"]


@dataclass(frozen=True)
class RespawnPolicy:
    """How :class:`Graph` restarts a dead node (delays [s])."""

    delay_s: float = 0.5  # first back-off
    max_restarts: int = 5  # restarts of one node within WINDOW_S before the graph gives up
    WINDOW_S = 60.0
    STABLE_S = 10.0  # a node that ran this long before dying starts over at delay_s
    MAX_DELAY_S = 8.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.delay_s <= 60.0) or self.max_restarts < 0:
            raise ValueError(f"respawn delay must be in [0, 60] s and max restarts >= 0, got {self.delay_s}, {self.max_restarts}")


@dataclass
class Child:
    name: str
    cmd: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None
    env: dict | None = None
    respawn: bool = False  # restarted by Graph.supervise when it dies (nodes; not the bag or the simulator)
    started_at: float = 0.0  # time.monotonic() of the last start
    restarts: list = field(default_factory=list)  # time.monotonic() of each restart
    delay_s: float = 0.0  # the current back-off
    restart_at: float | None = None  # a restart is due at this time.monotonic()

    def last_lines(self, n: int = 15) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return "(no log)"
        return "\n".join(lines[-n:])


def node_command(node: str, robot: str, cfg_dir: Path, sim_time: bool, extra: list[str]) -> list[str]:
    """The command line that runs one node (``python -m splatblox_ros.nodes.<node>`` + ROS args)."""
    cmd = [sys.executable, "-m", f"splatblox_ros.nodes.{node}", "--ros-args"]
    params = cfg_dir / f"{node}.yaml"
    if params.is_file():
        cmd += ["--params-file", str(params)]
    cmd += ["-p", f"robot:={robot}"]
    if sim_time:
        cmd += ["-p", "use_sim_time:=true"]
    for e in extra:
        cmd += ["-p", e]
    return cmd


def bag_node_params(bag: str | Path) -> dict[str, list[str]]:
    """Node parameters that a bag's contents call for (e.g. a compressed camera stream)."""
    from splatblox_ros.bag.reader import bag_info  # noqa: PLC0415 - rosbags takes ~0.1 s to import; only a bag needs it

    topics = set(bag_info(bag).topics)
    out: dict[str, list[str]] = {}
    if "/camera/image_raw/compressed" in topics and "/camera/image_raw" not in topics:
        out["segmentation"] = ["image_transport:=compressed"]
    return out


class Graph:
    """A set of child processes started together and stopped together."""

    def __init__(self, log_dir: Path, grace_s: float = 8.0, respawn: RespawnPolicy | None = None) -> None:
        self.children: list[Child] = []
        self.log_dir = log_dir
        self.grace_s = grace_s
        self.policy = respawn  # None: a dead child stops the graph
        log_dir.mkdir(parents=True, exist_ok=True)

    def start(self, name: str, cmd: list[str], env: dict | None = None, respawn: bool = False) -> Child:
        """Start ``cmd`` (environment ``env`` or this one, plus the large-data DDS profile: ros/dds.py);
        ``respawn``: :meth:`supervise` restarts it when it dies (if the graph has a policy)."""
        c = Child(name, cmd, self.log_dir / f"{name}.log", env=env, respawn=respawn)
        self._spawn(c, "w")
        self.children.append(c)
        return c

    def _spawn(self, c: Child, mode: str) -> None:
        f = open(c.log_path, mode)  # noqa: SIM115 - the child owns it for its lifetime
        if mode == "a":
            f.write(f"--- restart {len(c.restarts)} by splatblox-launch ---\n")
            f.flush()
        c.proc = subprocess.Popen(c.cmd, stdout=f, stderr=subprocess.STDOUT, env=dds_env(c.env), start_new_session=True)
        f.close()
        c.started_at = time.monotonic()

    def dead(self) -> list[Child]:
        """Children that exited and are not waiting for a restart."""
        return [c for c in self.children if c.proc is not None and c.proc.poll() is not None and c.restart_at is None]

    def supervise(self, dead: list[Child], now: float | None = None) -> list[Child]:
        """Schedule a restart for each dead child that may be respawned (reported with its exit code
        and log tail), start the restarts that are due, and return the children that must stop the
        graph (not respawnable, or over the restart limit)."""
        now = time.monotonic() if now is None else now
        give_up = []
        for c in dead:
            if self.policy is None or not c.respawn:
                give_up.append(c)
                continue
            recent = [t for t in c.restarts if now - t < self.policy.WINDOW_S]
            if len(recent) >= self.policy.max_restarts:
                print(f"[splatblox-launch] '{c.name}' died {len(recent) + 1} times within {self.policy.WINDOW_S:.0f} s "
                      f"(--respawn-max {self.policy.max_restarts}): giving up", file=sys.stderr, flush=True)
                give_up.append(c)
                continue
            quick = now - c.started_at < self.policy.STABLE_S
            c.delay_s = min(self.policy.MAX_DELAY_S, 2 * c.delay_s) if quick and c.delay_s > 0 else self.policy.delay_s
            c.restart_at = now + c.delay_s
            print(f"{self.report(c)}\n[splatblox-launch] restarting '{c.name}' in {c.delay_s:.1f} s "
                  f"(restart {len(recent) + 1} of at most {self.policy.max_restarts} in {self.policy.WINDOW_S:.0f} s)",
                  file=sys.stderr, flush=True)
        for c in self.children:
            if c.restart_at is not None and now >= c.restart_at:
                c.restart_at = None
                c.restarts.append(now)
                self._spawn(c, "a")
                print(f"[splatblox-launch] restarted '{c.name}' (pid {c.proc.pid})", flush=True)
        return give_up

    def stop(self) -> None:
        for c in self.children:
            c.restart_at = None
            if c.proc and c.proc.poll() is None:
                c.proc.send_signal(signal.SIGINT)
        end = time.monotonic() + self.grace_s
        for c in self.children:
            if c.proc is None:
                continue
            try:
                c.proc.wait(timeout=max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.proc.kill()
                c.proc.wait()

    def report(self, c: Child) -> str:
        return f"[splatblox-launch] '{c.name}' exited with code {c.proc.returncode}; last log lines ({c.log_path}):\n{c.last_lines()}"
