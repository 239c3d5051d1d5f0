"""The critic registry: one ``@register_critic`` gives a critic its config section and a place in the
optimizer's loop, with no other edit (no import list, no critic list, no MppiConfig field)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.mppi import Goal, MppiConfig, MppiController, RobotState, replace_nested
from splatblox_ros.core.mppi.critics import CRITICS, Critic, CriticConfig, CriticData, register_critic
from splatblox_ros.core.robot import load_robot
from test.core.mppi import scenes


@pytest.fixture
def throwaway():
    """A critic registered here, in the test, and removed again afterwards."""

    @dataclass(frozen=True)
    class ThrowawayCriticConfig(CriticConfig):
        cost_weight: float = 100.0
        max_speed: float = 0.1  # [m/s]

        def __post_init__(self) -> None:
            super().__post_init__()
            check_range("max_speed", self.max_speed, 0.0)

    @register_critic("throwaway", ThrowawayCriticConfig)
    class ThrowawayCritic(Critic):
        calls: list = []

        def score(self, data: CriticData) -> np.ndarray:
            self.calls.append(data.batch)
            over = np.maximum(data.v[0] - np.float32(self.cfg.max_speed), 0).sum(axis=0)  # [B]
            return self.weighted(over * np.float32(data.model_dt))

    yield ThrowawayCritic
    del CRITICS["throwaway"]


def test_a_critic_registered_in_a_test_gets_its_config_and_is_called(throwaway):
    robot = load_robot("jackal")
    cfg = replace_nested(MppiConfig(robot="jackal"), batch_size=64, critics=MppiConfig().critics + ("throwaway",))
    assert cfg.critic_config("throwaway") == throwaway.config_class()
    ctrl = MppiController(cfg, robot)
    (critic,) = [c for c in ctrl.critics if c.name == "throwaway"]
    assert isinstance(critic, throwaway) and critic.cfg == throwaway.config_class(cost_weight=100.0, max_speed=0.1)
    assert [c.name for c in ctrl.critics] == list(cfg.critics)
    ctrl.set_costmap(scenes.empty(), 0)
    ctrl.set_goal(Goal(5.0, 0.0))
    for k in range(3):
        ctrl.compute(RobotState(0.0, 0.0, 0.0, stamp_ns=k * 50_000_000), k * 50_000_000)
    assert throwaway.calls == [64, 64, 64]  # once per iteration, on the whole batch
    assert "throwaway" in ctrl.last_result.critic_ms


def test_the_registered_critic_changes_the_command(throwaway):
    """Its cost enters the softmax: a heavy speed penalty slows the robot down."""
    robot = load_robot("jackal")
    base = replace_nested(MppiConfig(robot="jackal"), batch_size=200, global_costmap__enabled=False)
    speeds = []
    for critics in (base.critics, base.critics + ("throwaway",)):
        ctrl = MppiController(replace_nested(base, critics=critics), robot)
        ctrl.set_costmap(scenes.empty(), 0)
        ctrl.set_goal(Goal(8.0, 0.0))
        state = RobotState(-8.0, 0.0, 0.0)
        for k in range(40):
            now = k * 50_000_000
            ctrl.refresh_costmap(now)
            cmd, _ = ctrl.compute(RobotState(state.x, state.y, state.yaw, state.vx, 0.0, state.wz, now), now)
            pose = ctrl.model.step(state.pose, cmd, 0.05)
            state = RobotState(pose[0], pose[1], pose[2], cmd[0], 0.0, cmd[2])
        speeds.append(state.vx)
    assert throwaway.calls and speeds[1] < 0.5 * speeds[0], speeds


def test_every_package_critic_has_its_section_from_the_registry():
    cfg = MppiConfig()
    names = {f.name for f in dataclasses.fields(MppiConfig)}
    assert set(CRITICS) <= names
    for name, critic in CRITICS.items():
        section = getattr(cfg, name)
        assert type(section) is critic.config_class and section == critic.config_class()
        assert issubclass(critic.config_class, CriticConfig) and critic.name == name


def test_registration_errors():
    with pytest.raises(ValueError, match="'cost' registered twice"):
        register_critic("cost")(type("Again", (Critic,), {}))
    with pytest.raises(TypeError, match="CriticConfig subclass"):
        register_critic("bad_config", dict)
    assert "Again" not in {c.__name__ for c in CRITICS.values()} and "bad_config" not in CRITICS


def test_unknown_critic_names_the_registered_ones():
    with pytest.raises(ValueError, match=r"critics must be a subset of \['constraint', 'cost'.*got unknown \['nope'\]"):
        MppiConfig(critics=("cost", "nope"))


def test_critic_config_validation_names_the_field():
    with pytest.raises(ValueError, match="cost_weight must be in"):
        CRITICS["goal"].config_class(cost_weight=-1.0)
    with pytest.raises(ValueError, match="unknown_cost must be in"):
        replace_nested(MppiConfig(), cost__unknown_cost=300)
