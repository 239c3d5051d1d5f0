"""``splatblox-launch``: start the splatblox graph as separate processes (no ros2 launch needed).

    splatblox-launch [--robot ghost|jackal] [--bag PATH [--rate R] | --sim S3 [--seed N]] [--nodes a,b,...]
                     [--follower [--goal X Y]] [--config-dir DIR] [--param node:name=value ...] [--log-dir DIR]
                     [--no-respawn | --no-standby]

Every node gets its YAML from ``config/<node>.yaml``, ``robot:=<preset>``, and ``use_sim_time:=true``
when the clock comes from a bag or the simulator. Ctrl-C (SIGINT) or SIGTERM is forwarded to every
child, which then gets a grace period before it is killed.

Supervision, in the spirit of ros2 launch's ``respawn``: a node that dies on its own is reported
with its exit code and the last lines of its log and restarted after a back-off (``--respawn-delay``,
doubled after each death that came within ``STABLE_S`` of its start, up to ``MAX_DELAY_S``) while
the rest of the graph keeps running; more than ``--respawn-max`` restarts of one node within
``WINDOW_S`` (a crash loop), a dead bag replay or simulator, or ``--no-respawn`` shut the whole graph
down instead (exit code 1). A restarted node appends to its log (a ``--- restart N ---`` line).

Standby (default on; ``--no-standby`` turns it off): ``STANDBY_AFTER_S`` after a node is up, the
launcher starts its *standby*, ``python -m splatblox_ros.ros.main splatblox_ros.nodes.<node> ...``
(:mod:`splatblox_ros.ros.main`): a process that imports what the node imported (the list the node
wrote once built; torch, scipy, numba, cv2) without ``rclpy.init`` (no DDS participant), and
waits. A restart tells it to start instead of starting a new process, which skips the seconds of
imports; a new standby follows ``STANDBY_AFTER_S`` after the restarted node. A waiting standby's
``/proc/<pid>/comm`` is ``sbx-loading`` / ``sbx-standby`` (``tools/soak.py``'s ``child_pids`` does
not count it as the node). It costs memory: one process per node holding its imports (RSS:
docs/reliability.md). A standby runs the code as it was when it was started.
With ``--sim`` and the follower the launcher runs a judged mission to the scenario's goal (or
``--goal X Y``), with progress lines, the outcome as exit code and ``mission.png`` in the log folder
(``splatblox_ros/tools/mission.py``). The graph itself (node commands, start/stop, respawn) is the
library :mod:`splatblox_ros.ros.graph`; this module is only the command line.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from splatblox_ros.core.robot import config_dir
from splatblox_ros.ros.dds import dds_env
from splatblox_ros.ros.graph import DEFAULT_NODES, GRAPH, Child, Graph, RespawnPolicy, bag_node_params, node_command
from splatblox_ros.ros.main import MODULES_ENV
from splatblox_ros.tools.mission import Mission, sim_seed

#: [s] a node's standby is started this long after the node (once the node has listed its modules),
#: so that its imports do not compete with the node's own start-up
STANDBY_AFTER_S = 5.0


class StandbyGraph(Graph):
    """A :class:`Graph` that keeps a standby per respawnable node and restarts a dead node from it
    (the module docstring); without a standby (not ready yet, or it died) a restart starts a new
    process as :class:`Graph` does."""

    def __init__(self, log_dir: Path, respawn: RespawnPolicy | None = None, after_s: float = STANDBY_AFTER_S) -> None:
        super().__init__(log_dir, respawn=respawn)
        self.after_s = after_s
        self.standbys: dict[str, subprocess.Popen] = {}
        self.broken: set[str] = set()  # nodes whose standby died on its own: none again

    def modules_file(self, name: str) -> Path:
        return self.log_dir / f"{name}.modules"

    def start(self, name: str, cmd: list[str], env: dict | None = None, respawn: bool = False) -> Child:
        if respawn:
            self.modules_file(name).unlink(missing_ok=True)
            env = {**(os.environ if env is None else env), MODULES_ENV: str(self.modules_file(name))}
        return super().start(name, cmd, env, respawn)

    def tend(self, now: float | None = None) -> None:
        """Start the standbys that are due; report a standby that died on its own."""
        now = time.monotonic() if now is None else now
        for c in self.children:
            sb = self.standbys.get(c.name)
            if sb is not None and sb.poll() is not None:
                print(f"[splatblox-launch] the standby of '{c.name}' exited with code {sb.returncode} (log: {c.log_path}); "
                      "its restarts start a new process", file=sys.stderr, flush=True)
                del self.standbys[c.name]
                self.broken.add(c.name)
            if (c.respawn and self.policy is not None and c.name not in self.standbys and c.name not in self.broken
                    and c.proc is not None and c.proc.poll() is None and now - c.started_at >= self.after_s
                    and self.modules_file(c.name).is_file() and c.cmd[1:3] == ["-m", f"splatblox_ros.nodes.{c.name}"]):
                with open(c.log_path, "a") as f:
                    self.standbys[c.name] = subprocess.Popen(
                        [c.cmd[0], "-m", "splatblox_ros.ros.main", *c.cmd[2:]], stdin=subprocess.PIPE, stdout=f,
                        stderr=subprocess.STDOUT, env=dds_env(c.env), start_new_session=True)

    def _spawn(self, c: Child, mode: str) -> None:
        sb = self.standbys.pop(c.name, None) if mode == "a" else None
        if sb is not None and sb.poll() is None:
            with open(c.log_path, "a") as f:
                f.write(f"--- restart {len(c.restarts)} by splatblox-launch, from the standby (pid {sb.pid}) ---\n")
            try:
                sb.stdin.write(b"go\n")
                sb.stdin.flush()
            except OSError:  # it died meanwhile
                sb.kill()
                sb.wait()
            else:
                c.proc = sb
                c.started_at = time.monotonic()
                print(f"[splatblox-launch] '{c.name}': from its standby (pid {sb.pid})", flush=True)
                return
        super()._spawn(c, mode)

    def stop(self) -> None:
        for sb in self.standbys.values():
            sb.terminate()
        super().stop()
        for sb in self.standbys.values():
            try:
                sb.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                sb.kill()
                sb.wait()
        self.standbys.clear()


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="splatblox-launch", description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="ghost", help="robot preset (config/robots/<name>.yaml)")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--bag", help="replay this rosbag2 bag (MCAP or db3) with /clock")
    src.add_argument("--sim", metavar="SCENARIO", help="run the sim node on this scenario (S1..S4, L1, L2)")
    ap.add_argument("--seed", type=int, default=0, help="scenario seed of --sim")
    ap.add_argument("--goal", type=float, nargs=2, metavar=("X", "Y"), default=None,
                    help="with --sim: drive to this goal [m, odom] instead of the scenario's (implies --follower)")
    ap.add_argument("--rate", type=float, default=1.0, help="bag replay rate")
    ap.add_argument("--loop", action="store_true", help="loop the bag")
    ap.add_argument("--nodes", default=",".join(DEFAULT_NODES), help=f"comma list from {GRAPH}")
    ap.add_argument("--follower", action="store_true", help="also start mppi_follower")
    ap.add_argument("--config-dir", type=Path, default=None, help="folder of <node>.yaml files (default: the package's)")
    ap.add_argument("--param", action="append", default=[], metavar="NODE:NAME=VALUE", help="extra parameter for one node")
    ap.add_argument("--log-dir", type=Path, default=Path("log/splatblox"), help="one log file per child")
    ap.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: bag end / Ctrl-C)")
    ap.add_argument("--no-respawn", action="store_true", help="a node that dies stops the whole graph (default: restart it)")
    ap.add_argument("--no-standby", action="store_true",
                    help="restart a dead node as a new process (default: from its standby, a process per node that "
                         "has imported what the node imports and waits, so a restart skips those imports: "
                         "kill -> back 1.8-3.5 s against 2.9-6.9 s as medians per node, docs/reliability.md)")
    ap.add_argument("--respawn-delay", type=float, default=RespawnPolicy.delay_s, metavar="S",
                    help="first back-off before a dead node is restarted [s] (doubled while it keeps dying quickly)")
    ap.add_argument("--respawn-max", type=int, default=RespawnPolicy.max_restarts, metavar="N",
                    help=f"restarts of one node within {RespawnPolicy.WINDOW_S:.0f} s before the graph gives up")
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    nodes = [n.strip() for n in a.nodes.split(",") if n.strip()]
    if a.goal is not None and not a.sim:
        print("--goal needs --sim (the mission is judged from the simulator's ground truth); "
              "on a robot, publish a PoseStamped on /goal_pose", file=sys.stderr)
        return 2
    a.follower = a.follower or a.goal is not None
    if a.follower and "mppi_follower" not in nodes:
        nodes.append("mppi_follower")
    bad = [n for n in nodes if n not in GRAPH]
    if bad:
        print(f"unknown node(s) {bad}; choose from {GRAPH}", file=sys.stderr)
        return 2
    cfg_dir = a.config_dir or config_dir()
    per_node: dict[str, list[str]] = {}
    for p in a.param:
        if ":" not in p or "=" not in p:
            print(f"--param '{p}' must look like node:name=value", file=sys.stderr)
            return 2
        node, kv = p.split(":", 1)
        per_node.setdefault(node, []).append(kv.replace("=", ":=", 1))
    sim_time = bool(a.bag or a.sim)
    if a.bag:
        for node, params in bag_node_params(a.bag).items():
            per_node.setdefault(node, []).extend(params)
    try:
        policy = None if a.no_respawn else RespawnPolicy(a.respawn_delay, a.respawn_max)
    except ValueError as exc:
        print(f"--respawn-delay / --respawn-max: {exc}", file=sys.stderr)
        return 2
    graph = Graph(a.log_dir, respawn=policy) if a.no_standby or policy is None else StandbyGraph(a.log_dir, respawn=policy)
    sim_cmd = node_command("sim", a.robot, cfg_dir, False, [f"scenario:={a.sim}", f"seed:={a.seed}", *per_node.get("sim", [])])
    mission = None
    if a.sim and "mppi_follower" in nodes:  # a judged closed-loop mission
        mission = Mission(a.sim, sim_seed(per_node.get("sim", []), a.seed), a.robot, nodes, graph.log_dir, a.goal)
    elif a.sim:
        print("[splatblox-launch] no follower: the sim runs but nothing drives (add --follower for a mission)", flush=True)
    stop = {"now": False}

    def on_signal(signum, _frame):
        stop["now"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    for n in nodes:
        graph.start(n, node_command(n, a.robot, cfg_dir, sim_time, per_node.get(n, [])), respawn=True)
        print(f"[splatblox-launch] started {n} (log: {graph.log_dir / (n + '.log')})", flush=True)
    source = None
    if a.bag:
        # play once every node is up and subscribed (torch imports take seconds; topics nobody reads do not hold it up);
        # in a split graph the other machine's nodes read the bag too: then also up to 20 s for every topic's subscriber
        cmd = [sys.executable, "-m", "splatblox_ros.tools.replay", a.bag, "--rate", str(a.rate), "--clock",
               "--wait-nodes", ",".join(nodes), "--delay", "1"]
        if set(DEFAULT_NODES) - set(nodes):
            cmd += ["--wait-subscribers", "20"]
        if a.loop:
            cmd.append("--loop")
        source = graph.start("replay", cmd)
    elif a.sim and mission is None:
        source = graph.start("sim", sim_cmd)
    t_end = None if a.duration is None else time.monotonic() + a.duration
    rc = 0
    try:
        while not stop["now"]:
            time.sleep(0.05)  # a dead child is seen, and a due restart made, within 50 ms (issue #20: back within 5 s)
            if mission is not None and source is None and mission.sim_may_start():  # the sim's clock starts last
                source = graph.start("sim", sim_cmd)
                mission.sim_started()
            if isinstance(graph, StandbyGraph):
                graph.tend()
            dead = graph.dead()
            if source is not None and source in dead and source.proc.returncode == 0 and a.bag:
                print("[splatblox-launch] bag finished", flush=True)
                break
            failed = graph.supervise([c for c in dead if c is not source or c.proc.returncode != 0])
            if failed:
                for c in failed:
                    print(graph.report(c), file=sys.stderr, flush=True)
                rc = 1
                break
            if mission is not None and (rc := mission.poll()) is not None:
                break
            rc = 0
            if t_end is not None and time.monotonic() > t_end:
                break
    except RuntimeError as exc:  # the mission's nodes did not come up
        print(f"[splatblox-launch] {exc}", file=sys.stderr, flush=True)
        rc = 1
    finally:
        graph.stop()
        if mission is not None:
            if mission.outcome is None:
                why = "interrupted" if stop["now"] else "error" if rc else "timeout"
                rc = mission.finish(why, {"interrupted": "stopped by a signal", "error": "the graph failed",
                                          "timeout": f"--duration {a.duration} s (wall) ended the mission"}[why])
            mission.close()
    return rc


if __name__ == "__main__":
    sys.exit(main())
