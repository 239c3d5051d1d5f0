"""``navbench.judge.TrialJudge`` on synthetic true trajectories (made here, not by the code under test):
reached at the tolerance, collision, the follower giving up, stuck, timeout; the path and speed it measures."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.navbench.config import TrialConfig
from splatblox_ros.navbench.judge import TrialJudge

NS = 1_000_000_000


def _poses(xy: np.ndarray, t0_s: float = 100.0, dt: float = 0.1) -> list[tuple[int, float, float, float]]:
    return [(int(round((t0_s + i * dt) * NS)), float(x), float(y), 0.0) for i, (x, y) in enumerate(xy)]


def _feed(judge: TrialJudge, poses, collisions_at: int | None = None, failed_at: int | None = None):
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
    judge = TrialJudge((0.0, 0.0), (10.0, 0.0), tr)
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
    (outcome, detail), _ = _feed(TrialJudge((0, 0), (10, 0), tr), _poses(line), collisions_at=50)
    assert outcome == "collision" and "rigid contact" in detail
    (outcome, detail), _ = _feed(TrialJudge((0, 0), (10, 0), tr), _poses(line), failed_at=20)
    assert outcome == "frozen" and detail == "follower: failed: no path"
    # standing still 2 m from the start: frozen once the freeze window has passed, not before
    stuck = np.vstack([line[:41], np.repeat(line[40:41], 200, axis=0)])
    (outcome, detail), i = _feed(TrialJudge((0, 0), (10, 0), tr), _poses(stuck))
    assert outcome == "frozen" and "stuck" in detail
    assert (i - 40) * 0.1 == pytest.approx(tr.freeze_time_s, abs=1.0)
    # a slow, steady drive never freezes but runs out of time
    slow = TrialConfig(time_limit_s=5.0, time_per_metre=0.0)
    crawl = np.stack([np.arange(80) * 0.1, np.zeros(80)], axis=1)  # 1 m/s for 8 s
    (outcome, detail), i = _feed(TrialJudge((0, 0), (50, 0), slow), _poses(crawl))
    assert outcome == "timeout" and "5 s" in detail and 50 <= i <= 56


def test_judge_with_an_odometry_estimate_reaches_where_the_odometry_places_the_robot():
    tr = TrialConfig()
    line = np.stack([np.linspace(0, 10, 201), np.zeros(201)], axis=1)
    poses = _poses(line)
    judge = TrialJudge((0.0, 0.0), (10.0, 0.0), tr)
    # the odometry is 0.8 m behind the truth: the truth passes the tolerance, the estimate does not
    for i in range(0, len(poses), 5):
        out = judge.update(poses[i:i + 5], 0, "following", estimate_xy=(poses[i:i + 5][-1][1] - 0.8, 0.0))
        if out is not None:
            break
    assert out is None  # never within 0.5 m as the odometry places it (at most 9.2 m)
    est = TrialJudge((0.0, 0.0), (10.0, 0.0), tr)
    assert est.update(poses[:5], 0, "following", estimate_xy=(9.8, 0.1)) == ("reached", "")
