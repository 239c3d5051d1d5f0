"""Read rosbag2 bags: MCAP or sqlite3, a bag directory or a bare file, damaged MCAP files too (no rclpy).

Reading (:func:`read_bag`, :func:`bag_info`) accepts a bag directory, a bare ``.mcap`` file or a
``.db3`` (sqlite3) file and yields ``(topic, type_name, raw_bytes, stamp_ns)`` in log-time order,
through ``rosbags``' reader. An MCAP file that ``rosbags`` refuses to open is read by the record
scanner of :mod:`.recovery` instead, up to its fault, which is then raised as :class:`~.model.BagError`
naming the file, the byte offset and the message index where it broke. rclpy message objects:
:func:`~.messages.read_messages`.
"""

from __future__ import annotations

import sqlite3
import struct
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, ReaderError

from splatblox_ros.bag.chunks import zstd
from splatblox_ros.bag.model import BagError, BagInfo, BagMessage, TopicInfo
from splatblox_ros.bag.recovery import locate_fault, recover, scan_info

__all__ = ["bag_info", "read_bag"]

# What the libraries raise on a damaged file once reading has started (sqlite3 for .db3, the decompressors
# for compressed chunks, struct/ValueError/KeyError for garbled records).
_READ_ERRORS = (
    ReaderError,
    OSError,
    KeyError,
    ValueError,
    struct.error,
    zlib.error,
    sqlite3.Error,
    zstd.ZstdError,
    RuntimeError,
)


def _resolve(path: Path | str) -> tuple[Path, Path | None, str]:
    """(what to open with rosbags, the storage file for recovery, storage id)."""
    p = Path(path)
    if not p.exists():
        raise BagError(p, "no such bag (file or directory)")
    if p.is_dir():
        files = sorted(p.glob("*.mcap")) + sorted(p.glob("*.db3"))
        if (p / "metadata.yaml").exists():
            mcaps = sorted(p.glob("*.mcap"))
            return p, (mcaps[0] if len(mcaps) == 1 else None), ("mcap" if mcaps else "sqlite3")
        if len(files) != 1:
            raise BagError(p, f"not a bag: no metadata.yaml and {len(files)} .mcap/.db3 files")
        p = files[0]
    if p.suffix == ".mcap":
        return p, p, "mcap"
    if p.suffix == ".db3":
        return p, None, "sqlite3"
    raise BagError(p, f"unrecognised bag file type {p.suffix!r} (expected a bag directory, .mcap or .db3)")


def _qos_list(conn: Any) -> tuple[Qos, ...]:
    return tuple(getattr(conn.ext, "offered_qos_profiles", ()) or ())


def _info_from_reader(path: Path, storage: str, reader: Reader) -> BagInfo:
    topics: dict[str, TopicInfo] = {}
    for c in reader.connections:
        old = topics.get(c.topic)
        topics[c.topic] = TopicInfo(
            c.topic, c.msgtype, (old.qos if old else ()) + _qos_list(c), (old.count if old else 0) + c.msgcount
        )
    n = reader.message_count
    return BagInfo(path, storage, topics, n, reader.start_time if n else 0, (reader.end_time - 1) if n else 0)


def bag_info(path: Path | str) -> BagInfo:
    """Topics, types, offered QoS, counts and time span of a bag.

    A damaged MCAP file is scanned to its fault: the result then covers the readable part and
    ``broken`` holds the :class:`~.model.BagError` (nothing is raised for the damage itself).
    """
    target, recover_file, storage = _resolve(path)
    try:
        with Reader(target) as reader:
            return _info_from_reader(target, storage, reader)
    except (ReaderError, OSError, KeyError, ValueError, struct.error) as exc:
        if recover_file is None:
            raise BagError(target, f"cannot open bag: {exc}") from exc
    return scan_info(recover_file)


def read_bag(
    path: Path | str,
    topics: Iterable[str] | None = None,
    start_ns: int | None = None,
    stop_ns: int | None = None,
) -> Iterator[BagMessage]:
    """Yield ``BagMessage(topic, type_name, raw_bytes, stamp_ns)`` in log-time order.

    Args:
        path: bag directory, ``.mcap`` or ``.db3`` file.
        topics: only these topics (None: all).
        start_ns, stop_ns: only log times in ``[start_ns, stop_ns)`` (None: unbounded).

    Raises:
        BagError: the bag cannot be opened, or it is damaged; in the latter case every message
            before the fault has been yielded first, and the error names the file, the byte offset
            (MCAP) and the index of the first unreadable message. For a damaged MCAP file the order is
            the file's order, time-sorted within each chunk (rosbag2 writers write in time order).
    """
    wanted = None if topics is None else set(topics)
    target, recover_file, _storage = _resolve(path)
    reader = Reader(target)
    try:
        reader.open()
    except (ReaderError, OSError, KeyError, ValueError, struct.error) as exc:
        if recover_file is None:
            raise BagError(target, f"cannot open bag: {exc}") from exc
        yield from recover(recover_file, wanted, start_ns, stop_ns)
        return
    index = 0
    try:
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        for conn, stamp, data in reader.messages(conns, start=start_ns, stop=stop_ns):
            yield BagMessage(conn.topic, conn.msgtype, bytes(data), int(stamp))
            index += 1
    except _READ_ERRORS as exc:
        offset, file = None, target
        if recover_file is not None:  # find the damaged byte with the scanner
            file = recover_file
            offset = locate_fault(recover_file)
        raise BagError(file, f"damaged bag: {type(exc).__name__}: {exc}", offset=offset, index=index) from exc
    finally:
        reader.close()
