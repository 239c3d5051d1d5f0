"""Write rosbag2 bags: MCAP (default) or sqlite3, from rclpy messages or CDR bytes (imports rclpy).

Writing (:func:`write_bag`, :class:`BagWriter`) goes through ``rosbags`` as a rosbag2 version 9
bag with MCAP storage (``<dir>/<dir>.mcap`` + ``metadata.yaml``), type definitions from the
ROS 2 Jazzy typestore, optional offered QoS profiles per topic. MCAP chunks are zstd-compressed
by default (``compression='zstd'``; also ``'lz4'`` or ``'none'``, see :mod:`.chunks`): this is MCAP's
own chunk compression, invisible to rosbag2 (``metadata.yaml`` keeps ``compression_format: ''``, as
rosbag2's MCAP plugin writes it for ``--storage-preset-profile zstd_fast``), so every MCAP reader opens the
bag and only the chunk records differ from an uncompressed one. The same input gives the same
bytes: no wall-clock time or random ids are written, the compressors are deterministic, and rclpy
message objects are serialized with their CDR padding zeroed (:func:`~.messages.serialize`; rclpy
leaves it uninitialised). Raw bytes are stored exactly as given.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any

from rclpy.qos import QoSProfile
from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter

from splatblox_ros.bag.chunks import check_compression, compressor
from splatblox_ros.bag.messages import serialize, type_name_of
from splatblox_ros.bag.model import BagError, typestore
from splatblox_ros.bag.qos import as_qos

__all__ = ["BagWriter", "write_bag"]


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
        compress = compressor(chunk_compression, level)
        if compress is not None:  # 'none': rosbags' own uncompressed chunks
            self.compression, self.compressor = chunk_compression, compress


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
    on an exception what was written so far is kept (readable with :func:`~.reader.read_bag`'s recovery).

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
        self.compression = check_compression(storage, compression, compression_level)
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
        store = typestore()
        if type_name not in store.fielddefs:
            raise BagError(self.path, f"message type {type_name!r} of {topic} is not in the ROS 2 Jazzy typestore")
        try:
            conn = self._writer.add_connection(
                topic, type_name, typestore=store, offered_qos_profiles=[as_qos(q) for q in qos]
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
