"""Replay a bag over real DDS (loopback, isolated domain) into a recorder process: byte-identical round trip."""

from __future__ import annotations

import signal
from collections import defaultdict
from pathlib import Path

import pytest

from splatblox_ros.bag.reader import bag_info, read_bag
from splatblox_ros.bag.writer import write_bag

from .conftest import RELIABLE, SAMPLE_TOPICS, run_tool, sample_messages, start_tool, wire_form

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _by_topic(path: Path) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = defaultdict(list)
    for m in read_bag(path):
        out[m.topic].append(m.data)
    return dict(out)


def _record_replay(bag: Path, out: Path, topics: list[str], *replay_args: str) -> tuple[str, str]:
    rec = start_tool("splatblox_ros.tools.record", str(out), "--topics", *topics, "--progress-interval", "60")
    try:
        play = run_tool(
            "splatblox_ros.tools.replay",
            str(bag),
            "--rate",
            "2",
            "--wait-subscribers",
            "20",
            "--progress-interval",
            "0.2",
            *replay_args,
        )
        assert play.returncode == 0, play.stderr
    finally:
        rec.send_signal(signal.SIGINT)
        _, rec_err = rec.communicate(timeout=30)
    assert rec.returncode == 0, rec_err
    return play.stderr, rec_err


def test_replay_record_round_trip_is_byte_identical(sample_bag: Path, tmp_path: Path):
    out = tmp_path / "recorded"
    play_err, rec_err = _record_replay(sample_bag, out, list(SAMPLE_TOPICS))

    original, recorded = _by_topic(sample_bag), _by_topic(out)
    assert set(recorded) == set(SAMPLE_TOPICS)
    for topic in SAMPLE_TOPICS:
        assert len(recorded[topic]) == len(original[topic]), f"{topic}: {rec_err}\n{play_err}"
        assert recorded[topic] == original[topic], f"{topic}: payloads or their order differ"
    # the recorder stored the graph's type names and the publishers' offered (reliable) QoS
    info = bag_info(out)
    for topic, (_hz, type_name) in SAMPLE_TOPICS.items():
        assert info.topics[topic].type_name == type_name
        assert info.topics[topic].qos and all(q.reliability.name == "RELIABLE" for q in info.topics[topic].qos)
    # progress lines with per-topic rates (plain lines: stderr is a pipe here), then the summary
    assert "[replay]" in play_err and "/ouster/points" in play_err and "Hz" in play_err
    assert f"published {sum(len(v) for v in original.values())} messages" in play_err


def test_unpadded_payloads_arrive_in_dds_wire_form(tmp_path: Path):
    """rclpy/rosbags serialize without trailing padding; DDS pads to 4 bytes. Replay must not alter either."""
    bag = tmp_path / "unpadded"
    items = [m for m in sample_messages(wire=False) if m[0] == "/chatter"]
    assert any(len(m[1]) % 4 for m in items)  # the case this test is about
    write_bag(bag, items, qos={"/chatter": [RELIABLE]})
    out = tmp_path / "rec"
    _record_replay(bag, out, ["/chatter"])
    assert _by_topic(out)["/chatter"] == [wire_form(m[1]) for m in items]
