"""``splatblox-launch --sim SCENARIO --follower``: a judged closed-loop mission from one command.

The judge is fed synthetic true trajectories (not built by the code under test); the DDS test runs
the README's command on S1 as a user would (every node a process, the sim node, the launcher's own
judge) and checks the goal is reached, the exit code, the progress lines and the figure.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from splatblox_ros.navbench.config import TrialConfig
from splatblox_ros.tools.launch import main as launch_main
from splatblox_ros.tools.mission import EXIT_CODES, MissionJudge, sim_seed

NS = 1_000_000_000


def _poses(xy: np.ndarray, t0_s: float = 100.0, dt: float = 0.1) -> list[tuple[int, float, float, float]]:
    return [(int(round((t0_s + i * dt) * NS)), float(x), float(y), 0.0) for i, (x, y) in enumerate(xy)]


def _feed(judge: MissionJudge, poses, collisions_at: int | None = None, failed_at: int | None = None):
    """Feed the poses in batches of 5 (as they arrive over DDS); the first outcome and its index."""
    for i in range(0, len(poses), 5):
        col = int(collisions_at is not None and i >= collisions_at)
        state = "failed: no path" if failed_at is not None and i >= failed_at else "following: following"
        out = judge.update(poses[i:i + 5], col, state)
        if out is not None:
            return out, i
    return None, len(poses)


def test_judge_reaches_the_goal_within_its_tolerance_and_measures_the_path():
    tr = TrialConfig()
    judge = MissionJudge((0.0, 0.0), (10.0, 0.0), tr)
    line = np.stack([np.linspace(0, 10, 201), np.zeros(201)], axis=1)  # 0.05 m a pose, 0.5 m/s
    (outcome, detail), i = _feed(judge, _poses(line))
    assert outcome == "reached" and detail == ""
    assert judge.d_goal < tr.goal_tolerance and judge.d_goal > tr.goal_tolerance - 0.3  # ends at the tolerance
    assert judge.length == pytest.approx(judge.prev[0], abs=1e-9)
    assert judge.speed() == pytest.approx(0.5, rel=0.05)
    assert judge.limit_ns == int(tr.time_limit(10.0) * NS)


def test_judge_collision_follower_failure_freeze_and_timeout():
    tr = TrialConfig()
    line = np.stack([np.linspace(0, 5, 101), np.zeros(101)], axis=1)
    (outcome, detail), _ = _feed(MissionJudge((0, 0), (10, 0), tr), _poses(line), collisions_at=50)
    assert outcome == "collision" and "rigid contact" in detail
    (outcome, detail), _ = _feed(MissionJudge((0, 0), (10, 0), tr), _poses(line), failed_at=20)
    assert outcome == "frozen" and detail == "follower: failed: no path"
    # standing still 2 m from the start: frozen once the freeze window has passed, not before
    stuck = np.vstack([line[:41], np.repeat(line[40:41], 200, axis=0)])
    (outcome, detail), i = _feed(MissionJudge((0, 0), (10, 0), tr), _poses(stuck))
    assert outcome == "frozen" and "stuck" in detail
    assert (i - 40) * 0.1 == pytest.approx(tr.freeze_time_s, abs=1.0)
    # a slow, steady drive never freezes but runs out of time
    slow = TrialConfig(time_limit_s=5.0, time_per_metre=0.0)
    crawl = np.stack([np.arange(80) * 0.1, np.zeros(80)], axis=1)  # 1 m/s for 8 s
    (outcome, detail), i = _feed(MissionJudge((0, 0), (50, 0), slow), _poses(crawl))
    assert outcome == "timeout" and "5 s" in detail and 50 <= i <= 56


def test_seed_option_and_bad_arguments():
    assert sim_seed([]) == 0 and sim_seed(["seed:=3"], 1) == 3 and sim_seed(["seed:=3", "seed:=4"]) == 4
    assert sim_seed(["scenario:=S1"], 7) == 7
    assert launch_main(["--goal", "1", "2"]) == 2  # a goal needs the simulator's ground truth
    assert EXIT_CODES["reached"] == 0 and len(set(EXIT_CODES.values())) == len(EXIT_CODES)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.serial
def test_the_readme_closed_loop_command_reaches_the_s1_goal(tmp_path):
    log = tmp_path / "log"
    p = subprocess.run([sys.executable, "-m", "splatblox_ros.tools.launch", "--sim", "S1", "--follower",
                        "--log-dir", str(log)], capture_output=True, text=True, timeout=560)
    logs = "\n".join(f"--- {f.name}\n" + f.read_text()[-600:] for f in sorted(log.glob("*.log")))
    assert p.returncode == 0, f"{p.stdout[-3000:]}\n{p.stderr[-2000:]}\n{logs}"
    rec = json.loads((log / "mission.json").read_text())
    assert rec["outcome"] == "reached" and rec["exit_code"] == 0 and rec["scenario"] == "S1"
    goal = np.array(rec["goal"])
    progress = [ln for ln in p.stdout.splitlines() if " goal " in ln and " m/s " in ln]
    assert len(progress) >= 3, p.stdout
    assert "follower following" in p.stdout and "mission REACHED" in p.stdout
    # the goal reached is the scenario's, 12 m from the start; the robot drove at least that far
    assert 10.0 < rec["straight_line"] < 15.0 and rec["path_length"] >= rec["straight_line"] - 0.5
    assert np.hypot(*(goal - [0.0, 0.0])) > 10.0
    png = (log / "mission.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
