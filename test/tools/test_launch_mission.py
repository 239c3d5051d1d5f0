"""``splatblox-launch --sim SCENARIO --follower``: a judged closed-loop mission from one command.

The judge (``navbench.judge.TrialJudge``) is tested on synthetic trajectories in test/navbench/test_judge.py;
the DDS test here runs the README's command on S1 as a user would (every node a process, the sim node,
the launcher's own judge) and checks the goal is reached, the exit code, the progress lines and the figure.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from splatblox_ros.tools.launch import main as launch_main
from splatblox_ros.tools.mission import EXIT_CODES, Mission, sim_seed


def test_seed_option_and_bad_arguments():
    assert sim_seed([]) == 0 and sim_seed(["seed:=3"], 1) == 3 and sim_seed(["seed:=3", "seed:=4"]) == 4
    assert sim_seed(["scenario:=S1"], 7) == 7
    assert launch_main(["--goal", "1", "2"]) == 2  # a goal needs the simulator's ground truth
    assert EXIT_CODES["reached"] == 0 and len(set(EXIT_CODES.values())) == len(EXIT_CODES)


@pytest.mark.ros
def test_a_goal_of_your_own_and_an_interrupted_mission_still_leave_the_figure_and_record(tmp_path, capsys):
    m = Mission("S1", 2, "ghost", ["mppi_follower"], tmp_path, goal=(3.0, 1.5))
    try:
        assert m.scenario.goal == (3.0, 1.5, 0.0) and m.scenario.waypoints.tolist() == [[3.0, 1.5]]
        start = np.asarray(m.scenario.start[:2])
        assert m.judge.straight == pytest.approx(float(np.hypot(*(np.array([3.0, 1.5]) - start))))
        assert not m.sim_may_start()  # no follower node in this test's graph
        assert m.poll() is None  # the sim has not started: nothing to judge yet
        assert m.finish("interrupted", "stopped by a signal") == EXIT_CODES["interrupted"] == 130
        assert m.finish("reached") == 130  # ends once
    finally:
        m.close()
    rec = json.loads((tmp_path / "mission.json").read_text())
    assert rec["outcome"] == "interrupted" and rec["goal"] == [3.0, 1.5] and rec["seed"] == 2
    assert (tmp_path / "mission.png").read_bytes()[:4] == b"\x89PNG"
    out = capsys.readouterr().out
    assert "goal (3.0, 1.5)" in out and "mission INTERRUPTED" in out and "exit code 130" in out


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
