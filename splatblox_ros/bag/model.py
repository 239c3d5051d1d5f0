"""The plain records of the bag package: the error, a stored message, topic and bag summaries.

No rclpy here (nor in :mod:`.reader`, :mod:`.recovery`, :mod:`.chunks`): reading a bag needs no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

from rosbags.interfaces import Qos
from rosbags.typesys import Stores, get_typestore

__all__ = ["BagError", "BagInfo", "BagMessage", "TopicInfo", "absolute_topic", "typestore"]


class BagError(RuntimeError):
    """A bag could not be read or written; names the file and, where known, where it broke.

    Attributes:
        path: the bag file (or directory) concerned.
        offset: byte offset in ``path`` where the fault was found, or None.
        index: 0-based index of the first message that could not be read (= messages read before it), or None.
    """

    def __init__(self, path: Path | str, problem: str, *, offset: int | None = None, index: int | None = None):
        self.path = Path(path)
        self.offset = offset
        self.index = index
        where = []
        if offset is not None:
            where.append(f"at byte offset {offset}")
        if index is not None:
            where.append(f"at message index {index}")
        super().__init__(f"{self.path}: {problem}" + (f" ({', '.join(where)})" if where else ""))


class BagMessage(NamedTuple):
    """One serialized message as stored in a bag."""

    topic: str
    type_name: str  # e.g. 'sensor_msgs/msg/PointCloud2'
    data: bytes  # CDR serialized message, exactly as recorded
    stamp_ns: int  # log (receive) time, int nanoseconds since the epoch


@dataclass(frozen=True)
class TopicInfo:
    """A topic in a bag: its type, the QoS profiles its publishers offered, and its message count."""

    name: str
    type_name: str
    qos: tuple[Qos, ...] = ()
    count: int = 0


@dataclass(frozen=True)
class BagInfo:
    """Summary of a bag.

    ``start_ns``/``end_ns`` are the first and last log times (int ns; 0, 0 for an empty bag);
    ``broken`` holds the error a damaged file stopped at (the counts then cover what was readable).
    """

    path: Path
    storage: str  # 'mcap' or 'sqlite3'
    topics: dict[str, TopicInfo]
    message_count: int
    start_ns: int
    end_ns: int
    broken: BagError | None = field(default=None, compare=False)

    @property
    def duration_ns(self) -> int:
        return max(0, self.end_ns - self.start_ns)


def absolute_topic(topic: str) -> str:
    """``topic`` with a leading slash (bags store absolute names); empty names raise ValueError."""
    topic = topic.strip()
    if not topic:
        raise ValueError("topic names must not be empty")
    return topic if topic.startswith("/") else "/" + topic


@cache
def typestore() -> Any:
    """The rosbags ROS 2 Jazzy typestore: the message definitions written into bags."""
    return get_typestore(Stores.ROS2_JAZZY)
