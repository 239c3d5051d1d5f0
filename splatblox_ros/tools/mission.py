"""The closed-loop mission of ``splatblox-launch --sim SCENARIO --follower [--goal X Y]``.

With the simulator and the follower in the graph, the launcher runs a mission: it waits until every
node is up, starts the sim node (whose clock starts with it), sends the scenario's waypoints (the
goal; on L1/L2 every 25 m) or ``--goal X Y`` to the follower on ``/waypoints``, prints a progress
line every few seconds (simulated time, true position, distance to the goal, speed, the follower's
state) and ends with the outcome, judged from what the sim publishes (its ground-truth odometry,
clock and collision count) by the benchmark's rules (``navbench.judge.TrialJudge``:
``TrialConfig``'s goal tolerance and time limit, ``metrics.FreezeMonitor``'s freeze rule, in the
order ``splatblox-navbench --ros`` applies them). It writes ``mission.png`` (the true trajectory over the
ground-truth map) and ``mission.json`` (the trial record) into the launcher's log folder.

Exit codes (:data:`EXIT_CODES`): 0 reached, 3 collision, 4 frozen, 5 timeout; 1 a node died or the
sim's clock stalled, 130 interrupted (Ctrl-C), 2 bad arguments (the launcher's).
"""

from __future__ import annotations

import dataclasses
import json
import re
import time
from pathlib import Path

import numpy as np

from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.units import NS
from splatblox_ros.navbench.config import TrialConfig
from splatblox_ros.navbench.judge import TrialJudge
from splatblox_ros.navbench.metrics import TrialResult
from splatblox_ros.navbench.report import trajectory_figure
from splatblox_ros.sim.scenarios import make_scenario

EXIT_CODES = {"reached": 0, "error": 1, "collision": 3, "frozen": 4, "timeout": 5, "interrupted": 130}
PREFIX = "[splatblox-launch]"


def sim_seed(sim_params: list[str], default: int = 0) -> int:
    """The ``seed:=N`` among the sim node's ``name:=value`` parameters (the last one wins)."""
    seed = default
    for p in sim_params:
        m = re.fullmatch(r"seed:=(\d+)", p.strip())
        if m:
            seed = int(m.group(1))
    return seed


class Mission:
    """A judged mission inside the launcher's loop: ``sim_may_start`` gates starting the sim node,
    ``poll`` (each loop turn) returns an exit code once the mission ended, ``finish`` ends it early
    (interrupt, ``--duration``, a dead node). Prints what it does; writes the figure and record."""

    def __init__(self, scenario: str, seed: int, robot: str, nodes: list[str], log_dir: Path,
                 goal: tuple[float, float] | None = None, trial: TrialConfig | None = None,
                 progress_s: float = 3.0, start_timeout_s: float = 90.0) -> None:
        import rclpy  # noqa: PLC0415 - rclpy only when a mission runs

        from splatblox_ros.navbench.ros_mode import _Monitor  # noqa: PLC0415 - the --ros judge's DDS side

        self.robot = load_robot(robot)
        sc = make_scenario(scenario, seed, self.robot)  # the sim node builds the same scene from (name, seed, robot)
        if goal is not None:
            sc = dataclasses.replace(sc, goal=(float(goal[0]), float(goal[1]), 0.0),
                                     waypoints=np.array([goal[:2]], np.float64), _routes={})
        self.scenario = sc
        self.nodes = list(nodes)
        self.log_dir = Path(log_dir)
        self.trial = trial or TrialConfig()
        self.judge = TrialJudge(sc.start[:2], sc.goal[:2], self.trial)
        self.progress_s = progress_s
        self.start_timeout_s = start_timeout_s
        from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415 - rclpy only when a mission runs

        self._context = rclpy.Context()
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)  # the launcher handles Ctrl-C
        self._dds = _Monitor(self._context)
        self._t_created = time.monotonic()
        self._t_nodes_up: float | None = None
        self._t_sim_started: float | None = None
        self._t_last_pose = time.monotonic()
        self._t_sent: float | None = None
        self._t_progress = 0.0
        self._seen = 0
        self._resent = False
        self.outcome: tuple[str, str] | None = None
        self.wall_t0 = time.perf_counter()
        wp = "; ".join(f"({x:.1f}, {y:.1f})" for x, y in sc.waypoints)
        print(f"{PREFIX} mission {sc.name} seed {sc.seed} ({self.robot.name}): start ({sc.start[0]:.1f}, "
              f"{sc.start[1]:.1f}), goal ({sc.goal[0]:.1f}, {sc.goal[1]:.1f}) {self.judge.straight:.1f} m away; "
              f"waypoints {wp}; time limit {self.judge.limit_ns / NS:.0f} s of sim time", flush=True)

    # ------------------------------------------------------------------ the launcher's loop
    def sim_may_start(self) -> bool:
        """True once every node is up (plus 2 s for its subscriptions to match): the sim's clock
        starts with the sim node, so it starts last. Raises RuntimeError past ``start_timeout_s``."""
        now = time.monotonic()
        if self._t_nodes_up is None:
            missing = sorted(set(self.nodes) - set(self._dds.node.get_node_names()))
            if missing:
                if now - self._t_created > self.start_timeout_s:
                    raise RuntimeError(f"nodes {missing} not up within {self.start_timeout_s:.0f} s")
                return False
            self._t_nodes_up = now
            print(f"{PREFIX} all {len(self.nodes)} nodes up after {now - self._t_created:.1f} s; starting the sim",
                  flush=True)
        return now - self._t_nodes_up >= 2.0

    def sim_started(self) -> None:
        self._t_sim_started = self._t_last_pose = time.monotonic()

    def poll(self) -> int | None:
        """Judge what arrived since the last call; an exit code once the mission has ended."""
        if self._t_sim_started is None:
            return None
        d = self._dds
        with d.lock:
            new, collisions, follower = d.poses[self._seen:], d.collisions, d.follower_state
            self._seen = len(d.poses)
        now = time.monotonic()
        if not new:
            if now - self._t_last_pose > self.start_timeout_s:
                return self.finish("error", f"no ground-truth odometry from the sim node for {self.start_timeout_s:.0f} s")
            return None
        self._t_last_pose = now
        if self._t_sent is None:  # the sim runs and the follower has odometry: the mission starts
            self._send(new[0][0])
        elif not self._resent and follower.startswith("idle") and now - self._t_sent > 5.0:
            self._resent = True  # the follower is still idle: the first copy did not reach it
            self._send(new[-1][0])
        result = self.judge.update(new, collisions, follower)
        if result is not None:
            return self.finish(*result)
        if now - self._t_progress >= self.progress_s:
            self._t_progress = now
            j = self.judge
            print(f"{PREFIX} t {j.t_ns / NS:5.1f} s  at ({j.prev[0]:6.2f}, {j.prev[1]:6.2f})  goal {j.d_goal:5.1f} m  "
                  f"{j.speed():4.2f} m/s  follower {follower or '(no diagnostics yet)'}", flush=True)
        return None

    def _send(self, stamp_ns: int) -> None:
        self._dds.send_waypoints(self.scenario.waypoints, stamp_ns)
        self._t_sent = time.monotonic()
        print(f"{PREFIX} sent {len(self.scenario.waypoints)} waypoint(s) to the follower on /waypoints", flush=True)

    def finish(self, outcome: str, detail: str = "") -> int:
        """End the mission (once): print the outcome, write mission.png and mission.json; the exit code."""
        if self.outcome is None:
            self.outcome = (outcome, detail)
            j, sc = self.judge, self.scenario
            result = self.result()
            png, rec = self.log_dir / "mission.png", self.log_dir / "mission.json"
            try:
                trajectory_figure(png, sc, [result], title=f"splatblox-launch --sim {sc.name} (seed {sc.seed}, "
                                  f"{self.robot.name}): {outcome}" + (f" - {detail}" if detail else ""))
            except Exception as exc:  # noqa: BLE001 - the outcome matters more than the figure
                print(f"{PREFIX} could not write {png}: {type(exc).__name__}: {exc}", flush=True)
            rec.write_text(json.dumps({**result.record(), "goal": list(map(float, sc.goal[:2])),
                                       "waypoints": sc.waypoints.tolist(), "exit_code": EXIT_CODES[outcome]},
                                      indent=1, default=float) + "\n")
            how = f"after {j.t_ns / NS:.1f} s of sim time, {j.length:.1f} m driven, {j.d_goal:.2f} m from the goal"
            print(f"{PREFIX} mission {outcome.upper()} {how}" + (f": {detail}" if detail else "")
                  + f" (exit code {EXIT_CODES[outcome]}; trajectory: {png}, record: {rec})", flush=True)
        return EXIT_CODES[self.outcome[0]]

    def result(self) -> TrialResult:
        j, sc = self.judge, self.scenario
        outcome, detail = self.outcome or ("timeout", "")
        return TrialResult(sc.name, sc.seed, "node graph", self.robot.name, outcome, detail, j.t_ns / NS, j.length,
                           j.straight, time.perf_counter() - self.wall_t0,
                           np.asarray([(0.0, *j.start), *j.trajectory], np.float64), {}, {}, "launch")

    def close(self) -> None:
        import rclpy  # noqa: PLC0415 - rclpy only when a mission runs

        self._dds.close()
        rclpy.try_shutdown(context=self._context)
