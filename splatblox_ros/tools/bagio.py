"""rosbag2 bag input/output: write MCAP bags, read MCAP and sqlite3 bags, survive truncated files.

The one module that touches bag files. Everything here works on *serialized* (CDR) messages so
that replay and record are byte-exact; helpers turn them into rclpy message objects on request.

Writing (:func:`write_bag`, :class:`BagWriter`) goes through ``rosbags`` as a rosbag2 version 9
bag with MCAP storage (``<dir>/<dir>.mcap`` + ``metadata.yaml``), type definitions from the
ROS 2 Jazzy typestore, optional offered QoS profiles per topic. MCAP chunks are zstd-compressed
by default (``compression='zstd'``; also ``'lz4'`` or ``'none'``): this is MCAP's own chunk
compression, invisible to rosbag2 (``metadata.yaml`` keeps ``compression_format: ''``, as
rosbag2's MCAP plugin writes it for ``--storage-preset-profile zstd_fast``), so every MCAP reader opens the
bag and only the chunk records differ from an uncompressed one. The same input gives the same
bytes: no wall-clock time or random ids are written, the compressors are deterministic, and rclpy
message objects are serialized with their CDR padding zeroed (:func:`serialize`; rclpy leaves it
uninitialised). Raw bytes are stored exactly as given.

Reading (:func:`read_bag`, :func:`bag_info`) accepts a bag directory, a bare ``.mcap`` file or a
``.db3`` (sqlite3) file and yields ``(topic, type_name, raw_bytes, stamp_ns)`` in log-time order.
An MCAP file that ``rosbags`` refuses to open (a recording that was killed, a copy cut short, a
missing footer or ``metadata.yaml``) is read by a small record scanner in this module instead:
it yields every message up to the fault, including the complete messages inside a chunk cut short
(for a compressed chunk: those in the compressed blocks that arrived whole, zstd 128 KiB, lz4
64 KiB of messages), and then raises :class:`BagError` naming the file, the byte offset and the
message index where the file broke. What the libraries do on such a file (checked with
rosbags 0.11.9 and mcap 1.6.0): ``rosbags`` refuses to open it at all ("File end magic is
invalid"), ``mcap``'s seeking reader misreads the tail as a record of absurd length, and its
stream reader stops with ``EndOfFile`` losing the whole partial chunk.
"""

from __future__ import annotations

import importlib
import sqlite3
import struct
import zlib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache, partial
from pathlib import Path
from typing import Any, NamedTuple

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_typestore

try:
    from compression import zstd  # Python >= 3.14
except ImportError:
    from backports import zstd  # what rosbags uses before 3.14
from lz4.frame import LZ4FrameDecompressor
from lz4.frame import compress as _lz4_compress
from lz4.frame import decompress as _lz4_decompress

__all__ = [
    "BagError",
    "BagInfo",
    "BagMessage",
    "BagWriter",
    "TopicInfo",
    "bag_info",
    "deserialize",
    "message_class",
    "qos_from_rclpy",
    "qos_to_rclpy",
    "read_bag",
    "read_messages",
    "serialize",
    "type_name_of",
    "write_bag",
]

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

MCAP_MAGIC = b"\x89MCAP0\r\n"
# MCAP chunk compressions the writer offers -> the range of its compression_level (None: library default).
CHUNK_COMPRESSIONS = {"zstd": (1, 22), "lz4": (0, 16), "none": None}
# rosbag2 writes an infinite QoS duration as this (sec, nsec) pair; treat anything this large as "infinite".
_INFINITE_NS = 2**63 - 1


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


# --------------------------------------------------------------------------------------------------
# message types


def absolute_topic(topic: str) -> str:
    """``topic`` with a leading slash (bags store absolute names); empty names raise ValueError."""
    topic = topic.strip()
    if not topic:
        raise ValueError("topic names must not be empty")
    return topic if topic.startswith("/") else "/" + topic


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
    store = _typestore()
    if type_name not in store.fielddefs:
        return data
    return bytes(store.serialize_cdr(store.deserialize_cdr(data, type_name), type_name))


def deserialize(data: bytes, type_name: str) -> Any:
    """Deserialize CDR bytes into an rclpy message of ``type_name``."""
    return deserialize_message(data, message_class(type_name))


@cache
def _typestore() -> Any:
    return get_typestore(Stores.ROS2_JAZZY)


# --------------------------------------------------------------------------------------------------
# QoS between rclpy and rosbags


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


def _as_qos(p: Qos | QoSProfile) -> Qos:
    return p if isinstance(p, Qos) else qos_from_rclpy(p)


# --------------------------------------------------------------------------------------------------
# writing


def _check_compression(storage: str, compression: str | None, level: int | None) -> str:
    """The chunk compression to use ('zstd', 'lz4' or 'none'); ValueError naming the bad argument."""
    if compression is None:
        compression = "zstd" if storage == "mcap" else "none"
    if compression not in CHUNK_COMPRESSIONS:
        raise ValueError(f"compression must be one of {sorted(CHUNK_COMPRESSIONS)}, got {compression!r}")
    if storage != "mcap" and compression != "none":
        raise ValueError(f"compression {compression!r} is MCAP chunk compression; storage {storage!r} takes 'none'")
    if level is not None:
        limits = CHUNK_COMPRESSIONS[compression]
        if limits is None:
            raise ValueError("compression_level needs compression 'zstd' or 'lz4', not 'none'")
        if isinstance(level, bool) or not isinstance(level, int) or not limits[0] <= level <= limits[1]:
            raise ValueError(
                f"compression_level for {compression} must be an int in [{limits[0]}, {limits[1]}], got {level!r}"
            )
    return compression


class _McapChunkWriter(McapWriter):
    """rosbags' MCAP storage writer with a chosen chunk compressor.

    rosbags compresses chunks only with zstd at its default level (``CompressionMode.STORAGE``);
    this sets the two attributes its ``close_chunk`` uses (``compression``, the name written into
    the chunk and chunk-index records, and ``compressor``), so everything else in the file
    (schemas, channels, message indexes, summary, rosbag2 metadata record) stays rosbags' own bytes.
    rosbags leaves the chunk CRC at 0 (not computed), so the compressed streams carry their own
    checksum instead (zstd frame checksum, lz4 content checksum; 4 bytes a chunk), which every
    decoder checks: a damaged compressed chunk fails to decode instead of giving wrong bytes.
    """

    def __init__(self, path: Path, compression_mode: CompressionMode, *, chunk_compression: str, level: int | None):
        super().__init__(path, compression_mode)
        if not (isinstance(getattr(self, "compression", None), str) and callable(getattr(self, "compressor", None))):
            self.abort()
            raise BagError(path, "this rosbags version's McapWriter has no compression/compressor attributes")
        if chunk_compression == "zstd":
            options = {
                zstd.CompressionParameter.compression_level: zstd.COMPRESSION_LEVEL_DEFAULT if level is None else level,
                zstd.CompressionParameter.checksum_flag: 1,
            }
            self.compression, self.compressor = "zstd", partial(zstd.compress, options=options)
        elif chunk_compression == "lz4":
            self.compression = "lz4"
            self.compressor = partial(
                _lz4_compress, compression_level=0 if level is None else level, content_checksum=True
            )
        # 'none': rosbags' own uncompressed chunks


class _Rosbag2Writer(Writer):
    """rosbags' rosbag2 Writer whose MCAP storage compresses chunks (metadata.yaml unchanged)."""

    def __init__(self, path: Path, *, storage_plugin: StoragePlugin, chunk_compression: str, level: int | None):
        super().__init__(path, version=9, storage_plugin=storage_plugin)
        self.STORAGE_PLUGINS = {
            **Writer.STORAGE_PLUGINS,
            StoragePlugin.MCAP: partial(_McapChunkWriter, chunk_compression=chunk_compression, level=level),
        }


class BagWriter:
    """Incremental rosbag2 MCAP (or sqlite3) writer for serialized messages or rclpy messages.

    Use as a context manager; on a clean exit the MCAP footer/summary and metadata.yaml are written,
    on an exception what was written so far is kept (readable with :func:`read_bag`'s recovery).

        with BagWriter(out_dir) as w:
            w.add_topic('/points', 'sensor_msgs/msg/PointCloud2', qos=[SENSOR_QOS])
            w.write('/points', raw_bytes, stamp_ns)

    Args:
        path: bag directory to create.
        storage: 'mcap' or 'sqlite3'.
        overwrite: replace an existing bag directory (only plain files in it).
        compression: MCAP chunk compression, 'zstd', 'lz4' or 'none'; None: 'zstd' for MCAP,
            'none' for sqlite3 (which takes nothing else). Chunks hold about 1 MiB of messages
            before compression (a chunk is closed by the message that takes it past 1 MiB).
        compression_level: zstd level in [1, 22] (None: 3, zstd's default) or lz4 frame level in
            [0, 16] (None: 0, the fast mode); higher is smaller and slower.

    Raises:
        ValueError: an unknown storage or compression, or a level out of range (the message names it).
    """

    def __init__(
        self,
        path: Path | str,
        *,
        storage: str = "mcap",
        overwrite: bool = False,
        compression: str | None = None,
        compression_level: int | None = None,
    ):
        self.path = Path(path)
        if storage not in ("mcap", "sqlite3"):
            raise ValueError(f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
        self.compression = _check_compression(storage, compression, compression_level)
        if self.path.exists():
            if not overwrite:
                raise BagError(self.path, "exists already; refusing to overwrite (pass overwrite=True)")
            _remove_bag_dir(self.path)
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self._writer = _Rosbag2Writer(
            self.path, storage_plugin=plugin, chunk_compression=self.compression, level=compression_level
        )
        self._writer.open()
        self._connections: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self.count = 0
        self._closed = False

    def add_topic(self, topic: str, type_name: str, qos: Sequence[Qos | QoSProfile] = ()) -> None:
        """Declare a topic with its type and the QoS profiles its publishers offered (idempotent)."""
        if topic in self._types:
            if self._types[topic] != type_name:
                raise BagError(self.path, f"topic {topic} already has type {self._types[topic]}, not {type_name}")
            return
        store = _typestore()
        if type_name not in store.fielddefs:
            raise BagError(self.path, f"message type {type_name!r} of {topic} is not in the ROS 2 Jazzy typestore")
        try:
            conn = self._writer.add_connection(
                topic, type_name, typestore=store, offered_qos_profiles=[_as_qos(q) for q in qos]
            )
        except WriterError as exc:
            raise BagError(self.path, f"cannot add topic {topic}: {exc}") from exc
        self._connections[topic] = conn
        self._types[topic] = type_name

    def write(self, topic: str, msg: Any, stamp_ns: int, type_name: str | None = None) -> None:
        """Write one message: an rclpy message object, or CDR bytes (then the topic's type must be known).

        Args:
            topic: topic name.
            msg: rclpy message, or ``bytes``/``bytearray``/``memoryview`` holding its CDR serialization.
            stamp_ns: log time, int nanoseconds.
            type_name: required for bytes on a topic not added yet.
        """
        if isinstance(msg, bytes | bytearray | memoryview):
            data = bytes(msg)
            if type_name is None:
                type_name = self._types.get(topic)
                if type_name is None:
                    raise BagError(self.path, f"raw bytes on new topic {topic} need an explicit type name")
        else:
            msg_type = type_name_of(msg)
            if type_name is not None and type_name != msg_type:
                raise BagError(self.path, f"{topic}: message is {msg_type}, declared {type_name}")
            type_name = msg_type
            data = serialize(msg)
        if topic not in self._types:
            self.add_topic(topic, type_name)
        elif self._types[topic] != type_name:
            raise BagError(self.path, f"topic {topic} has type {self._types[topic]}, got {type_name}")
        self._writer.write(self._connections[topic], int(stamp_ns), data)
        self.count += 1

    def close(self) -> None:
        """Finish the file (index, summary, metadata.yaml). Safe to call twice."""
        if not self._closed:
            self._closed = True
            self._writer.close()

    def abort(self) -> None:
        """Stop without a summary; the data written so far stays readable through recovery."""
        if not self._closed:
            self._closed = True
            self._writer.abort()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None or issubclass(exc_type, KeyboardInterrupt):
            self.close()
        else:
            self.abort()


def _remove_bag_dir(path: Path) -> None:
    if path.is_dir():
        for child in path.iterdir():
            if child.is_dir():
                raise BagError(path, f"refusing to overwrite: {child} is a directory, not a bag file")
        for child in path.iterdir():
            child.unlink()
        path.rmdir()
    else:
        path.unlink()


def write_bag(
    path: Path | str,
    messages: Iterable[tuple],
    *,
    qos: Mapping[str, Sequence[Qos | QoSProfile]] | None = None,
    types: Mapping[str, str] | None = None,
    storage: str = "mcap",
    overwrite: bool = False,
    compression: str | None = None,
    compression_level: int | None = None,
) -> Path:
    """Write a rosbag2 bag (MCAP by default) from ``(topic, msg_or_bytes, stamp_ns[, type_name])`` tuples.

    Args:
        path: bag directory to create (must not exist unless ``overwrite``).
        messages: rclpy message objects are serialized and typed from their class; raw CDR bytes take
            their type from the optional 4th tuple element or from ``types[topic]``.
        qos: offered QoS profiles per topic (rosbags ``Qos`` or rclpy ``QoSProfile``), stored in the metadata.
        types: topic -> type name, declares topics up front (also ones without messages).
        storage: 'mcap' or 'sqlite3'.
        overwrite: replace an existing bag directory.
        compression: MCAP chunk compression 'zstd' (the default for MCAP), 'lz4' or 'none'
            (the only choice, and the default, for sqlite3); see :class:`BagWriter`.
        compression_level: see :class:`BagWriter` (None: the compressor's default).

    Returns:
        The bag directory. Topics are registered in order of first appearance (types first, then
        messages), so the same input always gives the same bytes.
    """
    qos = dict(qos or {})
    types = dict(types or {})
    with BagWriter(
        path, storage=storage, overwrite=overwrite, compression=compression, compression_level=compression_level
    ) as writer:
        for topic, type_name in types.items():
            writer.add_topic(topic, type_name, qos.get(topic, ()))
        for item in messages:
            topic, msg, stamp_ns = item[0], item[1], item[2]
            type_name = item[3] if len(item) > 3 else types.get(topic)
            if topic not in writer._types:
                if type_name is None and not isinstance(msg, bytes | bytearray | memoryview):
                    type_name = type_name_of(msg)
                if type_name is None:
                    raise BagError(path, f"raw bytes on topic {topic} need a type name (4th element or types=)")
                writer.add_topic(topic, type_name, qos.get(topic, ()))
            writer.write(topic, msg, stamp_ns, type_name)
    return Path(path)


# --------------------------------------------------------------------------------------------------
# reading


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
    ``broken`` holds the :class:`BagError` (nothing is raised for the damage itself).
    """
    target, recover_file, storage = _resolve(path)
    try:
        with Reader(target) as reader:
            return _info_from_reader(target, storage, reader)
    except (ReaderError, OSError, KeyError, ValueError, struct.error) as exc:
        if recover_file is None:
            raise BagError(target, f"cannot open bag: {exc}") from exc
    scan = _McapScan(recover_file)
    counts: dict[str, int] = {}
    first, last, n = None, None, 0
    broken = None
    try:
        for _topic_id, topic, _type, _data, stamp in scan.messages():
            counts[topic] = counts.get(topic, 0) + 1
            first = stamp if first is None else min(first, stamp)
            last = stamp if last is None else max(last, stamp)
            n += 1
    except BagError as err:
        broken = err
    topics = {
        ch.topic: TopicInfo(ch.topic, ch.type_name, ch.qos, counts.get(ch.topic, 0)) for ch in scan.channels.values()
    }
    return BagInfo(recover_file, "mcap", topics, n, first or 0, last or 0, broken)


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
        yield from _recover(recover_file, wanted, start_ns, stop_ns)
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
            offset = _locate_fault(recover_file)
        raise BagError(file, f"damaged bag: {type(exc).__name__}: {exc}", offset=offset, index=index) from exc
    finally:
        reader.close()


def _recover(file: Path, wanted: set[str] | None, start_ns: int | None, stop_ns: int | None) -> Iterator[BagMessage]:
    scan = _McapScan(file)
    lo = -(2**63) if start_ns is None else start_ns
    hi = 2**63 if stop_ns is None else stop_ns
    for _cid, topic, type_name, data, stamp in scan.messages():
        if (wanted is None or topic in wanted) and lo <= stamp < hi:
            yield BagMessage(topic, type_name, data, stamp)


def _locate_fault(file: Path) -> int | None:
    """Byte offset of the first damaged record of an MCAP file (None if the scan finds none)."""
    try:
        for _ in _McapScan(file).messages():
            pass
    except BagError as err:
        return err.offset
    return None


def read_messages(
    path: Path | str, topics: Iterable[str] | None = None, **kwargs: Any
) -> Iterator[tuple[str, Any, int]]:
    """Like :func:`read_bag` but yields ``(topic, rclpy_message, stamp_ns)``."""
    for m in read_bag(path, topics, **kwargs):
        yield m.topic, deserialize(m.data, m.type_name), m.stamp_ns


# --------------------------------------------------------------------------------------------------
# MCAP record scanner for damaged files (https://mcap.dev/spec, written from the spec)

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_DATA_END = 0x0F


@dataclass(frozen=True)
class _Channel:
    id: int
    topic: str
    type_name: str
    qos: tuple[Qos, ...]


class _Truncated(Exception):
    """Internal: a record runs past the end of the available bytes."""


class _Buf:
    """Little-endian cursor over a bytes object."""

    __slots__ = ("b", "i")

    def __init__(self, b: bytes | memoryview, i: int = 0):
        self.b, self.i = b, i

    def take(self, n: int) -> memoryview:
        if n < 0 or self.i + n > len(self.b):
            raise _Truncated
        v = memoryview(self.b)[self.i : self.i + n]
        self.i += n
        return v

    def u16(self) -> int:
        return struct.unpack_from("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack_from("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack_from("<Q", self.take(8))[0]

    def string(self) -> str:
        return bytes(self.take(self.u32())).decode("utf-8", errors="replace")


class _McapScan:
    """Sequential reader of MCAP records that stops cleanly at the first damaged byte."""

    def __init__(self, file: Path):
        self.file = file
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, _Channel] = {}
        self.count = 0

    def _error(self, problem: str, offset: int) -> BagError:
        return BagError(self.file, problem, offset=offset, index=self.count)

    def messages(self) -> Iterator[tuple[int, str, str, bytes, int]]:
        """Yield (channel_id, topic, type_name, data, log_time) until the footer or the fault."""
        with self.file.open("rb") as f:
            size = self.file.stat().st_size
            if f.read(8) != MCAP_MAGIC:
                raise self._error("not an MCAP file (bad magic)", 0)
            pos = 8
            while True:
                head = f.read(9)
                if len(head) == 0:
                    raise self._error(f"truncated: file ends after {size} bytes without the MCAP footer", pos)
                if len(head) < 9:
                    raise self._error("truncated inside a record header", pos)
                op, length = head[0], struct.unpack_from("<Q", head, 1)[0]
                body_at = pos + 9
                if op == _OP_FOOTER:
                    f.seek(body_at + length)
                    if f.read(8) != MCAP_MAGIC:
                        raise self._error("truncated or corrupt: no MCAP end magic after the footer", pos)
                    return
                if op == 0 or op > 0x10:
                    raise self._error(f"corrupt: unknown record opcode 0x{op:02x}", pos)
                if body_at + length > size:
                    fault = pos
                    if op == _OP_CHUNK:
                        fault = yield from self._partial_chunk(f.read(), pos)
                    raise self._error(
                        f"truncated: record 0x{op:02x} starting at byte {pos} needs {length} bytes,"
                        f" the file ends after {size} bytes",
                        fault,
                    )
                if op in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK):
                    body = f.read(length)
                    if op == _OP_CHUNK:
                        yield from self._chunk(body, pos)
                    else:
                        yield from self._records(body, op, pos)
                else:
                    f.seek(length, 1)
                pos = body_at + length

    def _records(self, body: bytes | memoryview, op: int, pos: int) -> Iterator[tuple[int, str, str, bytes, int]]:
        """Handle one top-level schema/channel/message record."""
        try:
            out = self._record(op, _Buf(body))
        except (_Truncated, struct.error) as exc:
            raise self._error(f"corrupt record 0x{op:02x}", pos) from exc
        if out is not None:
            self.count += 1
            yield out

    def _record(self, op: int, buf: _Buf) -> tuple[int, str, str, bytes, int] | None:
        if op == _OP_SCHEMA:
            sid, name = buf.u16(), buf.string()
            self.schemas[sid] = name
            return None
        if op == _OP_CHANNEL:
            cid, sid, topic, _encoding = buf.u16(), buf.u16(), buf.string(), buf.string()
            meta_end = buf.u32() + buf.i
            meta: dict[str, str] = {}
            while buf.i < meta_end:
                k = buf.string()
                meta[k] = buf.string()
            qos: tuple[Qos, ...] = ()
            if meta.get("offered_qos_profiles"):
                try:
                    qos = tuple(parse_qos(meta["offered_qos_profiles"]))
                except (ReaderError, KeyError, ValueError, TypeError):
                    qos = ()  # unparseable QoS metadata: replay falls back to its defaults
            self.channels[cid] = _Channel(cid, topic, self.schemas.get(sid, ""), qos)
            return None
        if op == _OP_MESSAGE:
            cid, _seq, log_time, _pub_time = buf.u16(), buf.u32(), buf.u64(), buf.u64()
            data = bytes(buf.b[buf.i :])
            ch = self.channels.get(cid)
            if ch is None:
                raise _Truncated  # message on an undeclared channel: treat as corrupt
            return cid, ch.topic, ch.type_name, data, log_time
        return None

    def _inner(self, records: bytes | memoryview, base: int) -> tuple[list, int | None, str]:
        """Parse the records inside a chunk: (messages, offset of a fault or None, problem)."""
        out: list[tuple[int, str, str, bytes, int]] = []
        buf = _Buf(records)
        while buf.i < len(records):
            at = buf.i
            try:
                op, length = buf.take(1)[0], buf.u64()
                body = buf.take(length)
                msg = self._record(op, _Buf(body))
            except (_Truncated, struct.error):
                return out, base + at, "record inside chunk cut short or corrupt"
            if msg is not None:
                out.append(msg)
        return out, None, ""

    def _chunk_header(self, buf: _Buf) -> tuple[int, int, str, int]:
        buf.u64(), buf.u64()  # message start/end time
        usize, crc, compression = buf.u64(), buf.u32(), buf.string()
        return usize, crc, compression, buf.u64()

    def _emit(self, msgs: list) -> Iterator[tuple[int, str, str, bytes, int]]:
        msgs.sort(key=lambda m: m[4])  # stable: equal stamps keep file order
        for m in msgs:
            self.count += 1
            yield m

    def _chunk(self, body: bytes, pos: int) -> Iterator[tuple[int, str, str, bytes, int]]:
        buf = _Buf(body)
        try:
            usize, crc, compression, csize = self._chunk_header(buf)
            data_at = buf.i
            compressed = buf.take(csize)
        except (_Truncated, struct.error) as exc:
            raise self._error("corrupt chunk header", pos) from exc
        try:
            records = _decompress(bytes(compressed), compression, usize)
        except (ValueError, RuntimeError, OSError) as exc:
            raise self._error(f"corrupt chunk: cannot decompress ({compression}): {exc}", pos) from exc
        if crc and zlib.crc32(records) != crc:
            raise self._error("corrupt chunk: CRC mismatch", pos)
        msgs, fault, problem = self._inner(records, pos + 9 + data_at)
        yield from self._emit(msgs)
        if fault is not None:
            raise self._error(f"corrupt chunk: {problem}", fault if not compression else pos)

    def _partial_chunk(self, rest: bytes, pos: int) -> Iterator[tuple[int, str, str, bytes, int]]:
        """Salvage the complete messages of a chunk cut off by the end of the file.

        An uncompressed chunk gives every record that arrived whole; a compressed one is decoded as
        far as its stream goes (whole zstd blocks of up to 128 KiB, lz4 frame blocks of 64 KiB)
        and gives the complete records in that. Returns (as the generator's value) the byte offset
        of the first incomplete record, or for a compressed chunk the chunk record's own offset.
        """
        buf = _Buf(rest)
        try:
            _usize, _crc, compression, _csize = self._chunk_header(buf)
        except (_Truncated, struct.error):
            return pos
        if not compression:
            msgs, fault, _ = self._inner(memoryview(rest)[buf.i :], pos + 9 + buf.i)
            yield from self._emit(msgs)
            return pos if fault is None else fault
        records = _decompress_prefix(memoryview(rest)[buf.i :], compression)
        msgs, _fault, _ = self._inner(records, 0)
        yield from self._emit(msgs)
        return pos


def _decompress_prefix(data: bytes | memoryview, compression: str) -> bytes:
    """What a streaming decoder gets out of the start of a compressed chunk (b'' if nothing decodes)."""
    try:
        if compression == "zstd":
            return zstd.ZstdDecompressor().decompress(data)
        if compression == "lz4":
            return LZ4FrameDecompressor().decompress(data)
    except (zstd.ZstdError, RuntimeError, ValueError):
        return b""  # the stream is damaged before its first whole block
    return b""  # an unknown compression: nothing to salvage


def _decompress(data: bytes, compression: str, usize: int) -> bytes:
    if compression == "":
        return data
    out: bytes
    try:
        if compression == "zstd":
            out = zstd.decompress(data)
        elif compression == "lz4":
            out = _lz4_decompress(data)
        else:
            raise ValueError(f"unsupported chunk compression {compression!r}")
    except (zstd.ZstdError, RuntimeError) as exc:
        raise ValueError(str(exc)) from exc
    if len(out) != usize:
        raise ValueError(f"decompressed {len(out)} bytes, header says {usize}")
    return out
