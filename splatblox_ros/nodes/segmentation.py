"""Node ``segmentation``: camera image -> per-pixel traversability cost and class images.

Subscribes (keep-latest sensor QoS: always the newest frame, never a backlog), by ``image_transport``:
    ``auto`` (default): both ``camera/image_raw`` (sensor_msgs/Image) and ``camera/image_raw/compressed``
    (sensor_msgs/CompressedImage); the first one that delivers a frame is used from then on (logged,
    and ``input`` in /diagnostics), the other subscription is dropped;
    ``raw``: only ``camera/image_raw``; ``compressed``: only ``camera/image_raw/compressed``.
Publishes, with the input's header (stamp and frame) and size:
    ``traversability/cost_image`` (Image 32FC1): cost in [0, 1], NaN where no prompt / rule fits;
    ``traversability/class_image`` (Image mono8): class id (index into ``classes.names``), 255 unknown;
    ``traversability/confidence_image`` (Image 32FC1): confidence of each pixel's class in [0, 1]
    (0 where unknown), published just before the cost image with the same header;
    ``traversability/overlay`` (Image rgb8): class colours over the camera image, computed only
    while someone subscribes (RViz).
Parameters mirror :class:`splatblox_ros.core.segmentation.SegmentationConfig` one to one (see
``config/segmentation.yaml``), plus ``image_transport`` and ``overlay_alpha``.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, Image

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.image import array_to_image, compressed_to_rgb, rgb_from_image
from splatblox_ros.core.checks import check_choice, check_range
from splatblox_ros.core.segmentation import SegmentationConfig, make_segmenter, overlay
from splatblox_ros.ros.diagnostics import OK, Diagnostics
from splatblox_ros.ros.log import Throttled
from splatblox_ros.ros.main import run_node
from splatblox_ros.ros.params import check_device, declare_config
from splatblox_ros.ros.qos import SENSOR_PUB_QOS, SENSOR_QOS

#: image_transport -> the topics it subscribes to, their message type and decoder
TRANSPORTS = {"raw": ("camera/image_raw", Image, rgb_from_image),
              "compressed": ("camera/image_raw/compressed", CompressedImage, compressed_to_rgb)}
TRANSPORT_CHOICES = ("auto", *TRANSPORTS)


def drop_cause(exc: Exception) -> str:
    """A stable key for a kind of bad input: the error text with its numbers blanked out."""
    return f"{type(exc).__name__}: " + re.sub(r"\d+", "#", str(exc))


@dataclass(frozen=True)
class SegmentationIoConfig:
    """Node plumbing.

    Attributes:
        image_transport: which camera topic to subscribe to: ``raw``, ``compressed`` or ``auto`` (both,
            then the first to deliver).
        overlay_alpha: weight of the cost colours in ``traversability/overlay`` [1], [0, 1].
    """

    image_transport: str = "auto"
    overlay_alpha: float = 0.5

    def __post_init__(self) -> None:
        check_choice("image_transport", self.image_transport, TRANSPORT_CHOICES)
        check_range("overlay_alpha", self.overlay_alpha, 0.0, 1.0)


class SegmentationNode(Node):
    NODE_NAME = "segmentation"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        io = declare_config(self, SegmentationIoConfig)
        transport, self._alpha = io.image_transport, io.overlay_alpha
        self._cfg = declare_config(self, SegmentationConfig)
        if self._cfg.backend == "clipseg":
            check_device("clipseg.device", self._cfg.clipseg.device)
        self._segmenter = make_segmenter(self._cfg)  # FileNotFoundError names the model folder
        self._num_classes = len(self._cfg.classes.names)
        self._log = Throttled(self.get_logger())
        self._diag = Diagnostics(self, self.NODE_NAME)
        self._diag.set("backend", self._cfg.backend)
        if self._cfg.backend == "clipseg":
            self._diag.set("clipseg_runtime", self._segmenter.runtime)
        self._pub_cost = self.create_publisher(Image, "traversability/cost_image", SENSOR_PUB_QOS)
        self._pub_class = self.create_publisher(Image, "traversability/class_image", SENSOR_PUB_QOS)
        self._pub_confidence = self.create_publisher(Image, "traversability/confidence_image", SENSOR_PUB_QOS)
        self._pub_overlay = self.create_publisher(Image, "traversability/overlay", SENSOR_PUB_QOS)
        self._using: str | None = None  # the transport in use: chosen, or the first to deliver (auto)
        self._subs = {}
        for name, (topic, msg_type, decode) in TRANSPORTS.items():
            if transport in ("auto", name):
                self._subs[name] = self.create_subscription(
                    msg_type, topic, lambda msg, n=name, d=decode: self._on_image(msg, n, d), SENSOR_QOS)
        topics = " or ".join(self.resolve_topic_name(TRANSPORTS[n][0]) for n in self._subs)
        self._diag.set("input", "waiting for " + topics)
        what = (
            f"{len(self._cfg.prompts.prompts)} prompts ({self._cfg.prompt_set} set), runtime {self._segmenter.runtime}"
            if self._cfg.backend == "clipseg"
            else f"{len(self._cfg.color.rule_names)} colour rules (degraded mode, no CLIPSeg weights)"
        )
        line = f"segmenting {topics} ({transport}) with {self._cfg.backend}: {what}"
        if self._cfg.backend == "color":
            self.get_logger().warning(line + "; for CLIPSeg set backend:=clipseg and clipseg.model_path")
        else:
            self.get_logger().info(line)

    def _on_image(self, msg: Image | CompressedImage, transport: str, decode) -> None:
        if self._using is None:  # the first frame decides (image_transport auto): keep its topic, drop the other
            self._using = transport
            for name in [n for n in self._subs if n != transport]:
                self.destroy_subscription(self._subs.pop(name))
            topic = self.resolve_topic_name(TRANSPORTS[transport][0])
            self._diag.set("input", f"{topic} ({type(msg).__name__})")
            self.get_logger().info(f"using {topic} ({type(msg).__name__}): its first frame arrived")
        elif transport != self._using:  # a frame already queued on the dropped subscription
            return
        t0 = time.perf_counter()
        self._diag.tick("image")
        try:
            rgb = decode(msg)
            result = self._segmenter.segment(rgb)
        except (ConversionError, ValueError, RuntimeError) as exc:  # bad frame, or the model failed on it
            cause = drop_cause(exc)
            self._log.warn(cause, f"dropping camera frame (frame '{msg.header.frame_id}'): {exc}")
            self._diag.drop(type(exc).__name__)
            return
        t1 = time.perf_counter()
        self._pub_confidence.publish(array_to_image(result.score, "32FC1", msg.header))  # before the cost: the mapper pairs on it
        self._pub_cost.publish(array_to_image(result.cost_image, "32FC1", msg.header))
        self._pub_class.publish(array_to_image(result.class_image, "mono8", msg.header))
        if self._pub_overlay.get_subscription_count() > 0:
            self._pub_overlay.publish(
                array_to_image(overlay(rgb, result.class_image, self._num_classes, self._alpha), "rgb8", msg.header)
            )
        t2 = time.perf_counter()
        self._diag.timing("segment", (t1 - t0) * 1e3)
        self._diag.timing("publish", (t2 - t1) * 1e3)
        self._diag.tick("cost_image")
        self._diag.status(OK, f"segmenting with {self._cfg.backend}")


def main(args=None) -> int:
    return run_node(SegmentationNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
