"""Parameters mirror config dataclasses; start-up errors name the parameter and exit with code 2."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass, field

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter

from splatblox_ros.ros.params import ParameterError, declare_config

pytestmark = pytest.mark.ros


@dataclass(frozen=True)
class Inner:
    gain: float = 1.5  # [1/s]

    def __post_init__(self):
        if not 0 < self.gain <= 10:
            raise ValueError(f"gain must be in (0, 10] 1/s, got {self.gain}")


@dataclass(frozen=True)
class Outer:
    rate_hz: float = 10.0
    count: int = 3
    name: str = "x"
    sizes: tuple = (1.0, 2.0)
    inner: Inner = field(default_factory=Inner)
    tuned: Inner = field(default_factory=lambda: Inner(gain=4.0))

    def __post_init__(self):
        if self.count < 1:
            raise ValueError(f"count must be >= 1, got {self.count}")


def test_declares_every_field_with_defaults_and_overrides(ros):
    node = ros.add(Node("p1", context=ros.context, parameter_overrides=[Parameter("cfg.inner.gain", value=2.5),
                                                                         Parameter("cfg.rate_hz", value=20.0)]))
    cfg = declare_config(node, Outer, "cfg")
    assert cfg == Outer(rate_hz=20.0, inner=Inner(2.5))
    assert cfg.tuned.gain == 4.0 and node.get_parameter("cfg.tuned.gain").value == 4.0  # the factory's default
    assert node.get_parameter("cfg.sizes").value == [1.0, 2.0]
    assert isinstance(cfg.sizes, tuple)


@pytest.mark.parametrize("name, value, words", [("cfg.count", 0, "parameter 'cfg.count' must be >= 1"),
                                                ("cfg.inner.gain", 50.0, "parameter 'cfg.inner.gain' must be in"),
                                                ("cfg.rate_hz", "fast", "cfg.rate_hz")])
def test_bad_values_name_the_parameter(ros, name, value, words):
    node = ros.add(Node("p2", context=ros.context, parameter_overrides=[Parameter(name, value=value)]))
    with pytest.raises(ParameterError, match=words):
        declare_config(node, Outer, "cfg")


def test_node_with_a_bad_parameter_exits_2_with_a_clear_message():
    p = subprocess.run(
        [sys.executable, "-m", "splatblox_ros.nodes.esdf_fusion", "--ros-args", "-p", "fusion.resolution:=5.0"],
        capture_output=True, text=True, timeout=60,
    )
    assert p.returncode == 2, p.stderr
    assert "parameter 'fusion.resolution' must be in (0.01, 1.0] m, got 5.0" in p.stderr
    assert "Traceback" not in p.stderr
