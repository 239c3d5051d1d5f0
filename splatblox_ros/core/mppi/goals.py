"""Goals and waypoints: the mission the follower works through, in order."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Goal:
    """A target pose in the costmap frame (``odom``): x, y [m], yaw [rad] or NaN for any heading."""

    x: float
    y: float
    yaw: float = math.nan

    @property
    def has_yaw(self) -> bool:
        return not math.isnan(self.yaw)

    def as_tuple(self) -> tuple[float, float, float]:
        return (float(self.x), float(self.y), float(self.yaw))


class GoalRejected(ValueError):
    """A goal the follower refuses (in a lethal or inscribed cell); the message says why."""


class Mission:
    """Waypoints visited in order; the last one is the final goal (its heading, if any, is
    enforced). Intermediate waypoints count as visited within ``waypoint_tolerance``."""

    def __init__(self, goals: list[Goal]) -> None:
        if not goals:
            raise ValueError("a mission needs at least one goal")
        self.goals = list(goals)
        self.index = 0
        self.visited: list[int] = []

    @property
    def current(self) -> Goal:
        return self.goals[self.index]

    @property
    def final(self) -> Goal:
        return self.goals[-1]

    @property
    def is_final(self) -> bool:
        return self.index == len(self.goals) - 1

    def advance(self) -> None:
        """Mark the current waypoint visited and move to the next."""
        self.visited.append(self.index)
        if not self.is_final:
            self.index += 1
