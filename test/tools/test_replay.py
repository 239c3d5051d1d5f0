"""splatblox-replay / splatblox-record behaviour over real rclpy (loopback DDS, isolated domain)."""

from __future__ import annotations

import shutil
import signal
import threading
import time
from collections import defaultdict
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from splatblox_ros.bag.messages import message_class
from splatblox_ros.bag.qos import playback_qos, qos_from_rclpy
from splatblox_ros.bag.reader import bag_info, read_bag
from splatblox_ros.bag.writer import write_bag
from splatblox_ros.tools import record as record_tool
from splatblox_ros.tools import replay as replay_tool
from splatblox_ros.tools.record import Recording, RecordOptions, build_parser, record
from splatblox_ros.tools.replay import ReplayOptions, parse_remap, replay

from .conftest import RELIABLE, SAMPLE_TOPICS, T0_NS, run_tool, start_tool

pytestmark = pytest.mark.ros

TICK_HZ = 20.0


@pytest.fixture
def ctx():
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture
def tick_bag(tmp_path: Path) -> Path:
    """/tick: 21 std_msgs/String at 20 Hz over exactly 1 s, offered reliable."""
    path = tmp_path / "tick"
    items = [("/tick", String(data=f"tick {i}"), T0_NS + int(i * 1e9 / TICK_HZ)) for i in range(21)]
    write_bag(path, items, qos={"/tick": [RELIABLE]})
    return path


class Collector:
    """Raw subscriptions on a spinning thread; keeps (wall time, bytes) per topic and the last /clock."""

    def __init__(self, context, topics: dict[str, str], use_sim_time: bool = False):
        self.node = rclpy.create_node(
            "collector",
            context=context,
            parameter_overrides=[Parameter("use_sim_time", value=True)] if use_sim_time else [],
        )
        self.got: dict[str, list[tuple[float, bytes]]] = defaultdict(list)
        self.clock: list[int] = []
        self.clock_at_msg: list[tuple[int, int]] = []  # (last /clock ns, node clock ns) when a message arrived
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self._subs = [
            self.node.create_subscription(message_class(ty), t, lambda d, t=t: self._on(t, d), qos, raw=True)
            for t, ty in topics.items()
        ]
        self._subs.append(
            self.node.create_subscription(
                Clock, "/clock", self._on_clock, QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
            )
        )
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.01)

    def _on(self, topic: str, data: bytes):
        self.got[topic].append((time.monotonic(), data))
        self.clock_at_msg.append((self.clock[-1] if self.clock else -1, self.node.get_clock().now().nanoseconds))

    def _on_clock(self, msg: Clock):
        self.clock.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def wait_for(self, counts: dict[str, int], timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and any(len(self.got[t]) < n for t, n in counts.items()):
            time.sleep(0.02)

    def close(self):
        self._stop.set()
        self._thread.join(timeout=5)
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()


def test_topics_filter_and_remap(ctx, sample_bag: Path):
    c = Collector(ctx, {"/talk": "std_msgs/msg/String", "/chatter": "std_msgs/msg/String",
                        "/ouster/points": "sensor_msgs/msg/PointCloud2", "/camera/image_raw": "sensor_msgs/msg/Image"})  # fmt: skip
    try:
        opts = ReplayOptions(
            topics=("/chatter", "ouster/points"),
            remaps={"/chatter": "/talk"},
            rate=4.0,
            wait_subscribers_s=10,
            progress=False,
        )
        stats = replay(sample_bag, opts, context=ctx)
        c.wait_for({"/talk": 20, "/ouster/points": 10}, timeout=5)
        time.sleep(0.2)
    finally:
        c.close()
    assert stats.error is None and stats.published == {"/chatter": 20, "/ouster/points": 10}
    expected = {t: [m.data for m in read_bag(sample_bag, topics=[t])] for t in ("/chatter", "/ouster/points")}
    assert [d for _, d in c.got["/talk"]] == expected["/chatter"]
    assert [d for _, d in c.got["/ouster/points"]] == expected["/ouster/points"]
    assert not c.got["/chatter"] and not c.got["/camera/image_raw"]


def test_rate_scales_the_timing(ctx, tick_bag: Path):
    spans = {}
    for rate in (0.5, 3.0):
        c = Collector(ctx, {"/tick": "std_msgs/msg/String"})
        try:
            stats = replay(tick_bag, ReplayOptions(rate=rate, wait_subscribers_s=10, progress=False), context=ctx)
            c.wait_for({"/tick": 21})
        finally:
            c.close()
        times = [t for t, _ in c.got["/tick"]]
        assert len(times) == 21 and stats.published == {"/tick": 21}
        spans[rate] = times[-1] - times[0]
        # every message on schedule: arrival offsets follow bag offsets / rate (shared CPU: generous tolerance)
        for i, t in enumerate(times):
            assert abs((t - times[0]) - i / TICK_HZ / rate) < 0.1 + 0.05 / rate, (rate, i)
    assert spans[0.5] == pytest.approx(2.0, abs=0.15)
    assert spans[3.0] == pytest.approx(1.0 / 3.0, abs=0.1)


def test_clock_publishes_bag_time_for_use_sim_time(ctx, tick_bag: Path):
    c = Collector(ctx, {"/tick": "std_msgs/msg/String"}, use_sim_time=True)
    try:
        replay(tick_bag, ReplayOptions(clock_hz=50.0, wait_subscribers_s=10, progress=False), context=ctx)
        c.wait_for({"/tick": 21})
        time.sleep(0.1)
    finally:
        c.close()
    end = T0_NS + 1_000_000_000
    assert len(c.clock) >= 25  # ~50 Hz over 1 s (best effort: a few may drop)
    assert all(T0_NS <= t <= end + 50_000_000 for t in c.clock)
    assert c.clock == sorted(c.clock)
    # when each tick arrived, /clock (and the node's sim-time clock) was within a clock period of its stamp
    stamps = [m.stamp_ns for m in read_bag(tick_bag)]
    # (the first tick and its /clock go out together and the executor may take either first; later, a
    # loaded CPU can delay a tick's callback past the next 20 ms clock tick, hence the slack)
    for (clock_ns, node_ns), stamp in list(zip(c.clock_at_msg, stamps))[1:]:
        assert stamp - 100_000_000 <= clock_ns <= stamp + 60_000_000
        assert stamp - 100_000_000 <= node_ns <= stamp + 60_000_000


def test_start_duration_and_loop(ctx, tick_bag: Path):
    stats = replay(tick_bag, ReplayOptions(start_s=0.25, duration_s=0.5, rate=10.0, progress=False), context=ctx)
    assert stats.published == {"/tick": 10}  # ticks at 0.25, 0.30, ..., 0.70 s
    stop = threading.Event()
    timer = threading.Timer(0.5, stop.set)
    timer.start()
    stats = replay(tick_bag, ReplayOptions(loop=True, rate=5.0, progress=False), context=ctx, stop=stop)
    timer.cancel()
    assert stats.passes >= 2
    assert 21 * (stats.passes - 1) < stats.published["/tick"] <= 21 * stats.passes


def test_qos_follows_the_recording():
    be = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)

    assert playback_qos([qos_from_rclpy(RELIABLE)], 100).reliability == ReliabilityPolicy.RELIABLE
    assert playback_qos([qos_from_rclpy(RELIABLE), qos_from_rclpy(be)], 1).reliability == ReliabilityPolicy.BEST_EFFORT
    assert playback_qos([qos_from_rclpy(be)], 1).depth == 5 and playback_qos([], 100).depth == 100
    assert parse_remap("a:=/b") == ("/a", "/b")
    with pytest.raises(ValueError, match="from:=/to"):
        parse_remap("/a/b")
    with pytest.raises(ValueError, match="rate"):
        ReplayOptions(rate=0.0)
    with pytest.raises(ValueError, match="duration_s"):
        RecordOptions(topics=("/a",), duration_s=-1.0)


def test_record_stops_after_duration_and_reports_missing_topics(ctx, tmp_path: Path):
    t0 = time.monotonic()
    stats = record(tmp_path / "empty", RecordOptions(topics=("/nobody",), duration_s=0.5, progress=False), context=ctx)
    assert 0.5 <= time.monotonic() - t0 < 3.0
    assert stats.missing == ["/nobody"] and stats.total == 0
    assert bag_info(tmp_path / "empty").message_count == 0


def test_record_all_topics_in_process(ctx, sample_bag: Path, tmp_path: Path):
    out = tmp_path / "all"
    with Recording(out, RecordOptions(progress=False), context=ctx) as rec:
        opts = ReplayOptions(topics=("/chatter", "/camera/image_raw"), wait_subscribers_s=10, rate=4.0, progress=False)
        replay(sample_bag, opts, context=ctx)
    assert rec.stats is not None and rec.stats.received == {"/chatter": 20, "/camera/image_raw": 10}
    info = bag_info(out)
    assert set(info.topics) == {"/chatter", "/camera/image_raw"}  # /rosout and /parameter_events left out
    for t in info.topics:
        assert [m.data for m in read_bag(out, topics=[t])] == [m.data for m in read_bag(sample_bag, topics=[t])]


def test_cli_errors_and_info(sample_bag: Path, tmp_path: Path, capsys):
    assert replay_tool.main([str(sample_bag), "--info"]) == 0
    out = capsys.readouterr().out
    assert all(t in out for t in SAMPLE_TOPICS) and "reliable/volatile/depth 10" in out
    assert replay_tool.main([str(sample_bag), "--topics", "/nope", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "/nope" in err and "/chatter" in err
    assert replay_tool.main([str(tmp_path / "missing")]) == 2
    assert "no such bag" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        replay_tool.main([str(sample_bag), "--rate", "-1"])
    assert e.value.code == 2
    (tmp_path / "exists").mkdir()
    assert record_tool.main([str(tmp_path / "exists"), "--topics", "/a", "--duration", "0.1"]) == 2
    assert "exists already" in capsys.readouterr().err


@pytest.mark.slow
def test_truncated_bag_plays_up_to_the_fault_then_exits_nonzero(sample_bag: Path, tmp_path: Path):
    cut = tmp_path / "cut"
    cut.mkdir()
    data = (sample_bag / "sample.mcap").read_bytes()
    (cut / "sample.mcap").write_bytes(data[: int(len(data) * 0.6)])
    shutil.copy(sample_bag / "metadata.yaml", cut)
    readable = []
    with pytest.raises(Exception, match="byte offset"):
        for m in read_bag(cut):
            readable.append(m)
    assert 0 < len(readable) < bag_info(sample_bag).message_count

    out = tmp_path / "rec"
    rec = start_tool("splatblox_ros.tools.record", str(out), "--topics", *SAMPLE_TOPICS)
    try:
        play = run_tool("splatblox_ros.tools.replay", str(cut), "--rate", "4", "--wait-subscribers", "20")
    finally:
        rec.send_signal(signal.SIGTERM)
        _, rec_err = rec.communicate(timeout=30)
    assert rec.returncode == 0, rec_err
    assert play.returncode == 1
    assert "error:" in play.stderr and str(cut / "sample.mcap") in play.stderr and "byte offset" in play.stderr
    recorded = {t: [m.data for m in read_bag(out, topics=[t])] for t in SAMPLE_TOPICS}
    for t in SAMPLE_TOPICS:
        assert recorded[t] == [m.data for m in readable if m.topic == t], t


def test_record_compression_option_is_passed_to_the_writer(tmp_path):
    a = build_parser().parse_args([str(tmp_path / "out"), "--topics", "/a", "--compression", "lz4"])
    assert a.compression == "lz4"
    assert RecordOptions(topics=("/a",), compression="none").compression == "none"
