"""QoS profiles between rclpy and rosbag2's stored form (rosbags ``Qos``); imports rclpy.

rosbag2 stores the profiles each topic's publishers offered (``offered_qos_profiles``); replay
offers them again and record stores what it saw. An infinite duration is stored as
(9223372036 s, 854775807 ns); unknown or unspecified policies and durations become rclpy's defaults.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

__all__ = ["as_qos", "playback_qos", "qos_from_rclpy", "qos_to_rclpy", "subscription_qos"]

# rosbag2 writes an infinite QoS duration as this (sec, nsec) pair; treat anything this large as "infinite".
_INFINITE_NS = 2**63 - 1


def _qos_time(ns: int) -> QosTime:
    if ns >= _INFINITE_NS:
        return QosTime(9223372036, 854775807)
    return QosTime(int(ns // 1_000_000_000), int(ns % 1_000_000_000))


def _duration(t: QosTime) -> Duration | None:
    ns = int(t.sec) * 1_000_000_000 + int(t.nsec)
    if ns <= 0 or ns >= _INFINITE_NS:
        return None  # unspecified or infinite: the rclpy default
    return Duration(nanoseconds=ns)


def qos_from_rclpy(profile: QoSProfile) -> Qos:
    """rclpy QoSProfile -> rosbags Qos (what rosbag2 stores as an offered profile)."""
    return Qos(
        history=QosHistory[profile.history.name],
        depth=int(profile.depth),
        reliability=QosReliability[profile.reliability.name],
        durability=QosDurability[profile.durability.name],
        deadline=_qos_time(profile.deadline.nanoseconds),
        lifespan=_qos_time(profile.lifespan.nanoseconds),
        liveliness=QosLiveliness[profile.liveliness.name],
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def qos_to_rclpy(qos: Qos) -> QoSProfile:
    """rosbags Qos -> rclpy QoSProfile; unknown/unspecified policies and durations become rclpy defaults."""

    def policy(enum: Any, name: str, default: Any) -> Any:
        value = enum.__members__.get(name, default)
        return default if value.name == "UNKNOWN" else value

    kwargs: dict[str, Any] = {
        "history": policy(HistoryPolicy, qos.history.name, HistoryPolicy.KEEP_LAST),
        "depth": max(1, int(qos.depth)),
        "reliability": policy(ReliabilityPolicy, qos.reliability.name, ReliabilityPolicy.RELIABLE),
        "durability": policy(DurabilityPolicy, qos.durability.name, DurabilityPolicy.VOLATILE),
        "liveliness": policy(LivelinessPolicy, qos.liveliness.name, LivelinessPolicy.SYSTEM_DEFAULT),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        d = _duration(getattr(qos, key))
        if d is not None:
            kwargs[key] = d
    return QoSProfile(**kwargs)


def as_qos(p: Qos | QoSProfile) -> Qos:
    """A stored profile as rosbags ``Qos`` (rclpy profiles are converted)."""
    return p if isinstance(p, Qos) else qos_from_rclpy(p)


def _keep_last(depth: int, reliable: bool, latched: bool) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def subscription_qos(offered: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """Recording: a subscription QoS compatible with every offered publisher profile (rosbag2's rule):
    reliable / transient-local only when every publisher offers it."""
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return _keep_last(depth, reliable, latched)


def playback_qos(offered: Sequence[Qos], min_depth: int) -> QoSProfile:
    """Replay: the publisher QoS for a recorded topic from its stored profiles (rosbag2's rule;
    reliable + volatile when nothing was recorded), depth at least ``min_depth``."""
    reliable = all(q.reliability == QosReliability.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    return _keep_last(max([min_depth] + [int(q.depth) for q in offered]), reliable, latched)
