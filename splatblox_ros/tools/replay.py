"""``splatblox-replay BAG``: publish a rosbag2 bag (MCAP or sqlite3) through rclpy, byte for byte.

Messages go out as the recorded CDR bytes (no deserialization), on the recorded topics (or their
remaps) with the recorded types, at the recorded log-time spacing divided by ``--rate``. Publisher
QoS follows the bag's offered profiles the way rosbag2 adapts them: reliable only if every recorded
publisher was reliable, transient-local only if every one was, history depth at least
``--qos-depth``. Optional ``/clock`` (rosgraph_msgs/Clock, the bag time) lets nodes run with
``use_sim_time``. A damaged bag is played up to the fault, then the error (file, byte offset,
message index) is printed and the exit code is 1.

A recorder that is already running when the replay starts (``splatblox-record`` or ``ros2 bag
record``, found by its node name within ``recorder_discovery_s()``) is waited for by default (the CLI's
``--wait-recorder``, 10 s): playing starts once its subscriptions to the replayed topics have
matched and stopped growing, so the recording misses none of the first messages. Without a recorder
it starts at once; ``--wait-subscribers`` waits for every topic to have some subscriber instead.

In-process use (tests, demo)::

    rclpy.init()
    stats = replay(bag_dir, ReplayOptions(rate=2.0, clock_hz=50.0))

Exit codes: 0 played, 1 damaged bag, 2 bad arguments or a bag that cannot be opened.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import rclpy
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy

from splatblox_ros.bag.messages import message_class
from splatblox_ros.bag.model import BagError, BagInfo, absolute_topic
from splatblox_ros.bag.qos import playback_qos
from splatblox_ros.bag.reader import bag_info, read_bag
from splatblox_ros.ros.main import signal_stop
from splatblox_ros.ros.qos import CLOCK_QOS

__all__ = ["Progress", "ReplayOptions", "ReplayStats", "main", "parse_remap", "replay"]

NODE_NAME = "splatblox_replay"
#: Node names of the recorders that replay waits for (splatblox-record, rosbag2's recorder).
RECORDER_NODES = ("splatblox_record", "rosbag2_recorder")
#: [s] how long replay looks for a running recorder before playing. Measured here (Fast DDS, a
#: recorder already running): its node appeared after 0.3-0.9 s with the default discovery, 1.7-3.9 s
#: with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (unicast initial peers; what the tests use).
RECORDER_DISCOVERY_S = 1.5
RECORDER_DISCOVERY_LOCALHOST_S = 4.5


def recorder_discovery_s() -> float:
    """[s] the recorder look-up window for this process's discovery range."""
    localhost = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").upper() == "LOCALHOST"
    return RECORDER_DISCOVERY_LOCALHOST_S if localhost else RECORDER_DISCOVERY_S


@dataclass(frozen=True)
class ReplayOptions:
    """What to play and how.

    rate: playback speed factor (> 0; 2.0 = twice as fast).
    loop: start over at the end until stopped.
    start_s: skip this many bag seconds from the bag's first message [s, >= 0].
    duration_s: play only this many bag seconds after ``start_s`` [s, > 0], None = to the end.
    topics: play only these bag topics (None = all).
    remaps: bag topic -> published topic.
    clock_hz: publish /clock at this wall-clock rate [Hz, >= 0]; 0 = no /clock.
    qos_depth: minimum history depth of every publisher [messages, >= 1].
    wait_subscribers_s: before playing, wait up to this long until every publisher (/clock included) has a subscriber [s, >= 0].
    wait_recorder_s: if a recorder is running (``RECORDER_NODES``), wait up to this long until its
        subscriptions to the replayed topics have matched [s, >= 0]; 0 = do not look for one.
    wait_nodes: before playing, wait (up to ``wait_nodes_s``) until these nodes are in the graph and
        their subscriptions to the replayed topics have matched (``splatblox-launch`` names its nodes).
    wait_nodes_s: see above [s, >= 0].
    delay_s: sleep this long after creating publishers, before playing (discovery) [s, >= 0].
    ack_timeout_s: at the end, wait up to this long until reliable subscribers acknowledged everything [s, >= 0].
    progress: print a progress line (stderr) with per-topic rates.
    progress_interval_s: seconds between progress lines when the stream is not a TTY [s, > 0].
    """

    rate: float = 1.0
    loop: bool = False
    start_s: float = 0.0
    duration_s: float | None = None
    topics: tuple[str, ...] | None = None
    remaps: dict[str, str] = field(default_factory=dict)
    clock_hz: float = 0.0
    qos_depth: int = 100
    wait_subscribers_s: float = 0.0
    wait_recorder_s: float = 0.0
    wait_nodes: tuple[str, ...] = ()
    wait_nodes_s: float = 60.0
    delay_s: float = 0.0
    ack_timeout_s: float = 5.0
    progress: bool = True
    progress_interval_s: float = 5.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"rate must be a finite number > 0, got {self.rate}")
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ValueError(f"start_s must be >= 0 s, got {self.start_s}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s must be > 0 s (or None for the whole bag), got {self.duration_s}")
        if not (math.isfinite(self.clock_hz) and 0 <= self.clock_hz <= 10000):
            raise ValueError(f"clock_hz must be in [0, 10000] Hz (0 = no /clock), got {self.clock_hz}")
        if not 1 <= self.qos_depth <= 100000:
            raise ValueError(f"qos_depth must be in [1, 100000] messages, got {self.qos_depth}")
        for name in ("wait_subscribers_s", "wait_recorder_s", "wait_nodes_s", "delay_s", "ack_timeout_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0 s, got {v}")
        if not (math.isfinite(self.progress_interval_s) and self.progress_interval_s > 0):
            raise ValueError(f"progress_interval_s must be > 0 s, got {self.progress_interval_s}")
        if self.topics is not None:
            object.__setattr__(self, "topics", tuple(absolute_topic(t) for t in self.topics))
        object.__setattr__(self, "remaps", {absolute_topic(a): absolute_topic(b) for a, b in self.remaps.items()})


@dataclass
class ReplayStats:
    """What a replay did: messages published per (bag) topic, passes, wall time, the bag error if any."""

    published: dict[str, int] = field(default_factory=dict)
    passes: int = 0
    wall_s: float = 0.0
    error: BagError | None = None
    unacked: list[str] = field(default_factory=list)

    @property
    def total(self) -> int:
        return sum(self.published.values())


def parse_remap(text: str) -> tuple[str, str]:
    """'/a:=/b' -> ('/a', '/b')."""
    src, sep, dst = text.partition(":=")
    if not sep or not src.strip() or not dst.strip():
        raise ValueError(f"remap {text!r} is not of the form /from:=/to")
    return absolute_topic(src), absolute_topic(dst)


class Progress:
    """A progress line on a text stream: bag time, percent and per-topic message rates.

    On a TTY the line is redrawn in place (at most twice a second); otherwise a plain line is
    written every ``interval_s``. Rates are messages per wall second since the previous line.
    """

    def __init__(self, stream: TextIO, label: str, total_s: float | None, interval_s: float = 5.0):
        self.stream = stream
        self.label = label
        self.total_s = total_s
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.interval_s = 0.5 if self.tty else interval_s
        self.counts: dict[str, int] = {}
        self._last_counts: dict[str, int] = {}
        self._last_t = time.monotonic()
        self._next_t = self._last_t + (0.5 if self.tty else interval_s)
        self._drawn = False

    def count(self, topic: str) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def maybe_draw(self, bag_s: float) -> None:
        if time.monotonic() >= self._next_t:
            self.draw(bag_s)

    def line(self, bag_s: float, now: float) -> str:
        dt = max(now - self._last_t, 1e-6)
        total = "" if self.total_s is None else f"/{self.total_s:.1f}"
        pct = f" ({100.0 * bag_s / self.total_s:5.1f}%)" if self.total_s else ""
        rates = "  ".join(
            f"{t} {(n - self._last_counts.get(t, 0)) / dt:.1f} Hz" for t, n in sorted(self.counts.items())
        )
        return f"[{self.label}] {bag_s:7.1f}{total} s{pct}  {sum(self.counts.values())} msgs  {rates}"

    def draw(self, bag_s: float) -> None:
        now = time.monotonic()
        text = self.line(bag_s, now)
        if self.tty:
            self.stream.write("\r\x1b[K" + text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
        self._drawn = True
        self._last_counts = dict(self.counts)
        self._last_t = now
        self._next_t = now + self.interval_s

    def averages(self, wall_s: float) -> str:
        """Per-topic message counts and average rates over ``wall_s`` wall seconds."""
        dt = max(wall_s, 1e-6)
        return ", ".join(f"{t} {n} ({n / dt:.1f} Hz)" for t, n in sorted(self.counts.items()))

    def finish(self, summary: str) -> None:
        if self.tty and self._drawn:
            self.stream.write("\n")
        self.stream.write(f"[{self.label}] {summary}\n")
        self.stream.flush()


def _make_publishers(node: Node, info: BagInfo, opts: ReplayOptions, stream: TextIO) -> dict[str, Any]:
    """One publisher per played topic; a topic whose type is not installed is skipped with a warning
    (or is an error when it was asked for by name)."""
    pubs: dict[str, Any] = {}
    for topic in sorted(info.topics):
        if opts.topics is not None and topic not in opts.topics:
            continue
        t = info.topics[topic]
        try:
            cls = message_class(t.type_name)
        except TypeError as exc:
            if opts.topics is not None:
                raise BagError(info.path, f"cannot publish {topic}: {exc}") from exc
            stream.write(f"[replay] skipping {topic}: {exc}\n")
            continue
        pubs[topic] = node.create_publisher(cls, opts.remaps.get(topic, topic), playback_qos(t.qos, opts.qos_depth))
    return pubs


def _wait_subscribers(pubs: dict[str, Any], timeout_s: float, stop: threading.Event) -> list[str]:
    """Wait until every publisher has a subscriber; the topics still without one."""
    deadline = time.monotonic() + timeout_s
    missing = [t for t, p in pubs.items() if p.get_subscription_count() == 0]
    while missing and time.monotonic() < deadline and not stop.is_set():
        stop.wait(0.05)
        missing = [t for t, p in pubs.items() if p.get_subscription_count() == 0]
    if not missing:
        stop.wait(0.2)  # the subscriber side may match a moment after the publisher side
    return missing


def _wait_nodes(node: Node, pubs: dict[str, Any], names: Sequence[str], timeout_s: float, stop: threading.Event,
                settle_s: float = 0.5, none_s: float | None = None) -> tuple[list[str], list[str]]:
    """Wait until every node named in ``names`` is in the graph and its subscriptions to the replayed
    topics have matched and not changed for ``settle_s`` (or ``timeout_s`` passed). ``none_s``: stop
    waiting once they are all there and have subscribed to none of the replayed topics for this long
    (a recorder of other topics); None = keep waiting (a node may subscribe late, after loading a model).

    Returns (the named nodes still missing, the replayed topics that the named nodes subscribe to)."""
    by_name = {p.topic_name: t for t, p in pubs.items()}
    deadline = time.monotonic() + timeout_s
    ours: list[str] = []
    missing = list(names)
    t_change = time.monotonic()
    while not stop.is_set():
        present = {n: ns for n, ns in node.get_node_names_and_namespaces() if n in names}
        subs: set[str] = set()
        for n, ns in present.items():
            try:
                subs |= {t for t, _ in node.get_subscriber_names_and_types_by_node(n, ns)}
            except Exception:  # noqa: BLE001 - it left the graph meanwhile (rclpy's NodeNameNonExistentError)
                present = {}
        now_missing = [n for n in names if n not in present]
        now_ours = sorted({by_name[t] for t in subs if t in by_name})
        now = time.monotonic()
        if now_ours != ours or now_missing != missing:
            ours, missing, t_change = now_ours, now_missing, now
        matched = all(pubs[t].get_subscription_count() > 0 for t in ours)
        if (not missing and ours and matched and now - t_change >= settle_s) or now >= deadline:
            break
        if none_s is not None and not missing and not ours and now - t_change >= none_s:
            break
        stop.wait(0.05)
    return missing, ours


def _wait_recorder(node: Node, pubs: dict[str, Any], timeout_s: float, stop: threading.Event,
                   discover_s: float | None = None) -> tuple[str, list[str]] | None:
    """Wait for a running recorder: ``(its node name, the replayed topics it subscribes to)`` once
    those have matched (``_wait_nodes``); None when none shows up within ``discover_s``."""
    found = None
    t_end = time.monotonic() + (recorder_discovery_s() if discover_s is None else discover_s)
    while found is None and not stop.is_set():
        found = next((n for n, _ in node.get_node_names_and_namespaces() if n in RECORDER_NODES), None)
        if found is None:
            if time.monotonic() >= t_end:
                return None
            stop.wait(0.05)
    if found is None:
        return None
    # it subscribes once it has discovered the publishers, which takes as long as finding it did
    return found, _wait_nodes(node, pubs, [found], timeout_s, stop, none_s=recorder_discovery_s() + 0.5)[1]


def replay(
    bag: Path | str,
    options: ReplayOptions | None = None,
    *,
    node: Node | None = None,
    context: Any = None,
    stop: threading.Event | None = None,
    stream: TextIO | None = None,
) -> ReplayStats:
    """Play ``bag`` through rclpy (see the module docstring). Needs an initialized rclpy context.

    Args:
        bag: bag directory, .mcap or .db3 file.
        options: what to play and how.
        node: publish from this node (None: a node named ``splatblox_replay`` in ``context`` is made and destroyed).
        stop: set it to end playback early (e.g. from a signal handler or another thread).
        stream: where the progress line goes (default stderr).

    Returns:
        ReplayStats; a damaged bag ends playback with ``stats.error`` set (nothing raised).

    Raises:
        BagError: the bag cannot be opened, a requested topic is not in it, or a type is unknown.
    """
    opts = options or ReplayOptions()
    stop = stop or threading.Event()
    stream = stream or sys.stderr
    info = bag_info(bag)
    if opts.topics is not None:
        unknown = sorted(set(opts.topics) - set(info.topics))
        if unknown:
            raise BagError(
                info.path, f"topics not in the bag: {', '.join(unknown)} (it has: {', '.join(sorted(info.topics))})"
            )
    own_node = node is None
    if node is None:
        node = rclpy.create_node(NODE_NAME, context=context)
    stats = ReplayStats()
    try:
        pubs = _make_publishers(node, info, opts, stream)
        clock_pub = None
        if opts.clock_hz > 0:
            clock_cls = message_class("rosgraph_msgs/msg/Clock")
            clock_pub = node.create_publisher(clock_cls, "/clock", CLOCK_QOS)
        if opts.wait_nodes:
            t_wait = time.monotonic()
            missing, ours = _wait_nodes(node, pubs, opts.wait_nodes, opts.wait_nodes_s, stop)
            stream.write(f"[replay] nodes {', '.join(n for n in opts.wait_nodes if n not in missing) or '(none)'} "
                         f"subscribed to {len(ours)} of {len(pubs)} topics; playing after {time.monotonic() - t_wait:.1f} s"
                         + (f" (not in the graph after {opts.wait_nodes_s:g} s: {', '.join(missing)})" if missing else "")
                         + "\n")
        if opts.wait_recorder_s > 0:
            t_wait = time.monotonic()
            rec = _wait_recorder(node, pubs, opts.wait_recorder_s, stop)
            if rec is not None:
                stream.write(f"[replay] recorder '{rec[0]}' subscribed to {len(rec[1])} of {len(pubs)} topics; "
                             f"playing after {time.monotonic() - t_wait:.1f} s\n")
        if opts.wait_subscribers_s > 0:
            waited = dict(pubs) if clock_pub is None else {**pubs, "/clock": clock_pub}
            missing = _wait_subscribers(waited, opts.wait_subscribers_s, stop)
            if missing:
                stream.write(f"[replay] no subscriber after {opts.wait_subscribers_s:g} s on: {', '.join(missing)}\n")
        if opts.delay_s > 0:
            stop.wait(opts.delay_s)
        stats.published = dict.fromkeys(pubs, 0)
        _play(bag, info, opts, pubs, clock_pub, stop, stream, stats)
        stats.unacked = _wait_acked(pubs, opts.ack_timeout_s)
    finally:
        if own_node:
            node.destroy_node()
    return stats


def _wait_acked(pubs: dict[str, Any], timeout_s: float) -> list[str]:
    """Give reliable subscribers time to receive the last messages before the publishers go away."""
    if timeout_s <= 0:
        return []
    from rclpy.duration import Duration  # noqa: PLC0415  (only needed here)

    deadline = time.monotonic() + timeout_s
    unacked = []
    for topic, pub in pubs.items():
        if pub.qos_profile.reliability != ReliabilityPolicy.RELIABLE or pub.get_subscription_count() == 0:
            continue
        left = max(0.0, deadline - time.monotonic())
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            unacked.append(topic)
    return unacked


def _play(
    bag: Path | str,
    info: BagInfo,
    opts: ReplayOptions,
    pubs: dict[str, Any],
    clock_pub: Any,
    stop: threading.Event,
    stream: TextIO,
    stats: ReplayStats,
) -> None:
    begin_ns = info.start_ns + int(round(opts.start_s * 1e9))
    stop_ns = None if opts.duration_s is None else begin_ns + int(round(opts.duration_s * 1e9))
    end_ns = info.end_ns if stop_ns is None else min(info.end_ns, stop_ns)
    total_s = max(0.0, (end_ns - begin_ns) / 1e9)
    progress = Progress(stream, "replay", total_s, opts.progress_interval_s) if opts.progress else None
    clock_cls = message_class("rosgraph_msgs/msg/Clock") if clock_pub is not None else None
    clock_period = 1.0 / opts.clock_hz if opts.clock_hz > 0 else math.inf
    t_start = time.monotonic()

    def publish_clock(bag_ns: int) -> None:
        msg = clock_cls()
        msg.clock.sec, msg.clock.nanosec = divmod(int(bag_ns), 1_000_000_000)
        clock_pub.publish(msg)

    while not stop.is_set():
        wall0 = time.monotonic()
        next_clock = wall0
        played_any = False
        try:
            for m in read_bag(bag, topics=list(pubs), start_ns=begin_ns, stop_ns=stop_ns):
                due = wall0 + (m.stamp_ns - begin_ns) / 1e9 / opts.rate
                while True:
                    now = time.monotonic()
                    if clock_pub is not None and now >= next_clock:
                        publish_clock(begin_ns + int((now - wall0) * opts.rate * 1e9))
                        next_clock = max(next_clock + clock_period, now)
                    if progress is not None:
                        progress.maybe_draw(min(total_s, (now - wall0) * opts.rate))
                    if now >= due or stop.is_set():
                        break
                    stop.wait(min(due - now, next_clock - now, 0.25))
                if stop.is_set():
                    break
                pubs[m.topic].publish(m.data)
                if not played_any:
                    played_any = True
                    stats.passes += 1
                stats.published[m.topic] += 1
                if progress is not None:
                    progress.count(m.topic)
        except BagError as err:
            stats.error = err
            break
        if not opts.loop or not played_any:
            break
    stats.wall_s = time.monotonic() - t_start
    if progress is not None:
        progress.finish(
            f"published {stats.total} messages in {stats.wall_s:.2f} s"
            + (f" over {stats.passes} passes" if stats.passes > 1 else "")
            + ("; stopped" if stop.is_set() else "")
            + (f": {progress.averages(stats.wall_s)}" if stats.total else "")
        )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="splatblox-replay",
        description="Publish a rosbag2 bag (MCAP or sqlite3) through rclpy with its recorded types, timing and QoS.",
        epilog="Arguments after --ros-args go to rclpy (e.g. --ros-args -p use_sim_time:=true).",
    )
    p.add_argument("bag", help="bag directory, .mcap or .db3 file")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1.0)")
    p.add_argument("--loop", action="store_true", help="start over at the end until stopped")
    p.add_argument("--start", type=float, default=0.0, metavar="S", help="skip S bag seconds from the first message")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="play only S bag seconds")
    p.add_argument("--topics", nargs="+", default=None, metavar="TOPIC", help="play only these topics")
    p.add_argument(
        "--remap", action="append", default=[], metavar="FROM:=TO", help="publish bag topic FROM as TO (repeatable)"
    )
    p.add_argument(
        "--clock", type=float, nargs="?", const=100.0, default=0.0, metavar="HZ",
        help="publish /clock with the bag time at HZ (default 100 when given) for use_sim_time",
    )  # fmt: skip
    p.add_argument("--qos-depth", type=int, default=100, help="minimum publisher history depth (default 100)")
    p.add_argument(
        "--wait-subscribers", type=float, default=0.0, metavar="S",
        help="wait up to S seconds until every topic has a subscriber before playing",
    )  # fmt: skip
    p.add_argument(
        "--wait-recorder", type=float, default=10.0, metavar="S",
        help="if a recorder (splatblox-record, ros2 bag record) is running, wait up to S seconds until it has "
        "subscribed to the replayed topics (default 10; 0 = do not look for one)",
    )  # fmt: skip
    p.add_argument(
        "--wait-nodes", default="", metavar="A,B,...",
        help="wait until these nodes are in the graph and their subscriptions to the replayed topics have matched",
    )  # fmt: skip
    p.add_argument("--wait-nodes-timeout", type=float, default=60.0, metavar="S", help="at most S seconds for --wait-nodes")
    p.add_argument("--delay", type=float, default=0.0, metavar="S", help="sleep S seconds before playing")
    p.add_argument("--info", action="store_true", help="print the bag's topics, types, counts and QoS, then exit")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument(
        "--progress-interval",
        type=float,
        default=5.0,
        metavar="S",
        help="seconds between progress lines when stderr is not a TTY",
    )
    return p


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split a command line at ``--ros-args``: (own arguments, rclpy arguments incl. '--ros-args')."""
    argv = list(argv)
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        return argv[:i], argv[i:]
    return argv, []


def format_info(info: BagInfo) -> str:
    lines = [
        f"bag:      {info.path}",
        f"storage:  {info.storage}",
        f"messages: {info.message_count}",
        f"duration: {info.duration_ns / 1e9:.3f} s (start {info.start_ns} ns)",
    ]
    for t in sorted(info.topics.values(), key=lambda t: t.name):
        qos = ", ".join(f"{q.reliability.name.lower()}/{q.durability.name.lower()}/depth {q.depth}" for q in t.qos)
        lines.append(f"  {t.name}  {t.type_name}  {t.count} msgs" + (f"  qos: {qos}" if qos else ""))
    if info.broken is not None:
        lines.append(f"DAMAGED: {info.broken}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    a = parser.parse_args(own)
    try:
        opts = ReplayOptions(
            rate=a.rate,
            loop=a.loop,
            start_s=a.start,
            duration_s=a.duration,
            topics=tuple(a.topics) if a.topics else None,
            remaps=dict(parse_remap(r) for r in a.remap),
            clock_hz=a.clock,
            qos_depth=a.qos_depth,
            wait_subscribers_s=a.wait_subscribers,
            wait_recorder_s=a.wait_recorder,
            wait_nodes=tuple(n.strip() for n in a.wait_nodes.split(",") if n.strip()),
            wait_nodes_s=a.wait_nodes_timeout,
            delay_s=a.delay,
            progress=not a.quiet,
            progress_interval_s=a.progress_interval,
        )
    except ValueError as exc:
        parser.error(str(exc))
    if a.info:
        try:
            info = bag_info(a.bag)
        except BagError as exc:
            print(f"splatblox-replay: {exc}", file=sys.stderr)
            return 2
        print(format_info(info))
        return 1 if info.broken is not None else 0

    try:
        with signal_stop("splatblox-replay", ros_args) as stop:
            stats = replay(a.bag, opts, stop=stop)
    except BagError as exc:
        print(f"splatblox-replay: {exc}", file=sys.stderr)
        return 2
    if stats.unacked:
        print(
            f"splatblox-replay: warning: not acknowledged by all subscribers: {', '.join(stats.unacked)}",
            file=sys.stderr,
        )
    if stats.error is not None:
        print(f"splatblox-replay: error: {stats.error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
