"""The critic registry: importing this package imports (so registers) every critic module in it.

A critic module defines its config (a :class:`CriticConfig` subclass) and its :class:`Critic`,
registered together with ``@register_critic("<name>", <Config>)``; nothing else names it, so adding
a critic is one new module here (and its name in the ``critics`` parameter to enable it).
"""

import importlib
import pkgutil

from splatblox_ros.core.mppi.critics.base import (
    CRITICS,
    Critic,
    CriticConfig,
    CriticData,
    register_critic,
    wrap_angle,
)

for _module in pkgutil.iter_modules(__path__):  # sorted by file name: the registration order
    if _module.name != "base":
        importlib.import_module(f"{__name__}.{_module.name}")


def make_critics(cfg, robot_cfg=None) -> list[Critic]:
    """The active critics of an ``MppiConfig``, in its ``critics`` order."""
    return [CRITICS[name](cfg.critic_config(name), robot_cfg) for name in cfg.critics]


__all__ = ["CRITICS", "Critic", "CriticConfig", "CriticData", "make_critics", "register_critic", "wrap_angle"]
