"""ROS parameters that mirror a core config dataclass one to one.

``declare_config(node, GSplatConfig, prefix="gsplat")`` declares ``gsplat.<field>`` for every field
(nested dataclasses become ``gsplat.<sub>.<field>``) with the dataclass default, reads the values
and builds the (validated) config. A wrong type or a value the config rejects raises
:class:`ParameterError` naming the parameter, so the node fails at start-up with a clear message.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass

from rclpy.node import Node

from splatblox_ros.core.costmap import InflationConfig
from splatblox_ros.core.robot import FRONT_REGION_FIELDS, load_robot


class ParameterError(ValueError):
    """A parameter with a bad value or type; the message names the parameter and the allowed range."""


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise ParameterError(f"config field '{f.name}' has no default: it cannot be a ROS parameter")


def _to_param(v):
    if isinstance(v, tuple):
        return list(v)
    return v


def declare_config(node: Node, cls, prefix: str = "", overrides: dict | None = None, defaults=None,
                   exclude: tuple[str, ...] = ()):
    """Declare and read parameters for every field of the dataclass ``cls``; return an instance.

    Defaults come from ``defaults`` (an instance) when given, else from the class; a nested
    dataclass field takes its defaults from its own default instance (``default_factory``
    included), so ``field(default_factory=lambda: Sub(gain=2.0))`` declares ``sub.gain: 2.0``.
    Fields named in ``exclude`` are not parameters: they keep their default (a setting defined
    elsewhere, e.g. the robot preset's front region).
    """
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        name = f"{prefix}.{f.name}" if prefix else f.name
        default = getattr(defaults, f.name) if defaults is not None else _default(f)
        if f.name in exclude:
            values[f.name] = default
            continue
        if dataclasses.is_dataclass(default):
            values[f.name] = declare_config(node, type(default), name, overrides, defaults=default)
            continue
        if overrides and name in overrides:
            default = overrides[name]
        pdefault = _to_param(default)
        if isinstance(pdefault, list) and not pdefault:
            raise ParameterError(f"parameter '{name}': empty list defaults cannot be typed")
        try:
            node.declare_parameter(name, pdefault)
            value = node.get_parameter(name).value
        except Exception as exc:  # noqa: BLE001 - rclpy raises several types; re-raised with the name
            raise ParameterError(f"parameter '{name}': {exc}") from exc
        if isinstance(default, tuple):
            value = tuple(value)
        if isinstance(default, float) and isinstance(value, int):
            value = float(value)
        hint = hints.get(f.name)
        if hint is float and isinstance(value, int):
            value = float(value)
        values[f.name] = value
    try:
        return cls(**values)
    except (ValueError, TypeError) as exc:
        raise config_error(exc, prefix, [f.name for f in dataclasses.fields(cls)]) from exc


def config_error(exc: Exception, prefix: str = "", fields: list[str] | None = None) -> ParameterError:
    """A config's validation error as a ParameterError naming the full parameter.

    Config messages start with the field name (``"window_size must be in (1, 200] m, got -3"``).
    """
    text = str(exc)
    head = text.split(" ", 1)[0].strip(":'\"")
    if fields is None or head in fields:
        name = f"{prefix}.{head}" if prefix else head
        rest = text.split(" ", 1)[1] if " " in text else ""
        return ParameterError(f"parameter '{name}' {rest}".rstrip())
    return ParameterError(f"parameters '{prefix}.*': {text}" if prefix else f"parameter error: {text}")


def check_device(name: str, device: str) -> None:
    """ParameterError naming ``name`` when the torch ``device`` cannot be used here (``cuda`` without
    CUDA, a GPU index beyond the ones present)."""
    import torch  # noqa: PLC0415 - torch only for a device parameter

    if not device.startswith("cuda"):
        return
    if not torch.cuda.is_available():
        raise ParameterError(f"parameter '{name}' is '{device}' but CUDA is not available here "
                             f"(torch {torch.__version__} sees no GPU): use '{name}:=cpu'")
    index = device.split(":", 1)[1] if ":" in device else "0"
    if not index.isdigit() or int(index) >= torch.cuda.device_count():
        raise ParameterError(f"parameter '{name}' is '{device}' but this machine has {torch.cuda.device_count()} CUDA device(s)")


@dataclass(frozen=True)
class RobotParams:
    """The graph-wide ``robot`` parameter: a preset name (ghost, jackal) or a preset YAML path."""

    robot: str = "ghost"


@dataclass(frozen=True)
class InflationParams:
    """Nav2 inflation: ``inflation_radius`` [m] and ``cost_scaling_factor`` [1/m] (checked with the
    robot's inscribed radius by ``InflationConfig``)."""

    inflation_radius: float = 0.8
    cost_scaling_factor: float = 3.0


def declare_robot(node: Node, default: str = "ghost"):
    """The ``robot`` parameter (a preset name or YAML path) loaded as a RobotConfig."""

    name = declare_config(node, RobotParams, defaults=RobotParams(default)).robot
    try:
        return load_robot(name)
    except (FileNotFoundError, ValueError) as exc:
        raise ParameterError(f"parameter 'robot': {exc}") from exc


def declare_front_config(node: Node, cls, prefix: str, robot):
    """``declare_config`` of a config with a front region (``TraversabilityConfig``, ``FusionConfig``):
    its ``front_*`` fields come from the robot preset's ``front_region``, every other field is a parameter."""
    return declare_config(node, cls, prefix, defaults=dataclasses.replace(cls(), **robot.front_region.fields()),
                          exclude=FRONT_REGION_FIELDS)


def declare_inflation(node: Node, robot):
    """Nav2 inflation parameters ``inflation_radius`` [m] and ``cost_scaling_factor`` [1/m], with the
    inscribed radius from the robot preset."""

    p = declare_config(node, InflationParams)
    try:
        return InflationConfig(p.inflation_radius, robot.inscribed_radius, p.cost_scaling_factor)
    except ValueError as exc:
        raise config_error(exc) from exc


#: Parameters a launch gives every node of the graph (``splatblox-launch`` and the launch file pass
#: ``robot`` to each, a ``/**`` params file its graph-wide keys): a node that does not use one is
#: told by name in a warning rather than failing. ``qos_overrides.*`` are Jazzy's standard QoS
#: override parameters, read only by publishers and subscriptions that opt in.
GRAPH_WIDE = ("robot",)
TOLERATED_PREFIXES = ("qos_overrides.",)


def unknown_parameters(node: Node) -> tuple[list[str], list[str]]:
    """(rejected, tolerated): parameters given to ``node`` (command line, params file, overrides)
    that it never declared. rclpy ignores them silently, so ``-p inflation_radius:=-1.0`` on a node
    without that parameter would start normally."""
    given = set(getattr(node, "_parameter_overrides", {}) or {})
    unknown = sorted(n for n in given if not node.has_parameter(n))
    tolerated = [n for n in unknown if n in GRAPH_WIDE or n.startswith(TOLERATED_PREFIXES)]
    return [n for n in unknown if n not in tolerated], tolerated


def check_unknown_parameters(node: Node) -> None:
    """Raise ParameterError naming every unknown parameter; warn by name for the tolerated ones."""
    rejected, tolerated = unknown_parameters(node)
    if tolerated:
        node.get_logger().warning(f"ignoring parameter(s) this node does not use: {', '.join(tolerated)}")
    if rejected:
        raise ParameterError(f"unknown parameter(s) {', '.join(repr(n) for n in rejected)} for node "
                             f"'{node.get_name()}' (misspelt, or meant for another node?)")

