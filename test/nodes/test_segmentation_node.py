"""The segmentation node over real DDS: image in, cost and class images out with the same header."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import CompressedImage, Image

from splatblox_ros.convert.image import array_to_image, image_to_array, rgb_to_compressed
from splatblox_ros.convert.time import make_header, stamp_to_ns
from splatblox_ros.core.segmentation import SegmentationConfig, make_segmenter, testing
from splatblox_ros.core.segmentation.config import AUTO_CPU_RUNTIME
from splatblox_ros.nodes.segmentation import SegmentationNode
from splatblox_ros.ros.log import Throttled
from splatblox_ros.ros.params import ParameterError
from splatblox_ros.ros.qos import SENSOR_PUB_QOS, SENSOR_QOS

pytestmark = pytest.mark.ros

COST, CLASS, OVERLAY = "/traversability/cost_image", "/traversability/class_image", "/traversability/overlay"
CONFIDENCE = "/traversability/confidence_image"


def _scene(h=60, w=80):
    """Sky above, green grass below-left, grey pavement below-right (RGB uint8)."""
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[: h // 3] = (110, 160, 235)
    rgb[h // 3 :, : w // 2] = (60, 150, 40)
    rgb[h // 3 :, w // 2 :] = (128, 128, 128)
    return rgb


class _Recorder:
    """A logger stand-in that keeps what the node warned about."""

    def __init__(self):
        self.lines: list[str] = []

    def warning(self, msg):
        self.lines.append(msg)

    def error(self, msg):
        self.lines.append(msg)


def _wait_pub(ros, topic, msg_type=Image):
    pub = ros.publisher(msg_type, topic, SENSOR_PUB_QOS)
    assert ros.wait_for_subscribers(pub), f"the node never subscribed to {topic}"
    return pub


def test_cost_and_class_images_keep_stamp_frame_and_size(ros):
    ros.make(SegmentationNode, {"backend": "color"})
    cost = ros.subscribe(Image, COST, SENSOR_QOS)
    cls = ros.subscribe(Image, CLASS, SENSOR_QOS)
    pub = _wait_pub(ros, "/camera/image_raw")
    rgb = _scene()
    stamp = 1_234_567_890_123
    msg = array_to_image(rgb[:, :, ::-1].copy(), "bgr8", make_header("camera_optical_frame", stamp))
    assert ros.wait_for(lambda: (pub.publish(msg), bool(cost) and bool(cls))[1], timeout=10.0, period=0.2)
    c, k = cost[-1][1], cls[-1][1]
    for out in (c, k):
        assert stamp_to_ns(out.header.stamp) == stamp and out.header.frame_id == "camera_optical_frame"
        assert (out.height, out.width) == rgb.shape[:2]
    assert c.encoding == "32FC1" and k.encoding == "mono8"
    # the published images are what the core computes for this frame (colour read as BGR correctly)
    expected = make_segmenter(SegmentationConfig(backend="color")).segment(rgb)
    np.testing.assert_array_equal(image_to_array(k), expected.class_image)
    np.testing.assert_array_equal(image_to_array(c), expected.cost_image)
    assert np.isnan(image_to_array(c)[0]).all(), "sky has no class: NaN cost"


def test_confidence_image_beside_the_cost_image(ros):
    # issue #19: the colour backend's per-pixel confidence, on its own 32FC1 topic with the cost
    # image's header; 0 where the cost is unknown, in [min_confidence, 1] elsewhere.
    ros.make(SegmentationNode, {"backend": "color"})
    conf = ros.subscribe(Image, CONFIDENCE, SENSOR_QOS)
    pub = _wait_pub(ros, "/camera/image_raw")
    rgb = _scene()
    stamp = 42_000_000_007
    msg = array_to_image(rgb, "rgb8", make_header("camera_optical_frame", stamp))
    assert ros.wait_for(lambda: (pub.publish(msg), bool(conf))[1], timeout=10.0, period=0.2)
    m = conf[-1][1]
    assert m.encoding == "32FC1" and stamp_to_ns(m.header.stamp) == stamp and (m.height, m.width) == rgb.shape[:2]
    expected = make_segmenter(SegmentationConfig(backend="color")).segment(rgb)
    got = image_to_array(m)
    np.testing.assert_array_equal(got, expected.score)
    known = np.isfinite(expected.cost_image)
    assert known.any() and (~known).any()
    assert (got[~known] == 0).all() and (got[known] >= SegmentationConfig().color.min_confidence).all()


def test_overlay_only_while_subscribed(ros):
    node = ros.make(SegmentationNode, {"backend": "color"})
    cost = ros.subscribe(Image, COST, SENSOR_QOS)
    pub = _wait_pub(ros, "/camera/image_raw")
    msg = array_to_image(_scene(), "rgb8", make_header("cam", 1))
    assert ros.wait_for(lambda: (pub.publish(msg), bool(cost))[1], timeout=10.0, period=0.2)
    assert node._pub_overlay.get_subscription_count() == 0
    overlay = ros.subscribe(Image, OVERLAY, SENSOR_QOS)
    assert ros.wait_for(lambda: node._pub_overlay.get_subscription_count() > 0, timeout=10.0)
    assert ros.wait_for(lambda: (pub.publish(msg), bool(overlay))[1], timeout=10.0, period=0.2)
    o = overlay[-1][1]
    assert o.encoding == "rgb8" and (o.height, o.width) == (60, 80)
    arr = image_to_array(o)
    np.testing.assert_array_equal(arr[0], _scene()[0])  # unknown sky is left as it is
    assert not np.array_equal(arr[-1], _scene()[-1])  # classified ground is tinted


def test_compressed_input_is_found_without_a_parameter(ros):
    """By default (image_transport auto) the node listens on both camera topics; a camera or bag
    that publishes only CompressedImage is segmented, and the node drops the raw subscription."""
    node = ros.make(SegmentationNode, {"backend": "color"})
    cls = ros.subscribe(Image, CLASS, SENSOR_QOS)
    raw = _wait_pub(ros, "/camera/image_raw")
    pub = _wait_pub(ros, "/camera/image_raw/compressed", CompressedImage)
    assert node._using is None and "waiting for /camera/image_raw or /camera/image_raw/compressed" in str(node._diag.summary())
    msg = rgb_to_compressed(_scene(), make_header("cam", 42), fmt="png")
    assert ros.wait_for(lambda: (pub.publish(msg), bool(cls))[1], timeout=10.0, period=0.2)
    k = cls[-1][1]
    assert stamp_to_ns(k.header.stamp) == 42
    expected = make_segmenter(SegmentationConfig(backend="color")).segment(_scene()).class_image
    np.testing.assert_array_equal(image_to_array(k), expected)
    assert node._using == "compressed" and "/camera/image_raw/compressed (CompressedImage)" in str(node._diag.summary())
    assert ros.wait_for(lambda: raw.get_subscription_count() == 0, timeout=10.0), "the raw subscription stays"
    n = len(cls)  # a raw frame published now reaches no one
    raw.publish(array_to_image(_scene(), "rgb8", make_header("cam", 43)))
    ros.wait_for(lambda: False, timeout=0.5)
    assert len(cls) == n


@pytest.mark.parametrize("transport, other", [("raw", "/camera/image_raw/compressed"), ("compressed", "/camera/image_raw")])
def test_a_chosen_transport_subscribes_to_its_topic_only(ros, transport, other):
    node = ros.make(SegmentationNode, {"backend": "color", "image_transport": transport})
    mine = "/camera/image_raw" if transport == "raw" else "/camera/image_raw/compressed"
    assert ros.wait_for(lambda: ros.probe.count_subscribers(mine) == 1, timeout=10.0)
    assert ros.probe.count_subscribers(other) == 0 and list(node._subs) == [transport]
    with pytest.raises(ParameterError, match="image_transport"):
        ros.make(SegmentationNode, {"backend": "color", "image_transport": "theora"})


def test_bad_input_is_logged_once_per_cause_dropped_and_the_node_keeps_serving(ros):
    node = ros.make(SegmentationNode, {"backend": "color"})
    rec = _Recorder()
    node._log = Throttled(rec, period_s=60.0)
    cost = ros.subscribe(Image, COST, SENSOR_QOS)
    pub = _wait_pub(ros, "/camera/image_raw")
    good = array_to_image(_scene(), "rgb8", make_header("cam", 7))
    unsupported = array_to_image(_scene(), "rgb8", make_header("cam", 1))
    unsupported.encoding = "yuv422"
    zero = Image(header=make_header("cam", 2), height=0, width=0, encoding="rgb8", step=0)
    bad_step = array_to_image(_scene(), "rgb8", make_header("cam", 3))
    bad_step.step = 80 * 3 - 1  # smaller than a row
    short_data = array_to_image(_scene(), "rgb8", make_header("cam", 4))
    short_data.step = 80 * 3 + 4  # padded rows claimed, but the data is not that long
    bads = [unsupported, zero, bad_step, short_data]
    for _ in range(3):
        for m in bads:
            pub.publish(m)
            ros.wait_for(lambda: False, timeout=0.05)
    assert ros.wait_for(lambda: sum(rec_counts(node).values()) >= 12, timeout=10.0), rec_counts(node)
    assert len(rec.lines) == 4, rec.lines  # once per cause, though each came three times
    for needle in ("yuv422", "zero size", "step", "bytes"):
        assert any(needle in line for line in rec.lines), (needle, rec.lines)
    assert not cost, "nothing is published for a bad frame"
    assert ros.wait_for(lambda: (pub.publish(good), bool(cost))[1], timeout=10.0, period=0.2)
    assert stamp_to_ns(cost[-1][1].header.stamp) == 7


def rec_counts(node) -> dict:
    return dict(node._log.counts)


def test_bad_parameter_fails_at_start_up_naming_it(ros):
    with pytest.raises(ParameterError, match="min_score"):
        ros.make(SegmentationNode, {"backend": "color", "min_score": 1.5})
    with pytest.raises(ParameterError, match="backend"):
        ros.make(SegmentationNode, {"backend": "deeplab"})


def test_missing_model_folder_fails_at_start_up(ros, tmp_path):
    with pytest.raises(FileNotFoundError, match="huggingface-cli download"):
        ros.make(SegmentationNode, {"backend": "clipseg", "clipseg.model_path": str(tmp_path / "none")})


def test_clipseg_from_a_folder_through_the_node_parameters(ros, tmp_path):
    folder = testing.save_model_folder(tmp_path / "tiny", testing.tiny_config(image_size=64))
    node = ros.make(
        SegmentationNode,
        {"backend": "clipseg", "prompt_set": "fast", "clipseg.model_path": str(folder), "clipseg.input_size": 64},
    )
    cost = ros.subscribe(Image, COST, SENSOR_QOS)
    cls = ros.subscribe(Image, CLASS, SENSOR_QOS)
    pub = _wait_pub(ros, "/camera/image_raw")
    msg = array_to_image(_scene(45, 70), "rgb8", make_header("camera_optical_frame", 99))
    assert ros.wait_for(lambda: (pub.publish(msg), bool(cost) and bool(cls))[1], timeout=20.0, period=0.3)
    c = cost[-1][1]
    assert stamp_to_ns(c.header.stamp) == 99 and (c.height, c.width) == (45, 70)
    values = image_to_array(c)
    allowed = {0.0, 0.25, 0.75}  # the fast set's classes: stable, high_resistance, granular
    assert set(np.unique(values[~np.isnan(values)]).tolist()) <= allowed
    assert node._segmenter.encoder_calls >= 1
    assert node._segmenter.prompts == ("concrete", "grass", "bush", "dirt")
    assert node._segmenter.runtime == AUTO_CPU_RUNTIME  # clipseg.runtime auto on the CPU: an ONNX Runtime export


def test_the_yaml_params_file_loads_through_rcl(tmp_path):
    """config/segmentation.yaml parses with ROS's own YAML reader and gives the documented config."""

    text = (Path(__file__).resolve().parents[2] / "config" / "segmentation.yaml").read_text()
    assert "min_score: 0.3 " in text
    yaml_path = tmp_path / "segmentation.yaml"  # one value changed, to see that the file is what is read
    yaml_path.write_text(text.replace("min_score: 0.3 ", "min_score: 0.45 "))
    ctx = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(yaml_path)], context=ctx)
    try:
        node = SegmentationNode(context=ctx)
        try:
            # the shipped file runs anywhere (colour backend) and otherwise holds the documented defaults
            assert node._cfg == dataclasses.replace(SegmentationConfig(), min_score=0.45)
            assert node._cfg.backend == "color"
            assert node.get_parameter("clipseg.model_path").value == "~/.cache/splatblox_ros/clipseg-rd64-refined"
            assert len(node.get_parameter("default.prompts").value) == 14
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.slow
def test_console_entry_exits_2_naming_the_missing_model_folder(tmp_path):
    missing = tmp_path / "clipseg-rd64-refined"
    proc = subprocess.run(
        [sys.executable, "-m", "splatblox_ros.nodes.segmentation", "--ros-args", "-p", "backend:=clipseg", "-p", f"clipseg.model_path:={missing}"],
        capture_output=True, text=True, timeout=120, env=dict(os.environ),
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert str(missing) in proc.stderr and "huggingface-cli download CIDAS/clipseg-rd64-refined" in proc.stderr


def test_keeps_only_the_newest_frame_when_segmentation_is_slow(ros):
    """A burst of frames into a slow segmenter: most are skipped, the newest one is served."""

    node = ros.make(SegmentationNode, {"backend": "color"})
    inner = node._segmenter
    calls = []

    class _Slow:
        table = inner.table

        def segment(self, rgb):
            calls.append(1)
            time.sleep(0.25)
            return inner.segment(rgb)

    node._segmenter = _Slow()
    cost = ros.subscribe(Image, COST, SENSOR_QOS)
    pub = _wait_pub(ros, "/camera/image_raw")
    first = array_to_image(_scene(), "rgb8", make_header("cam", 1))
    assert ros.wait_for(lambda: (pub.publish(first), bool(cost))[1], timeout=10.0, period=0.3)
    ros.wait_for(lambda: False, timeout=0.6)  # let any queued warm-up frames finish
    cost.clear()
    n_before = len(calls)
    for k in range(20):  # 20 frames in 0.4 s, each taking 0.25 s to segment
        pub.publish(array_to_image(_scene(), "rgb8", make_header("cam", 100 + k)))
        time.sleep(0.02)
    assert ros.wait_for(lambda: cost and stamp_to_ns(cost[-1][1].header.stamp) == 119, timeout=10.0)
    ros.wait_for(lambda: False, timeout=0.6)
    served = len(calls) - n_before
    assert served <= 6, f"{served} of 20 frames segmented: the node queued a backlog"
    assert stamp_to_ns(cost[-1][1].header.stamp) == 119, "the newest frame is the last one served"
