"""Every command in the README's code blocks is exercised by a test (a short version where the README's
would take minutes), so none can rot unnoticed. ``test_every_readme_command_has_a_test`` fails when a
README command has no entry below or an entry names a test that does not exist.

README command -> test (file::function), as mapped in ``README_TESTS``:

- ``make demo`` -> test/e2e/test_demo_graph.py (``splatblox-demo`` on the bundled bag, every node a process);
- ``make test`` -> ``.ci/run`` runs it;
- ``splatblox-launch --robot ghost --bag bags/sim_s3_seed0`` -> ``test_launch_on_the_bundled_bag_publishes_fused_esdfs``
  (the command as written: bag end -> exit 0, /fused_esdf heard in this process);
- ``splatblox-launch --robot jackal --sim S3 --follower`` -> test/tools/test_launch_mission.py, short version
  ``--sim S1 --follower`` (ghost): the goal is reached, exit code 0, progress lines, mission.png;
- ``splatblox-record OUT --topics ...`` then ``splatblox-replay BAG ...`` -> ``test_record_then_replay_as_in_the_readme_loses_nothing``
  (no wait option: replay waits for the running recorder) and test/tools/test_roundtrip.py (byte-identical, ``--wait-subscribers``);
- ``splatblox-bench ... --json`` -> test/tools/test_lint_and_bench.py (records; data-less benchmarks skipped, exit 0);
- ``splatblox-sim-bag`` -> test/sim/test_sim_bag.py;  ``splatblox-frame`` -> test/tools_frame/test_frame_kitti.py (real KITTI);
- ``splatblox-dataset-to-bag semantickitti`` -> test/tools_frame/test_dataset_to_bag.py (real SemanticKITTI);
- ``splatblox-navbench --tables short`` -> test/navbench/test_closed_loop.py, short version ``--smoke``;
- ``splatblox-navbench --ros`` -> test/navbench/test_ros_mode.py, short version ``--scenarios S1 --methods ours_all``;
- the two-machine split (robot: ``--nodes lidar_esdf,esdf_fusion --follower``, laptop: ``--nodes segmentation,gsplat_mapper``)
  -> ``test_the_two_machine_split_with_the_bundled_bag`` (two network namespaces, ``test/tools/netns_split.py``;
  needs root, skips with the reason otherwise; without the CUDA / CLIPSeg parameters: no GPU or weights here).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from splatblox_ros.bag.reader import read_bag
from test.tools import netns_split

from .conftest import SAMPLE_TOPICS, run_tool, start_tool

REPO = Path(__file__).resolve().parents[2]
HERE = "test/tools/test_readme_commands.py"

#: README command prefix (without ``.venv/bin/``) -> the tests that exercise it ("CI": .ci/run runs it).
README_TESTS = {
    "make demo": ["test/e2e/test_demo_graph.py::test_outputs_arrive_with_frames_and_stamps"],
    "make test": ["CI"],
    "splatblox-launch --robot ghost --bag": [f"{HERE}::test_launch_on_the_bundled_bag_publishes_fused_esdfs"],
    "splatblox-launch --robot jackal --sim": ["test/tools/test_launch_mission.py::test_the_readme_closed_loop_command_reaches_the_s1_goal"],
    "splatblox-replay BAG": [f"{HERE}::test_record_then_replay_as_in_the_readme_loses_nothing",
                             "test/tools/test_roundtrip.py::test_replay_record_round_trip_is_byte_identical"],
    "splatblox-record OUT --topics": [f"{HERE}::test_record_then_replay_as_in_the_readme_loses_nothing"],
    "splatblox-bench": ["test/tools/test_lint_and_bench.py::test_bench_harness_writes_records",
                        "test/tools/test_lint_and_bench.py::test_benchmarks_without_their_data_are_skipped_with_the_reason_and_do_not_fail"],
    "splatblox-sim-bag": ["test/sim/test_sim_bag.py::test_sim_bag_contents_and_determinism"],
    "splatblox-frame": ["test/tools_frame/test_frame_kitti.py::test_output_layout"],
    "splatblox-dataset-to-bag semantickitti": ["test/tools_frame/test_dataset_to_bag.py::test_semantickitti_bag_contents"],
    "splatblox-navbench --tables": ["test/navbench/test_closed_loop.py::test_smoke_ordering_holds"],
    "splatblox-navbench --ros": ["test/navbench/test_ros_mode.py::test_the_node_graph_reaches_the_s1_goal_like_the_in_process_trial"],
    "splatblox-launch --robot ghost --nodes lidar_esdf,esdf_fusion --follower": [f"{HERE}::test_the_two_machine_split_with_the_bundled_bag"],
    "splatblox-launch --robot ghost --nodes segmentation,gsplat_mapper": [f"{HERE}::test_the_two_machine_split_with_the_bundled_bag"],
    "splatblox-soak": ["test/ros/test_soak.py::test_two_minute_soak_meets_the_benchmark_checks"],
    "splatblox-reliability": ["test/tools/test_reliability_page.py::test_reliability_page_from_a_real_suite_run_keeps_the_hand_written_part"],
}


def readme_commands(text: str) -> list[str]:
    """The command lines of the README's ```bash blocks: comments dropped, continuations joined."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("#", 1)[0].strip()
            if line:
                out.append(re.sub(r"\s+", " ", line.removeprefix(".venv/bin/")))
    return out


def test_every_readme_command_has_a_test():
    commands = readme_commands((REPO / "README.md").read_text())
    assert len(commands) >= 12, commands  # the parser sees the blocks
    unmapped = [c for c in commands if not any(c.startswith(k) for k in README_TESTS)]
    assert not unmapped, f"README commands without a test (add one and map it in README_TESTS): {unmapped}"
    assert (REPO / ".ci" / "run").is_file() and "make test" in (REPO / ".ci" / "run").read_text()
    for key, tests in README_TESTS.items():
        for t in tests:
            if t == "CI":
                continue
            path, name = t.split("::")
            assert re.search(rf"^def {name}\(", (REPO / path).read_text(), re.M), f"{key}: {t} does not exist"


@pytest.mark.ros
@pytest.mark.slow
def test_record_then_replay_as_in_the_readme_loses_nothing(ros, sample_bag: Path, tmp_path: Path):
    """The README's pair as written: the recorder is started first, the replay without any wait option
    finds it and plays once it has subscribed, so the first messages are recorded too (without the
    wait the recorder lost the first ~0.4 s)."""
    out = tmp_path / "recorded"
    rec = start_tool("splatblox_ros.tools.record", str(out), "--topics", *SAMPLE_TOPICS, "--progress-interval", "60")
    try:
        # the user starts the recorder, then the replay: once the recorder is running (its node is up)
        assert ros.wait_for(lambda: "splatblox_record" in ros.probe.get_node_names(), timeout=30.0), "no recorder"
        t0 = time.monotonic()
        play = run_tool("splatblox_ros.tools.replay", str(sample_bag), "--rate", "2", "--clock", timeout=90)
        wall = time.monotonic() - t0
        assert play.returncode == 0, play.stderr
    finally:
        rec.send_signal(signal.SIGINT)
        _, rec_err = rec.communicate(timeout=30)
    assert rec.returncode == 0, rec_err
    assert re.search(rf"recorder 'splatblox_record' subscribed to {len(SAMPLE_TOPICS)} of {len(SAMPLE_TOPICS)} topics",
                     play.stderr), play.stderr
    recorded: dict[str, list[int]] = {}
    for m in read_bag(out):
        recorded.setdefault(m.topic, []).append(1)
    original: dict[str, int] = {}
    for m in read_bag(sample_bag):
        original[m.topic] = original.get(m.topic, 0) + 1
    assert {t: len(v) for t, v in recorded.items()} == original, (rec_err, play.stderr)
    assert wall < 30, "the replay waited for nothing"
    # with no recorder running, the replay looks for one briefly and plays
    t0 = time.monotonic()
    alone = run_tool("splatblox_ros.tools.replay", str(sample_bag), "--rate", "4", "--wait-recorder", "30", timeout=90)
    assert alone.returncode == 0 and "recorder" not in alone.stderr, alone.stderr
    assert time.monotonic() - t0 < 15.0, "without a recorder the replay must not wait out --wait-recorder (30 s)"
    # a recorder of other topics does not hold the replay up either
    other = start_tool("splatblox_ros.tools.record", str(tmp_path / "other"), "--topics", "/fused_esdf")
    try:
        assert ros.wait_for(lambda: "splatblox_record" in ros.probe.get_node_names(), timeout=30.0)
        t0 = time.monotonic()
        play = run_tool("splatblox_ros.tools.replay", str(sample_bag), "--rate", "4", "--wait-recorder", "30", timeout=90)
        assert play.returncode == 0 and f"subscribed to 0 of {len(SAMPLE_TOPICS)} topics" in play.stderr, play.stderr
        assert time.monotonic() - t0 < 20.0, play.stderr  # found, then no subscription for a discovery window
    finally:
        other.send_signal(signal.SIGINT)
        other.communicate(timeout=30)


@pytest.mark.ros
@pytest.mark.slow
def test_launch_on_the_bundled_bag_publishes_fused_esdfs(ros, tmp_path: Path):
    """``splatblox-launch --robot ghost --bag bags/sim_s3_seed0`` as written: the graph runs on the bag,
    /fused_esdf reaches another process (this one), the launcher exits 0 when the bag ends."""
    from sensor_msgs.msg import PointCloud2  # noqa: PLC0415 - ROS only in the tests that subscribe

    from splatblox_ros.ros.qos import MAP_QOS  # noqa: PLC0415 - ROS only in the tests that subscribe

    fused = ros.subscribe(PointCloud2, "/fused_esdf", MAP_QOS)  # heard while the harness spins in its thread
    p = subprocess.run([sys.executable, "-m", "splatblox_ros.tools.launch", "--robot", "ghost", "--bag",
                        "bags/sim_s3_seed0", "--log-dir", str(tmp_path / "log")],
                       capture_output=True, text=True, timeout=240, cwd=REPO)
    logs = "\n".join(f"--- {f.name}\n" + f.read_text()[-500:] for f in sorted((tmp_path / "log").glob("*.log")))
    assert p.returncode == 0, f"{p.stdout}\n{p.stderr}\n{logs}"
    assert "bag finished" in p.stdout
    replay_log = (tmp_path / "log" / "replay.log").read_text()  # the bag played once every node had subscribed
    assert re.search(r"\[replay\] nodes segmentation, lidar_esdf, gsplat_mapper, esdf_fusion subscribed to [1-9]\d* of \d+ "
                     r"topics", replay_log) and "not in the graph" not in replay_log, replay_log[:600]
    assert len(fused) >= 5, f"{len(fused)} fused ESDFs heard\n{logs}"
    seg = (tmp_path / "log" / "segmentation.log").read_text()
    assert "using /camera/image_raw/compressed (CompressedImage)" in seg, seg[-800:]


@pytest.mark.slow
@pytest.mark.serial
def test_the_two_machine_split_with_the_bundled_bag(tmp_path: Path):
    """The README's split commands as written (without CUDA / CLIPSeg: no GPU or weights here), robot
    and laptop in two network namespaces: the laptop finds the bag's compressed camera stream by
    itself, every GSplat ESDF it publishes crosses the link, the robot fuses them."""

    why = netns_split.unavailable()
    if why:
        pytest.skip(f"two-machine split: {why}")
    fig = netns_split.run(REPO / "bags" / "sim_s3_seed0", tmp_path, domain=int(os.environ["ROS_DOMAIN_ID"]))
    assert netns_split.ok(fig) == [], fig
    assert fig["segmentation_says"].startswith("using /camera/image_raw/compressed"), fig
    # the clouds (0.79 MB each) went over the link to the laptop's mapper: at least the bag's clouds' bytes
    assert fig["robot_tx_bytes"] > 0.9 * fig["bag_clouds"] * 0.79e6, fig
