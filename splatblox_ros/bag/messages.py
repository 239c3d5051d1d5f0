"""Between rclpy message objects and the CDR bytes stored in bags (imports rclpy).

:func:`serialize` gives deterministic bytes (CDR padding zeroed), :func:`deserialize` and
:func:`read_messages` turn stored bytes back into rclpy messages; :func:`message_class` and
:func:`type_name_of` map between classes and ROS type names.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Iterator
from functools import cache
from pathlib import Path
from typing import Any

from rclpy.serialization import deserialize_message, serialize_message

from splatblox_ros.bag.model import typestore
from splatblox_ros.bag.reader import read_bag

__all__ = ["deserialize", "message_class", "read_messages", "serialize", "type_name_of"]


def type_name_of(msg: Any) -> str:
    """The ROS type name of an rclpy message object or class, e.g. 'sensor_msgs/msg/PointCloud2'."""
    cls = msg if isinstance(msg, type) else type(msg)
    parts = cls.__module__.split(".")
    if len(parts) < 2 or parts[1] not in ("msg", "srv", "action") or not hasattr(cls, "_TYPE_SUPPORT"):
        raise TypeError(f"{cls.__module__}.{cls.__name__} is not a ROS message class")
    return f"{parts[0]}/{parts[1]}/{cls.__name__}"


@cache
def message_class(type_name: str) -> type:
    """The rclpy message class for a type name ('pkg/msg/Name', also 'pkg/Name').

    Raises:
        TypeError: unknown package or type (the message names it).
    """
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise TypeError(f"type name {type_name!r} is not of the form 'pkg/msg/Name'")
    pkg, kind, name = parts
    try:
        module = importlib.import_module(f"{pkg}.{kind}")
    except ImportError as exc:
        raise TypeError(f"message type {type_name!r}: Python package {pkg}.{kind} is not installed") from exc
    cls = getattr(module, name, None)
    if cls is None:
        raise TypeError(f"message type {type_name!r}: {pkg}.{kind} has no {name}")
    return cls


def serialize(msg: Any) -> bytes:
    """CDR bytes of an rclpy message with every alignment padding byte zero (deterministic).

    ``rclpy.serialization.serialize_message`` leaves CDR padding bytes uninitialised, so the same
    message can serialize to different bytes; passing them once through the rosbags typestore
    (about 1 ms for a 1.5 MB cloud, numpy views for the big arrays) makes them canonical. Types the
    Jazzy typestore does not know keep rclpy's bytes.
    """
    data = serialize_message(msg)
    type_name = type_name_of(msg)
    store = typestore()
    if type_name not in store.fielddefs:
        return data
    return bytes(store.serialize_cdr(store.deserialize_cdr(data, type_name), type_name))


def deserialize(data: bytes, type_name: str) -> Any:
    """Deserialize CDR bytes into an rclpy message of ``type_name``."""
    return deserialize_message(data, message_class(type_name))


def read_messages(
    path: Path | str, topics: Iterable[str] | None = None, **kwargs: Any
) -> Iterator[tuple[str, Any, int]]:
    """Like :func:`~splatblox_ros.bag.reader.read_bag` but yields ``(topic, rclpy_message, stamp_ns)``."""
    for m in read_bag(path, topics, **kwargs):
        yield m.topic, deserialize(m.data, m.type_name), m.stamp_ns
