"""Read a damaged MCAP file up to its fault: a small record scanner written from https://mcap.dev/spec.

An MCAP file that ``rosbags`` refuses to open (a recording that was killed, a copy cut short, a
missing footer or ``metadata.yaml``) is read by :class:`McapScan` instead: it yields every message up
to the fault, including the complete messages inside a chunk cut short (for a compressed chunk:
those in the compressed blocks that arrived whole, zstd 128 KiB, lz4 64 KiB of messages), and then
raises :class:`~.model.BagError` naming the file, the byte offset and the message index where the
file broke. What the libraries do on such a file (checked with rosbags 0.11.9 and mcap 1.6.0):
``rosbags`` refuses to open it at all ("File end magic is invalid"), ``mcap``'s seeking reader
misreads the tail as a record of absurd length, and its stream reader stops with ``EndOfFile``
losing the whole partial chunk. No rclpy.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from rosbags.interfaces import Qos
from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.metadata import parse_qos

from splatblox_ros.bag.chunks import decompress, decompress_prefix
from splatblox_ros.bag.model import BagError, BagInfo, BagMessage, TopicInfo

__all__ = ["MCAP_MAGIC", "McapScan", "locate_fault", "recover", "scan_info"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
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


class McapScan:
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
            records = decompress(bytes(compressed), compression, usize)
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
        records = decompress_prefix(memoryview(rest)[buf.i :], compression)
        msgs, _fault, _ = self._inner(records, 0)
        yield from self._emit(msgs)
        return pos


def scan_info(file: Path) -> BagInfo:
    """:func:`~.reader.bag_info` of a damaged MCAP file: what is readable, ``broken`` holding the fault."""
    scan = McapScan(file)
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
    return BagInfo(file, "mcap", topics, n, first or 0, last or 0, broken)


def recover(file: Path, wanted: set[str] | None, start_ns: int | None, stop_ns: int | None) -> Iterator[BagMessage]:
    """The messages of a damaged MCAP file up to its fault (then :class:`~.model.BagError`), filtered
    to the topics ``wanted`` (None: all) and log times in ``[start_ns, stop_ns)``."""
    scan = McapScan(file)
    lo = -(2**63) if start_ns is None else start_ns
    hi = 2**63 if stop_ns is None else stop_ns
    for _cid, topic, type_name, data, stamp in scan.messages():
        if (wanted is None or topic in wanted) and lo <= stamp < hi:
            yield BagMessage(topic, type_name, data, stamp)


def locate_fault(file: Path) -> int | None:
    """Byte offset of the first damaged record of an MCAP file (None if the scan finds none)."""
    try:
        for _ in McapScan(file).messages():
            pass
    except BagError as err:
        return err.offset
    return None
