"""bagio: writing, reading (MCAP, sqlite3, bare files), determinism, QoS metadata, damaged files."""

from __future__ import annotations

import io
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap import records as mcap_records
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.reader import read_ros2_messages
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import Image, PointCloud2
from std_msgs.msg import String

from splatblox_ros.bag.messages import deserialize, message_class, read_messages, serialize, type_name_of
from splatblox_ros.bag.model import BagError
from splatblox_ros.bag.qos import qos_from_rclpy, qos_to_rclpy
from splatblox_ros.bag.reader import bag_info, read_bag
from splatblox_ros.bag.writer import BagWriter, write_bag
from splatblox_ros.tools.replay import Progress

from .conftest import RELIABLE as RELIABLE_10
from .conftest import SAMPLE_TOPICS, T0_NS, sample_messages

COMPRESSIONS = ("none", "zstd", "lz4")


def _strings(n: int, size: int = 900, t0: int = 1000, dt: int = 10):
    return [("/s", String(data="y" * size + str(i)), t0 + i * dt) for i in range(n)]


def _hex_strings(n: int, size: int = 900, seed: int = 0, t0: int = 1000, dt: int = 10):
    """Strings of random hex digits: zstd halves them, lz4 hardly shrinks them (unlike ``_strings``)."""
    rng = np.random.default_rng(seed)
    return [("/s", String(data=rng.bytes(size // 2).hex()), t0 + i * dt) for i in range(n)]


@dataclass(frozen=True)
class _ChunkAt:
    """A chunk record of an MCAP file: where it lies, its compressed stream and its messages."""

    pos: int  # offset of the record (its opcode byte)
    end: int  # offset just past the record
    data_at: int  # offset of the compressed stream
    compressed_size: int
    uncompressed_size: int
    compression: str
    n_messages: int


def _chunks(data: bytes) -> list[_ChunkAt]:
    """The chunk records of an MCAP file, decoded with the mcap library (not bagio)."""
    out = []
    for pos, op in _top_level_records(data):
        if op != 0x06:
            continue
        length = int.from_bytes(data[pos + 1 : pos + 9], "little")
        at = pos + 9 + 8 + 8  # past the start/end times
        usize = int.from_bytes(data[at : at + 8], "little")
        at += 8 + 4  # past the uncompressed size and the CRC
        name_len = int.from_bytes(data[at : at + 4], "little")
        compression = data[at + 4 : at + 4 + name_len].decode()
        at += 4 + name_len
        csize = int.from_bytes(data[at : at + 8], "little")
        chunk = mcap_records.Chunk(
            compression=compression,
            data=data[at + 8 : at + 8 + csize],
            message_end_time=0,
            message_start_time=0,
            uncompressed_crc=0,
            uncompressed_size=usize,
        )
        n = sum(isinstance(r, mcap_records.Message) for r in breakup_chunk(chunk))
        out.append(_ChunkAt(pos, pos + 9 + length, at + 8, csize, usize, compression, n))
    return out


def _cut(src: Path, dst_dir: Path, nbytes: int, keep_metadata: bool = True) -> Path:
    """Copy the bag with its .mcap cut to ``nbytes`` (a copy cut short / a recorder killed mid-write)."""
    dst_dir.mkdir()
    mcap = next(src.glob("*.mcap"))
    (dst_dir / mcap.name).write_bytes(mcap.read_bytes()[:nbytes])
    if keep_metadata:
        shutil.copy(src / "metadata.yaml", dst_dir / "metadata.yaml")
    return dst_dir


def _read_until_error(path: Path) -> tuple[list, BagError | None]:
    got, err = [], None
    try:
        for m in read_bag(path):
            got.append(m)
    except BagError as e:
        err = e
    return got, err


def test_write_read_round_trip_types_order_and_qos(sample_bag: Path):
    items = sample_messages()
    got = list(read_bag(sample_bag))
    assert [(m.topic, m.type_name, m.data, m.stamp_ns) for m in got] == [(t, ty, d, s) for t, d, s, ty in items]
    info = bag_info(sample_bag)
    assert info.storage == "mcap" and info.broken is None
    assert info.message_count == len(items)
    assert info.start_ns == items[0][2] and info.end_ns == items[-1][2]
    assert {t: i.type_name for t, i in info.topics.items()} == {t: ty for t, (_hz, ty) in SAMPLE_TOPICS.items()}
    assert all(i.qos[0].reliability.name == "RELIABLE" and i.qos[0].depth == 10 for i in info.topics.values())
    # payloads deserialize into the recorded classes (the odometry was serialized by rosbags, not rclpy)
    msgs = {t: m for t, m, _ in read_messages(sample_bag)}
    assert isinstance(msgs["/ouster/points"], PointCloud2) and msgs["/ouster/points"].height == 16
    assert isinstance(msgs["/camera/image_raw"], Image) and msgs["/camera/image_raw"].encoding == "rgb8"
    assert msgs["/lio_sam/mapping/odometry"].child_frame_id == "os_sensor"


def test_read_filters_topics_and_time_window(sample_bag: Path):
    got = list(read_bag(sample_bag, topics=["/chatter"], start_ns=T0_NS + 250_000_000, stop_ns=T0_NS + 750_000_000))
    stamps = [m.stamp_ns for m in got]
    assert {m.topic for m in got} == {"/chatter"}
    assert stamps == sorted(stamps) and len(stamps) == 10
    assert all(T0_NS + 250_000_000 <= s < T0_NS + 750_000_000 for s in stamps)


def test_log_time_order_even_when_written_out_of_order(tmp_path: Path):
    items = [("/a", String(data=str(i)), s) for i, s in enumerate([50, 10, 30, 20, 40])]
    write_bag(tmp_path / "b", items)
    assert [m.stamp_ns for m in read_bag(tmp_path / "b")] == [10, 20, 30, 40, 50]


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_same_input_same_bytes(tmp_path: Path, compression: str):
    items = sample_messages(duration_s=0.5)
    for d in ("one", "two"):
        (tmp_path / d).mkdir()
        write_bag(tmp_path / d / "bag", items, qos={"/chatter": [QoSProfile(depth=3)]}, compression=compression)
    for name in ("bag.mcap", "metadata.yaml"):
        assert (tmp_path / "one" / "bag" / name).read_bytes() == (tmp_path / "two" / "bag" / name).read_bytes()
    assert {c.compression for c in _chunks((tmp_path / "one" / "bag" / "bag.mcap").read_bytes())} == {
        "" if compression == "none" else compression
    }


def _comparable(record: object) -> tuple:
    """An MCAP record as (type, fields), with the fields that depend on compressed sizes/offsets left out."""
    if isinstance(record, mcap_records.Chunk):
        raw = [(type(r).__name__, asdict(r)) for r in breakup_chunk(record)]
        return ("Chunk", record.message_start_time, record.message_end_time, record.uncompressed_size, raw)
    if isinstance(record, mcap_records.ChunkIndex):
        return ("ChunkIndex", record.message_start_time, record.message_end_time, record.uncompressed_size,
                record.message_index_length)  # fmt: skip
    if isinstance(record, mcap_records.MetadataIndex):
        return ("MetadataIndex", record.name, record.length)
    if isinstance(record, mcap_records.SummaryOffset | mcap_records.Footer):
        return (type(record).__name__,)
    return type(record).__name__, asdict(record)


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_chunk_compression_changes_only_the_chunk_encoding(tmp_path: Path, compression: str):
    """Same metadata.yaml byte for byte, same records; only chunk streams, their sizes and offsets differ."""
    items = sample_messages(duration_s=2.0)  # ~1.2 MB: two chunks
    for c in ("none", compression):
        (tmp_path / c).mkdir()
        write_bag(tmp_path / c / "bag", items, qos={t: [QoSProfile(depth=5)] for t in SAMPLE_TOPICS}, compression=c)
    plain, packed = (tmp_path / c / "bag" for c in ("none", compression))
    assert (plain / "metadata.yaml").read_bytes() == (packed / "metadata.yaml").read_bytes()
    records = {}
    for c in ("none", compression):
        with (tmp_path / c / "bag" / "bag.mcap").open("rb") as f:
            records[c] = list(StreamReader(f, emit_chunks=True).records)
    assert [_comparable(r) for r in records["none"]] == [_comparable(r) for r in records[compression]]
    chunks = [r for r in records[compression] if isinstance(r, mcap_records.Chunk)]
    assert len(chunks) >= 2 and {r.compression for r in chunks} == {compression}
    assert {r.compression for r in records["none"] if isinstance(r, mcap_records.Chunk)} == {""}
    assert (packed / "bag.mcap").stat().st_size < (plain / "bag.mcap").stat().st_size


def _check_decoded(topic: str, ros_msg: object, data: bytes) -> None:
    """A message decoded by mcap_ros2 agrees with rclpy's decoding of the same bytes."""
    ref = deserialize(data, SAMPLE_TOPICS[topic][1])
    if hasattr(ref, "header"):
        assert ros_msg.header.frame_id == ref.header.frame_id
        assert (ros_msg.header.stamp.sec, ros_msg.header.stamp.nanosec) == (
            ref.header.stamp.sec,
            ref.header.stamp.nanosec,
        )
    if isinstance(ref, PointCloud2 | Image):
        assert (ros_msg.height, ros_msg.width) == (ref.height, ref.width)
        assert bytes(ros_msg.data) == bytes(ref.data)
    elif topic == "/camera/camera_info":
        assert list(ros_msg.k) == list(ref.k) and ros_msg.distortion_model == ref.distortion_model
    elif topic == "/lio_sam/mapping/odometry":
        assert ros_msg.child_frame_id == ref.child_frame_id
        assert ros_msg.pose.pose.position.x == ref.pose.pose.position.x
    else:
        assert ros_msg.data == ref.data


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_rosbags_mcap_and_bagio_read_the_same_bag(tmp_path: Path, compression: str):
    """rosbags' Reader, the mcap library (raw and mcap_ros2-decoded) and bagio agree on every message."""
    items = sample_messages()
    bag = write_bag(tmp_path / "b", items, qos={t: [RELIABLE_10] for t in SAMPLE_TOPICS}, compression=compression)
    expected = [(t, ty, d, s) for t, d, s, ty in items]
    store = get_typestore(Stores.ROS2_JAZZY)
    assert [tuple(m) for m in read_bag(bag)] == expected
    # rosbags: payloads, definitions as rosbag2 stores them (ros2msg text + RIHS01 hash), QoS
    with Reader(bag) as reader:
        got = [(c.topic, c.msgtype, bytes(raw), t) for c, t, raw in reader.messages()]
        for c in reader.connections:
            assert c.msgdef.format == MessageDefinitionFormat.MSG
            assert c.msgdef.data == store.generate_msgdef(c.msgtype, ros_version=2)[0]
            assert c.digest == store.hash_rihs01(c.msgtype)
            assert c.ext.offered_qos_profiles[0].depth == 10
    assert got == expected
    # mcap: the same payloads, schemas and channels, the chunks in the compression asked for
    with (bag / "b.mcap").open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        got = [(ch.topic, sc.name, m.data, m.log_time) for sc, ch, m in reader.iter_messages(log_time_order=True)]
    assert got == expected
    assert {ci.compression for ci in summary.chunk_indexes} == {"" if compression == "none" else compression}
    assert {sc.name: (sc.encoding, sc.data.decode()) for sc in summary.schemas.values()} == {
        ty: ("ros2msg", store.generate_msgdef(ty, ros_version=2)[0]) for _hz, ty in SAMPLE_TOPICS.values()
    }
    assert all(
        ch.message_encoding == "cdr" and "offered_qos_profiles" in ch.metadata for ch in summary.channels.values()
    )
    assert summary.statistics.message_count == len(items)
    # mcap_ros2 decodes every message from the schema text alone
    decoded = list(read_ros2_messages(bag / "b.mcap"))
    assert [(m.channel.topic, m.log_time_ns) for m in decoded] == [(t, s) for t, _ty, _d, s in expected]
    for m, (topic, _ty, data, _s) in zip(decoded, expected, strict=True):
        _check_decoded(topic, m.ros_msg, data)
    # metadata.yaml: rosbag2 version 9, MCAP, chunk compression invisible to rosbag2
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["version"], meta["storage_identifier"], meta["relative_file_paths"]) == (9, "mcap", ["b.mcap"])
    assert (meta["compression_format"], meta["compression_mode"]) == ("", "")
    assert meta["message_count"] == len(items)
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts == {t: sum(1 for x in items if x[0] == t) for t in SAMPLE_TOPICS}
    hashes = {t["topic_metadata"]["type"]: t["topic_metadata"]["type_description_hash"]
              for t in meta["topics_with_message_count"]}  # fmt: skip
    assert hashes == {ty: store.hash_rihs01(ty) for _hz, ty in SAMPLE_TOPICS.values()}


def test_compression_arguments(tmp_path: Path):
    rng = np.random.default_rng(1)
    words = np.array(["tree", "bush", "grass", "rock", "log", "mud", "path", "leaf"])
    items = [("/s", String(data=" ".join(rng.choice(words, 200))), 1000 + i) for i in range(400)]  # text: levels matter
    sizes = {}
    for level in (1, 19):
        path = write_bag(tmp_path / f"l{level}", items, compression="zstd", compression_level=level)
        assert [m.data for m in read_bag(path)] == [serialize(m) for _t, m, _s in items]
        sizes[level] = (path / f"l{level}.mcap").stat().st_size
    assert sizes[19] < sizes[1]
    w = BagWriter(tmp_path / "default")
    w.close()
    assert w.compression == "zstd"
    assert BagWriter(tmp_path / "db", storage="sqlite3").compression == "none"
    with pytest.raises(ValueError, match="compression must be one of"):
        write_bag(tmp_path / "x1", items, compression="gzip")
    with pytest.raises(ValueError, match="storage 'sqlite3' takes 'none'"):
        write_bag(tmp_path / "x2", items, storage="sqlite3", compression="zstd")
    with pytest.raises(ValueError, match=r"compression_level for zstd must be an int in \[1, 22\]"):
        write_bag(tmp_path / "x3", items, compression="zstd", compression_level=23)
    with pytest.raises(ValueError, match=r"compression_level for lz4 must be an int in \[0, 16\]"):
        BagWriter(tmp_path / "x4", compression="lz4", compression_level=-1)
    with pytest.raises(ValueError, match="compression_level needs"):
        BagWriter(tmp_path / "x5", compression="none", compression_level=3)
    assert not any((tmp_path / f"x{i}").exists() for i in range(1, 6))  # refused before creating anything


def test_sqlite3_bag_and_bare_storage_files(tmp_path: Path):
    items = _strings(50, size=10)
    write_bag(tmp_path / "db", items, storage="sqlite3")
    write_bag(tmp_path / "mc", items)
    expected = [(t, m.data, s) for t, m, s in items]
    for path in (tmp_path / "db", tmp_path / "db" / "db.db3", tmp_path / "mc" / "mc.mcap"):
        assert [(t, m.data, s) for t, m, s in read_messages(path)] == expected, path
    assert bag_info(tmp_path / "db").storage == "sqlite3"
    # a bag folder without metadata.yaml (recorder killed before closing) is read from its one storage file
    (tmp_path / "mc" / "metadata.yaml").unlink()
    assert len(list(read_bag(tmp_path / "mc"))) == 50


def test_qos_conversion_round_trip():
    p = QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    back = qos_to_rclpy(qos_from_rclpy(p))
    assert (back.depth, back.reliability, back.durability) == (7, p.reliability, p.durability)


def test_types_and_writer_errors(tmp_path: Path):
    assert type_name_of(PointCloud2()) == "sensor_msgs/msg/PointCloud2" == type_name_of(PointCloud2)
    assert message_class("sensor_msgs/Image") is Image
    assert deserialize(serialize(String(data="hi")), "std_msgs/msg/String").data == "hi"
    with pytest.raises(TypeError, match="not_a_pkg"):
        message_class("not_a_pkg/msg/X")
    with pytest.raises(TypeError, match="pkg/msg/Name"):
        message_class("nonsense")
    with pytest.raises(BagError, match="type name"):
        write_bag(tmp_path / "raw", [("/r", b"\0\1\0\0", 1)])
    write_bag(tmp_path / "x", _strings(1))
    with pytest.raises(BagError, match="exists already"):
        write_bag(tmp_path / "x", _strings(1))
    with BagWriter(tmp_path / "y") as w:
        w.write("/s", String(data="a"), 1)
        with pytest.raises(BagError, match="has type std_msgs/msg/String"):
            w.write("/s", Image(), 2)
    with pytest.raises(BagError, match="no such bag"):
        list(read_bag(tmp_path / "missing"))


@pytest.mark.parametrize("compression", COMPRESSIONS)
@pytest.mark.parametrize("fraction", [0.1, 0.37, 0.5, 0.8, 0.999])
def test_truncated_mcap_yields_messages_before_the_cut_then_names_file_and_offset(
    tmp_path: Path, fraction: float, compression: str
):
    items = _strings(3000) if compression == "none" else _hex_strings(3000)  # ~3 MB: several 1 MiB chunks
    write_bag(tmp_path / "full", items, compression=compression)
    size = (tmp_path / "full" / "full.mcap").stat().st_size
    cut = int(size * fraction)
    broken = _cut(tmp_path / "full", tmp_path / "cut", cut)
    got, err = _read_until_error(broken)
    assert err is not None
    assert str(broken / "full.mcap") in str(err) and "byte offset" in str(err) and "message index" in str(err)
    assert err.index == len(got) and 0 < err.offset <= cut
    # everything yielded is exactly the original prefix, and little is lost (at most one ~1 KB message per cut)
    assert [m.data for m in got] == [serialize(m) for _t, m, _s in items[: len(got)]]
    chunks = _chunks((tmp_path / "full" / "full.mcap").read_bytes())
    assert len(chunks) >= 3
    if compression == "none":
        assert len(got) >= (cut - 2000) // 1000 - 1
    else:  # at least every chunk that ended before the cut (the cut chunk: see the test below)
        assert len(got) >= sum(c.n_messages for c in chunks if c.end <= cut)
    info = bag_info(broken)
    assert info.broken is not None and info.message_count == len(got)
    assert info.topics["/s"].type_name == "std_msgs/msg/String"


def test_cut_inside_the_footer_and_without_metadata(tmp_path: Path):
    write_bag(tmp_path / "full", _strings(200, size=50))
    size = (tmp_path / "full" / "full.mcap").stat().st_size
    broken = _cut(tmp_path / "full", tmp_path / "cut", size - 20, keep_metadata=False)
    got, err = _read_until_error(broken)
    assert len(got) == 200  # all messages survive, only the summary section is damaged
    assert err is not None and err.index == 200


def _top_level_records(data: bytes) -> list[tuple[int, int]]:
    """(offset, opcode) of the top-level MCAP records up to the footer."""
    pos, out = 8, []
    while data[pos] != 0x02:
        out.append((pos, data[pos]))
        pos += 9 + int.from_bytes(data[pos + 1 : pos + 9], "little")
    return out


def test_corrupt_chunk_stops_with_offset_after_the_good_chunks(tmp_path: Path):
    items = _strings(3000)
    write_bag(tmp_path / "full", items, compression="none")  # the records lie in the file as written
    data = bytearray((tmp_path / "full" / "full.mcap").read_bytes())
    chunks = [pos for pos, op in _top_level_records(bytes(data)) if op == 0x06]
    assert len(chunks) >= 3
    # garble the length of a message record inside the second chunk (its records start 9 + 8*3 + 4 + 4 + 8 bytes in)
    first_record = chunks[1] + 9 + 8 + 8 + 8 + 4 + 4 + 8
    assert data[first_record] == 0x05
    data[first_record + 1 : first_record + 9] = (2**40).to_bytes(8, "little")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "bad.mcap").write_bytes(bytes(data))
    got, err = _read_until_error(bad / "bad.mcap")
    assert err is not None and "bad.mcap" in str(err) and err.index == len(got)
    assert err.offset == first_record and "byte offset" in str(err)
    # every message of the first chunk came out, in order, and nothing after the damage
    assert 0 < len(got) < 3000
    assert [m.data for m in got] == [serialize(m) for _t, m, _s in items[: len(got)]]


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
@pytest.mark.parametrize("into", [0.0, 0.3, 0.7, 0.999])
def test_truncated_compressed_chunk_gives_its_whole_blocks(tmp_path: Path, compression: str, into: float):
    """A cut inside a compressed chunk: the messages of the blocks that arrived whole come out too."""
    items = _hex_strings(3000)
    write_bag(tmp_path / "full", items, compression=compression)
    data = (tmp_path / "full" / "full.mcap").read_bytes()
    chunks = _chunks(data)
    assert len(chunks) >= 3 and all(c.compression == compression for c in chunks)
    c = chunks[1]
    cut = c.data_at + int(into * c.compressed_size)
    broken = _cut(tmp_path / "full", tmp_path / "cut", cut)
    got, err = _read_until_error(broken)
    assert err is not None and err.offset == c.pos and err.index == len(got)
    assert [m.data for m in got] == [serialize(m) for _t, m, _s in items[: len(got)]]
    before = chunks[0].n_messages
    if into == 0.0:
        assert len(got) == before  # nothing of the cut chunk's stream arrived
        return
    # the streams are uniform (random hex), so the decodable prefix is about ``into`` of the chunk; a
    # decoder gives whole blocks (zstd up to 128 KiB, lz4 64 KiB), another 64 KiB of slack for unevenness
    record = c.uncompressed_size / c.n_messages
    floor = before + int((into * c.uncompressed_size - 192 * 1024) / record)
    assert before + c.n_messages > len(got) >= max(floor, before)
    if into >= 0.3:
        assert len(got) > before + 50  # the partial chunk did contribute


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_damaged_compressed_chunk_is_detected_by_every_reader(tmp_path: Path, compression: str):
    """One flipped byte in a compressed stream: an error at that chunk, never silently wrong payloads."""
    items = _hex_strings(3000)
    write_bag(tmp_path / "full", items, compression=compression)
    data = bytearray((tmp_path / "full" / "full.mcap").read_bytes())
    chunks = _chunks(bytes(data))
    c = chunks[1]
    data[c.data_at + c.compressed_size // 2] ^= 0x5A
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "bad.mcap").write_bytes(bytes(data))
    got, err = _read_until_error(bad / "bad.mcap")
    assert err is not None and err.offset == c.pos and err.index == len(got) == chunks[0].n_messages
    assert [m.data for m in got] == [serialize(m) for _t, m, _s in items[: len(got)]]
    # the libraries fail too (the stream's own checksum), instead of returning altered bytes
    expected = [serialize(m) for _t, m, _s in items]
    with pytest.raises(Exception, match=r"(?i)checksum|corrupt"), Reader(bad / "bad.mcap") as reader:
        for i, (_conn, _t, raw) in enumerate(reader.messages()):
            assert bytes(raw) == expected[i]
    with pytest.raises(Exception, match=r"(?i)checksum|corrupt"), (bad / "bad.mcap").open("rb") as f:
        for i, (_s, _c, message) in enumerate(make_reader(f).iter_messages()):
            assert message.data == expected[i]


def test_not_a_bag(tmp_path: Path):
    (tmp_path / "junk.mcap").write_bytes(b"hello world, not mcap")
    with pytest.raises(BagError, match="bad magic"):
        list(read_bag(tmp_path / "junk.mcap"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="not a bag"):
        bag_info(tmp_path / "empty")


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_aborted_writer_keeps_the_flushed_chunks(tmp_path: Path, compression: str):
    """A recorder that dies (no close) leaves no footer and no metadata.yaml; the flushed chunks stay readable."""
    items = _strings(3000)
    w = BagWriter(tmp_path / "killed", compression=compression)
    for topic, msg, stamp in items:
        w.write(topic, msg, stamp)
    w.abort()
    assert not (tmp_path / "killed" / "metadata.yaml").exists()
    got, err = _read_until_error(tmp_path / "killed")
    assert err is not None and "without the MCAP footer" in str(err)
    assert 1000 < len(got) < 3000  # whole 1 MiB chunks survive, the pending one in memory is lost
    assert [m.data for m in got] == [serialize(m) for _t, m, _s in items[: len(got)]]


def test_truncated_sqlite3_bag_fails_clearly(tmp_path: Path):
    write_bag(tmp_path / "full", _strings(3000), storage="sqlite3")
    (tmp_path / "cut").mkdir()
    data = (tmp_path / "full" / "full.db3").read_bytes()
    (tmp_path / "cut" / "full.db3").write_bytes(data[: len(data) // 2])
    shutil.copy(tmp_path / "full" / "metadata.yaml", tmp_path / "cut")
    with pytest.raises(BagError, match="cut.*malformed"):
        list(read_bag(tmp_path / "cut"))


class _FakeTty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_line_redraws_on_a_tty_and_prints_lines_otherwise():
    tty, pipe = _FakeTty(), io.StringIO()
    for stream in (tty, pipe):
        p = Progress(stream, "replay", 10.0, interval_s=0.01)
        for _ in range(4):
            p.count("/a")
        p.count("/b")
        p.draw(5.0)
        p.finish("done")
    # TTY: the line is redrawn in place (carriage return + clear), a newline only before the summary
    assert tty.getvalue().startswith("\r\x1b[K[replay]") and tty.getvalue().endswith("\n[replay] done\n")
    assert tty.getvalue().count("\n") == 2
    line = pipe.getvalue().splitlines()[0]
    assert "5.0/10.0 s" in line and "( 50.0%)" in line and "5 msgs" in line and "/a " in line and "/b " in line
    assert pipe.getvalue().splitlines()[1] == "[replay] done"
