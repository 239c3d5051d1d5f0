"""bagio: writing, reading (MCAP, sqlite3, bare files), determinism, QoS metadata, damaged files."""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, PointCloud2
from std_msgs.msg import String

from splatblox_ros.tools.bagio import (
    BagError,
    BagWriter,
    bag_info,
    deserialize,
    message_class,
    qos_from_rclpy,
    qos_to_rclpy,
    read_bag,
    read_messages,
    serialize,
    type_name_of,
    write_bag,
)

from .conftest import SAMPLE_TOPICS, T0_NS, sample_messages


def _strings(n: int, size: int = 900, t0: int = 1000, dt: int = 10):
    return [("/s", String(data="y" * size + str(i)), t0 + i * dt) for i in range(n)]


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


def test_same_input_same_bytes(tmp_path: Path):
    items = sample_messages(duration_s=0.5)
    for d in ("one", "two"):
        (tmp_path / d).mkdir()
        write_bag(tmp_path / d / "bag", items, qos={"/chatter": [QoSProfile(depth=3)]})
    for name in ("bag.mcap", "metadata.yaml"):
        assert (tmp_path / "one" / "bag" / name).read_bytes() == (tmp_path / "two" / "bag" / name).read_bytes()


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


@pytest.mark.parametrize("fraction", [0.1, 0.37, 0.5, 0.8, 0.999])
def test_truncated_mcap_yields_messages_before_the_cut_then_names_file_and_offset(tmp_path: Path, fraction: float):
    items = _strings(3000)  # ~3 MB: several 1 MiB chunks
    write_bag(tmp_path / "full", items)
    size = (tmp_path / "full" / "full.mcap").stat().st_size
    cut = int(size * fraction)
    broken = _cut(tmp_path / "full", tmp_path / "cut", cut)
    got, err = _read_until_error(broken)
    assert err is not None
    assert str(broken / "full.mcap") in str(err) and "byte offset" in str(err) and "message index" in str(err)
    assert err.index == len(got) and 0 < err.offset <= cut
    # everything yielded is exactly the original prefix, and little is lost (at most one ~1 KB message per cut)
    assert [m.data for m in got] == [serialize(m) for _t, m, _s in items[: len(got)]]
    assert len(got) >= (cut - 2000) // 1000 - 1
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
    write_bag(tmp_path / "full", items)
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


def test_not_a_bag(tmp_path: Path):
    (tmp_path / "junk.mcap").write_bytes(b"hello world, not mcap")
    with pytest.raises(BagError, match="bad magic"):
        list(read_bag(tmp_path / "junk.mcap"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="not a bag"):
        bag_info(tmp_path / "empty")


def test_aborted_writer_keeps_the_flushed_chunks(tmp_path: Path):
    """A recorder that dies (no close) leaves no footer and no metadata.yaml; the flushed chunks stay readable."""
    items = _strings(3000)
    w = BagWriter(tmp_path / "killed")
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
    from splatblox_ros.tools.replay import Progress  # noqa: PLC0415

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
