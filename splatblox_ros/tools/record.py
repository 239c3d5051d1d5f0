"""``splatblox-record OUT --topics ...``: record topics into a rosbag2 MCAP bag, byte for byte.

Subscriptions are serialized (``raw=True``): the CDR bytes that arrive are written unchanged, with
the type name the ROS graph reports for the topic and the QoS profiles its publishers offer (stored
in the bag, so a replay can offer the same). A topic is subscribed as soon as it appears in the
graph (polled every ``--discovery-period``), with rosbag2's QoS rule: reliable only if every
publisher is reliable, transient-local only if every one is. Log times are the node clock at
receipt (system time, or /clock with ``--ros-args -p use_sim_time:=true``).

Stops on Ctrl-C / SIGTERM, after ``--duration`` seconds or ``--max-messages`` messages, drains
what DDS already delivered, and closes the file cleanly (MCAP summary + metadata.yaml). A
recorder killed hard leaves a file without a footer; :mod:`splatblox_ros.bag.reader` reads
it up to the last complete message.

In-process use::

    rclpy.init()
    stats = record(out_dir, RecordOptions(topics=('/points',), duration_s=5.0))

Exit codes: 0 recorded, 2 bad arguments or an output that cannot be created.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from splatblox_ros.bag.messages import message_class
from splatblox_ros.bag.model import BagError, absolute_topic
from splatblox_ros.bag.qos import qos_from_rclpy, subscription_qos
from splatblox_ros.bag.writer import BagWriter
from splatblox_ros.ros.main import signal_stop
from splatblox_ros.tools.replay import Progress, split_ros_args

__all__ = ["RecordOptions", "RecordStats", "Recording", "main", "record"]

NODE_NAME = "splatblox_record"
#: Topics that ``--all`` leaves out (graph bookkeeping, not data).
DEFAULT_EXCLUDE = ("/rosout", "/parameter_events")


@dataclass(frozen=True)
class RecordOptions:
    """What to record and when to stop.

    topics: topics to record (None = every topic in the graph except ``exclude``).
    exclude: topics never recorded when ``topics`` is None.
    duration_s: stop after this many wall seconds [s, > 0], None = until stopped.
    max_messages: stop after this many messages in total [>= 1], None = no limit.
    queue_depth: history depth of each subscription [messages, >= 1]; deep, so bursts are not dropped.
    discovery_period_s: how often the graph is polled for new topics [s, > 0].
    storage: 'mcap' (default) or 'sqlite3'.
    compression: MCAP chunk compression 'zstd' | 'lz4' | 'none'; None = the writer's default (zstd for MCAP).
    overwrite: replace an existing output bag.
    progress: print status lines (stderr).
    progress_interval_s: seconds between status lines when the stream is not a TTY [s, > 0].
    """

    topics: tuple[str, ...] | None = None
    exclude: tuple[str, ...] = DEFAULT_EXCLUDE
    duration_s: float | None = None
    max_messages: int | None = None
    queue_depth: int = 1000
    discovery_period_s: float = 0.2
    storage: str = "mcap"
    compression: str | None = None
    overwrite: bool = False
    progress: bool = True
    progress_interval_s: float = 5.0

    def __post_init__(self) -> None:
        if self.topics is not None:
            if not self.topics:
                raise ValueError("topics must name at least one topic (or be None for all)")
            object.__setattr__(self, "topics", tuple(absolute_topic(t) for t in self.topics))
        if self.duration_s is not None and not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s must be > 0 s (or None), got {self.duration_s}")
        if self.max_messages is not None and self.max_messages < 1:
            raise ValueError(f"max_messages must be >= 1 (or None), got {self.max_messages}")
        if not 1 <= self.queue_depth <= 100000:
            raise ValueError(f"queue_depth must be in [1, 100000] messages, got {self.queue_depth}")
        if not (math.isfinite(self.discovery_period_s) and 0 < self.discovery_period_s <= 60):
            raise ValueError(f"discovery_period_s must be in (0, 60] s, got {self.discovery_period_s}")
        if self.storage not in ("mcap", "sqlite3"):
            raise ValueError(f"storage must be 'mcap' or 'sqlite3', got {self.storage!r}")
        if not (math.isfinite(self.progress_interval_s) and self.progress_interval_s > 0):
            raise ValueError(f"progress_interval_s must be > 0 s, got {self.progress_interval_s}")


@dataclass
class RecordStats:
    """What a recording holds: messages per topic, their types, the wall time, and topics never seen."""

    received: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0
    missing: list[str] = field(default_factory=list)

    @property
    def total(self) -> int:
        return sum(self.received.values())


class _Recorder:
    """Discovers topics, subscribes raw, writes every message to the bag."""

    def __init__(self, node: Node, writer: BagWriter, opts: RecordOptions, stream: TextIO):
        self.node = node
        self.writer = writer
        self.opts = opts
        self.stream = stream
        self.stats = RecordStats()
        self.subs: dict[str, Any] = {}
        self._skipped: set[str] = set()
        self.progress = Progress(stream, "record", None, opts.progress_interval_s) if opts.progress else None
        self.write_error: BaseException | None = None

    def discover(self) -> None:
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subs or topic in self._skipped:
                continue
            if self.opts.topics is not None:
                if topic not in self.opts.topics:
                    continue
            elif topic in self.opts.exclude:
                continue
            self._subscribe(topic, types)

    def _subscribe(self, topic: str, types: list[str]) -> None:
        type_name = types[0]
        if len(types) > 1:
            self._say(f"{topic} has several types {types}; recording {type_name}")
        try:
            cls = message_class(type_name)
        except TypeError as exc:
            self._say(f"skipping {topic}: {exc}")
            self._skipped.add(topic)
            return
        offered = [i.qos_profile for i in self.node.get_publishers_info_by_topic(topic)]
        if not offered:
            return  # only subscribers so far (maybe our own); try again at the next poll
        try:
            self.writer.add_topic(topic, type_name, [qos_from_rclpy(q) for q in offered])
        except BagError as exc:
            self._say(f"skipping {topic}: {exc}")
            self._skipped.add(topic)
            return
        qos = subscription_qos(offered, self.opts.queue_depth)
        self.stats.received[topic] = 0
        self.stats.types[topic] = type_name
        self.subs[topic] = self.node.create_subscription(
            cls, topic, lambda data, t=topic: self._on_message(t, data), qos, raw=True
        )
        self._say(f"recording {topic} ({type_name}, {qos.reliability.name.lower()})")

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.write_error is not None:
            return
        try:
            self.writer.write(topic, data, self.node.get_clock().now().nanoseconds)
        except (BagError, OSError) as exc:
            self.write_error = exc  # the spin loop stops and reports it
            return
        self.stats.received[topic] += 1
        if self.progress is not None:
            self.progress.count(topic)

    def _say(self, text: str) -> None:
        if self.opts.progress:
            self.stream.write(f"[record] {text}\n")
            self.stream.flush()


def record(
    out: Path | str,
    options: RecordOptions | None = None,
    *,
    context: Any = None,
    stop: threading.Event | None = None,
    ready: threading.Event | None = None,
    stream: TextIO | None = None,
) -> RecordStats:
    """Record topics into ``out`` (a rosbag2 MCAP bag directory) until stopped. Needs an initialized rclpy context.

    Args:
        out: bag directory to create.
        options: what to record and when to stop.
        context: rclpy context for the recorder's node (None: the default one).
        stop: set it to end the recording (from a signal handler or another thread).
        ready: set once every topic in ``options.topics`` is subscribed (never set for "all topics").
        stream: where status lines go (default stderr).

    Raises:
        BagError: the output cannot be created or written.
    """
    opts = options or RecordOptions()
    stop = stop or threading.Event()
    stream = stream or sys.stderr
    writer = BagWriter(out, storage=opts.storage, overwrite=opts.overwrite, compression=opts.compression)
    node = rclpy.create_node(NODE_NAME, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    rec = _Recorder(node, writer, opts, stream)
    t0 = time.monotonic()
    try:
        next_discovery = t0
        while not stop.is_set() and rec.write_error is None:
            now = time.monotonic()
            if opts.duration_s is not None and now - t0 >= opts.duration_s:
                break
            if opts.max_messages is not None and rec.stats.total >= opts.max_messages:
                break
            if now >= next_discovery:
                rec.discover()
                next_discovery = now + opts.discovery_period_s
                if ready is not None and opts.topics is not None and set(opts.topics) <= set(rec.subs):
                    ready.set()
            executor.spin_once(timeout_sec=0.02)
            if rec.progress is not None:
                rec.progress.maybe_draw(time.monotonic() - t0)
        if opts.max_messages is None:
            _drain(executor, rec)
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()
        writer.close()
    if rec.write_error is not None:
        raise BagError(out, f"writing failed: {rec.write_error}") from rec.write_error
    rec.stats.wall_s = time.monotonic() - t0
    if opts.topics is not None:
        rec.stats.missing = [t for t in opts.topics if t not in rec.subs]
    if rec.progress is not None:
        per_topic = ", ".join(f"{t} {n}" for t, n in sorted(rec.stats.received.items()))
        rec.progress.finish(f"wrote {rec.stats.total} messages in {rec.stats.wall_s:.2f} s to {out} ({per_topic})")
    return rec.stats


class Recording:
    """:func:`record` on a background thread, for tests and the demo.

        with Recording(out, RecordOptions(topics=("/fused_costmap",)), context=ctx) as rec:
            rec.wait_ready(10.0)
            ...  # run the graph
        stats = rec.stats

    ``stop()`` (also on leaving the ``with``) ends the recording, waits for the file to be closed
    and returns the stats; an error in the recorder is re-raised there.
    """

    def __init__(self, out: Path | str, options: RecordOptions | None = None, *, context: Any = None):
        self.out = Path(out)
        self.options = options or RecordOptions(progress=False)
        self.context = context
        self.ready = threading.Event()
        self.stats: RecordStats | None = None
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"record {self.out.name}", daemon=True)

    def _run(self) -> None:
        try:
            self.stats = record(self.out, self.options, context=self.context, stop=self._stop, ready=self.ready)
        except (BagError, OSError, RuntimeError) as exc:  # handed to the thread that calls stop()
            self._error = exc
            self.ready.set()

    def start(self) -> Recording:
        self._thread.start()
        return self

    def wait_ready(self, timeout: float) -> bool:
        """Wait until every requested topic is subscribed; False on timeout."""
        return self.ready.wait(timeout) and self._error is None

    def stop(self, timeout: float = 10.0) -> RecordStats:
        self._stop.set()
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise RuntimeError(f"recorder for {self.out} did not stop within {timeout} s")
        if self._error is not None:
            raise self._error
        assert self.stats is not None
        return self.stats

    def __enter__(self) -> Recording:
        return self.start()

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self.stop()


def _drain(executor: SingleThreadedExecutor, rec: _Recorder, quiet_s: float = 0.2, max_s: float = 2.0) -> None:
    """Take what DDS has already delivered: spin until nothing new arrived for ``quiet_s``."""
    t_end = time.monotonic() + max_s
    last_total, last_change = rec.stats.total, time.monotonic()
    while time.monotonic() < t_end and rec.write_error is None:
        executor.spin_once(timeout_sec=0.02)
        now = time.monotonic()
        if rec.stats.total != last_total:
            last_total, last_change = rec.stats.total, now
        elif now - last_change >= quiet_s:
            return


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="splatblox-record",
        description="Record topics (serialized, byte-exact) into a rosbag2 MCAP bag.",
        epilog="Arguments after --ros-args go to rclpy (e.g. --ros-args -p use_sim_time:=true).",
    )
    p.add_argument("out", help="bag directory to create")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--topics", nargs="+", metavar="TOPIC", help="topics to record")
    which.add_argument("--all", action="store_true", help=f"record every topic except {', '.join(DEFAULT_EXCLUDE)}")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--max-messages", type=int, default=None, metavar="N", help="stop after N messages")
    p.add_argument("--queue-depth", type=int, default=1000, help="subscription history depth (default 1000)")
    p.add_argument(
        "--discovery-period", type=float, default=0.2, metavar="S", help="graph polling period (default 0.2 s)"
    )
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="storage format (default mcap)")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default=None,
                   help="MCAP chunk compression (default zstd; sqlite3 bags are uncompressed)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.add_argument("--quiet", action="store_true", help="no status lines")
    p.add_argument(
        "--progress-interval",
        type=float,
        default=5.0,
        metavar="S",
        help="seconds between status lines when stderr is not a TTY",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    a = parser.parse_args(own)
    try:
        opts = RecordOptions(
            topics=None if a.all else tuple(a.topics),
            duration_s=a.duration,
            max_messages=a.max_messages,
            queue_depth=a.queue_depth,
            discovery_period_s=a.discovery_period,
            storage=a.storage,
            compression=a.compression,
            overwrite=a.overwrite,
            progress=not a.quiet,
            progress_interval_s=a.progress_interval,
        )
    except ValueError as exc:
        parser.error(str(exc))
    try:
        with signal_stop("splatblox-record", ros_args) as stop:
            stats = record(a.out, opts, stop=stop)
    except BagError as exc:
        print(f"splatblox-record: {exc}", file=sys.stderr)
        return 2
    if stats.missing:
        print(f"splatblox-record: warning: never saw {', '.join(stats.missing)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
