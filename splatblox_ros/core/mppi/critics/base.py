"""Critic interface, the data every critic scores, and the registry.

A critic is one small class with one ``score(data) -> costs [B] | None`` method and its config
dataclass (a :class:`CriticConfig`), both in one module of this package and registered together
under the critic's YAML name with :func:`register_critic`. Every module of the package is imported
(so registered) by ``critics/__init__.py``; ``MppiConfig`` gets one section per registered critic
(``<name>.<field>`` parameters), and the active list is configuration (``critics: [...]``). Adding a
critic = one module here, and its name in the ``critics`` list to enable it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.mppi.costmap_view import CostmapView
from splatblox_ros.core.mppi.models import MotionModel
from splatblox_ros.core.mppi.path import PathView


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (a + np.float32(np.pi)) % np.float32(2 * np.pi) - np.float32(np.pi)


@dataclass
class CriticData:
    """Rollouts and context for one optimizer iteration (all in the costmap frame, ``odom``).

    Attributes:
        x, y, yaw: [T, B] float32 poses after each step [m, m, rad].
        v: [3, T, B] float32 body velocities (vx, vy, wz) that produced them [m/s, m/s, rad/s].
        model_dt: [s] step.
        robot: (x, y, yaw) of the robot now.
        goal: (x, y, yaw) of the current target; yaw NaN = any heading.
        goal_is_final: the target is the mission's last goal (goal critics apply to it only).
        dist_to_goal: [m] robot to the final goal (inf while heading to an intermediate waypoint).
        costmap: lookups of the current costmap.
        path: the guide path, or None.
        model: motion model (limits).
        goal_tolerance: [m] final goal position tolerance.
    """

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    model_dt: float
    robot: tuple[float, float, float]
    goal: tuple[float, float, float]
    goal_is_final: bool
    dist_to_goal: float
    costmap: CostmapView
    path: PathView | None
    model: MotionModel
    goal_tolerance: float = 0.25
    _cache: dict = field(default_factory=dict)

    @property
    def batch(self) -> int:
        return self.x.shape[1]

    def furthest_reached(self) -> int:
        """Index of the furthest path point that any rollout's end is nearest to (Nav2's
        ``findPathFurthestReachedPoint``); cached per iteration."""
        if "furthest" not in self._cache:
            idx = self.path.nearest_index(self.x[-1], self.y[-1])
            self._cache["furthest"] = int(idx.max())
        return self._cache["furthest"]

    def robot_path_index(self) -> int:
        """Index of the path point nearest to the robot; cached."""
        if "robot_idx" not in self._cache:
            self._cache["robot_idx"] = int(self.path.nearest_index(np.float32(self.robot[0]), np.float32(self.robot[1])))
        return self._cache["robot_idx"]


@dataclass(frozen=True)
class CriticConfig:
    """What every critic's section has: Nav2's weighting of its term, ``(cost_weight * raw) ** cost_power``.

    A critic's own config subclasses this (frozen dataclass), sets its defaults and, in
    ``__post_init__``, calls ``super().__post_init__()`` before checking its own fields.
    """

    cost_weight: float = 1.0  # [-]
    cost_power: int = 1  # [-]

    def __post_init__(self) -> None:
        check_range("cost_weight", self.cost_weight, 0.0)
        check_range("cost_power", self.cost_power, 1, 10)


class Critic:
    """Base class: ``cfg`` is the critic's own section; ``score`` returns [B] float32 costs or None
    (not applicable this iteration). ``name`` and ``config_class`` are set by :func:`register_critic`."""

    name = "critic"
    config_class: type[CriticConfig] = CriticConfig

    def __init__(self, cfg, robot_cfg=None) -> None:
        self.cfg = cfg
        self.robot_cfg = robot_cfg

    def weighted(self, raw: np.ndarray) -> np.ndarray:
        """``(cost_weight * raw) ** cost_power`` as Nav2 combines a critic's term."""
        out = raw.astype(np.float32, copy=False) * np.float32(self.cfg.cost_weight)
        if self.cfg.cost_power != 1:
            out = out ** int(self.cfg.cost_power)
        return out

    def score(self, data: CriticData) -> np.ndarray | None:  # pragma: no cover - interface
        raise NotImplementedError


#: name -> critic class (its ``config_class`` is the config of the ``<name>`` section), in registration order
CRITICS: dict[str, type[Critic]] = {}


def register_critic(name: str, config: type[CriticConfig] = CriticConfig):
    """Class decorator: register a critic under its YAML name with its config dataclass (a
    :class:`CriticConfig` subclass, or the plain weights)."""
    if not (isinstance(config, type) and issubclass(config, CriticConfig)):
        raise TypeError(f"critic '{name}': config must be a CriticConfig subclass, got {config!r}")

    def deco(cls):
        if name in CRITICS:
            raise ValueError(f"critic '{name}' registered twice")
        cls.name = name
        cls.config_class = config
        CRITICS[name] = cls
        return cls

    return deco
