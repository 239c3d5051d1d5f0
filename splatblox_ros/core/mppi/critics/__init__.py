"""The critic registry: importing this package registers every critic module in it."""

from splatblox_ros.core.mppi.critics import (  # noqa: F401 - registration on import
    constraint,
    cost,
    goal,
    goal_angle,
    path_align,
    path_angle,
    path_follow,
    prefer_forward,
    twirling,
)
from splatblox_ros.core.mppi.critics.base import CRITICS, Critic, CriticData, register, wrap_angle


def make_critics(cfg, robot_cfg=None) -> list[Critic]:
    """The active critics of an ``MppiConfig``, in its ``critics`` order."""
    return [CRITICS[name](cfg.critic_config(name), robot_cfg) for name in cfg.critics]


__all__ = ["CRITICS", "Critic", "CriticData", "make_critics", "register", "wrap_angle"]
