"""``gsplat_mapper`` node: cost images + LiDAR -> Gaussian cost volume -> front-region traversability ESDF.

Subscribes (relative names, remap with ``--ros-args -r``):
    ``ouster/points`` (PointCloud2), ``traversability/cost_image`` (Image 32FC1),
    ``camera/camera_info`` (CameraInfo), odometry (``odometry_topic`` parameter, see ros.tf),
    ``traversability/confidence_image`` (Image 32FC1, optional: with the cost image's stamp it weighs
    each pixel's cost as evidence; without one every pixel counts fully).
Publishes:
    ``gsplat/esdf`` (ESDF slice PointCloud2, odom, stamped with the scan's stamp),
    ``gsplat/cost_cloud`` (x, y, z, cost, opacity; only while subscribed),
    ``gsplat/rendered_cost`` (Image 32FC1 of the current view; only while subscribed),
    ``/diagnostics``.

Each cost image is paired with the LiDAR scan closest in time (``core.sync``); the newest pair is
processed on the node's timer, older ones are never queued. Poses come from odometry at each
message's own stamp; a pair newer than the odometry waits for it (``ros.pending``: the newest one,
``pose_wait_s``). The algorithm is ``core.pipeline.make_traversability_mapper``'s
``TraversabilityMapper``, with the scan in odom as ``core.pipeline.scan_in_odom`` gives it; this
file only converts and publishes.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, PointCloud2

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.camera_info import camera_from_info
from splatblox_ros.convert.esdf import esdf_to_cloud
from splatblox_ros.convert.image import array_to_image, image_to_array
from splatblox_ros.convert.pointcloud import xyz_from_cloud, xyz_to_cloud
from splatblox_ros.convert.time import make_header, stamp_to_ns
from splatblox_ros.core.sync import NearestScanSync, Pair, SyncConfig
from splatblox_ros.core.tf import ExtrapolationError, TransformError
from splatblox_ros.ros.diagnostics import OK, WARN, Diagnostics
from splatblox_ros.ros.log import Throttled
from splatblox_ros.ros.main import run_node
from splatblox_ros.ros.params import check_device, declare_config, declare_front_config, declare_robot
from splatblox_ros.ros.pending import PendingPose
from splatblox_ros.ros.qos import MAP_QOS, SENSOR_BUFFER_QOS, SENSOR_PUB_QOS, SENSOR_QOS
from splatblox_ros.ros.tf import RosTfBuffer

if TYPE_CHECKING:
    from splatblox_ros.core.camera import CameraModel

#: Confidence images kept by stamp for pairing with their cost image (the segmentation publishes both together).
CONFIDENCE_KEPT = 8

#: Scans are only stored on receipt, but an update blocks the executor for a few hundred ms: keep
#: the scans that arrive meanwhile so the next cost image still finds its nearest one.


@dataclass(frozen=True)
class MapperIoConfig:
    """Node plumbing.

    Attributes:
        cost_cloud_max_points: most points in one ``gsplat/cost_cloud`` message (evenly strided), [1, 10^7].
        camera_timeout_s: no cost image for this long -> ``/diagnostics`` warns [s], (0, 3600].
        pose_wait_s: how long a pair waits for odometry at its stamps [s], [0, 10].
        flush_after_s: a cost image waiting for a later scan is decided after this long [s], [0, 10].
        poll_period_s: period of the processing timer [s], [0.001, 1].
    """

    cost_cloud_max_points: int = 200_000
    camera_timeout_s: float = 2.0
    pose_wait_s: float = 0.5
    flush_after_s: float = 0.2
    poll_period_s: float = 0.02

    def __post_init__(self) -> None:
        if not (isinstance(self.cost_cloud_max_points, int) and 1 <= self.cost_cloud_max_points <= 10_000_000):
            raise ValueError(f"cost_cloud_max_points must be in [1, 10000000], got {self.cost_cloud_max_points}")
        for name, lo, hi in (("camera_timeout_s", 1e-3, 3600.0), ("pose_wait_s", 0.0, 10.0),
                             ("flush_after_s", 0.0, 10.0), ("poll_period_s", 1e-3, 1.0)):
            v = getattr(self, name)
            if not (np.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{name} must be in [{lo}, {hi}] s, got {v}")


class _Drop(Exception):
    """A pair that cannot be used; ``reason`` is the diagnostics key."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class GSplatMapperNode(Node):
    NODE_NAME = "gsplat_mapper"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        # The DDS participant exists from here. /diagnostics and every input and output get their
        # endpoints before the cores are imported and built (torch, numba, scipy, the kernels' warm-up:
        # seconds of CPU on a loaded machine), so a restarted node is discovered and matched meanwhile
        # instead of after (issue #20's "back within 5 s"). Nothing is published, and no input is taken,
        # before rclpy.spin, that is before the node is complete.
        self._diag = Diagnostics(self, self.NODE_NAME)
        self.io = declare_config(self, MapperIoConfig)
        robot = declare_robot(self)
        sync_cfg = declare_config(self, SyncConfig, "sync")
        self._tf = RosTfBuffer(self, robot)
        self._tf.add_reset_listener(self._on_time_reset)
        self._log = Throttled(self.get_logger())
        self._diag.add_source(self._tf.diagnostics)
        self._sync: NearestScanSync[Image, PointCloud2] = NearestScanSync(sync_cfg, on_drop=self._on_sync_drop)
        self._camera: CameraModel | None = None
        self._camera_key: tuple | None = None
        # the newest pair, tried on this node's timer only (an update takes hundreds of ms: never in a callback)
        self._pending: PendingPose[Pair[Image, PointCloud2]] = PendingPose(
            self, self._tf, self._diag, self._log, self._try_pair, self.io.pose_wait_s, capacity=1, what="cost image",
            period_s=None, deferred=True)
        self._waiting_since = 0.0
        self._last_image_wall: float | None = None
        self._updates = 0
        self._optimised = 0  # updates in which the splat optimisation ran at least one iteration
        self._stops: Counter[str] = Counter()  # updates per reason the optimisation stopped (OptimiseStats.stop)

        self._pub_esdf = self.create_publisher(PointCloud2, "gsplat/esdf", MAP_QOS)
        self._pub_cloud = self.create_publisher(PointCloud2, "gsplat/cost_cloud", SENSOR_PUB_QOS)
        self._pub_render = self.create_publisher(Image, "gsplat/rendered_cost", SENSOR_PUB_QOS)
        self._sub_points = self.create_subscription(PointCloud2, "ouster/points", self._on_points, SENSOR_BUFFER_QOS)
        self._sub_cost = self.create_subscription(Image, "traversability/cost_image", self._on_cost, SENSOR_QOS)
        self._confidence: dict[int, Image] = {}  # the latest confidence images by stamp (the segmentation's weights)
        self._sub_confidence = self.create_subscription(Image, "traversability/confidence_image", self._on_confidence,
                                                        SENSOR_BUFFER_QOS)
        self._sub_info = self.create_subscription(CameraInfo, "camera/camera_info", self._on_info, SENSOR_QOS)
        # wall clock: the waits it checks are wall time, and a frozen /clock must not stop processing
        self._timer = self.create_timer(self.io.poll_period_s, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))

        # the cores, imported once the endpoints exist (see above)
        from splatblox_ros.core.esdf.ground import GroundConfig  # noqa: PLC0415 - scipy: after the endpoints
        from splatblox_ros.core.gsplat.config import GSplatConfig  # noqa: PLC0415 - torch, numba: after the endpoints
        from splatblox_ros.core.pipeline import LocalMapConfig, make_traversability_mapper, scan_in_odom  # noqa: PLC0415 - the cores: after the endpoints
        from splatblox_ros.core.traversability import TraversabilityConfig  # noqa: PLC0415 - scipy: after the endpoints
        from splatblox_ros.core.traversability.pipeline import MapperConfig  # noqa: PLC0415 - the cores: after the endpoints
        from splatblox_ros.core.traversability.volume import ProjectedVolumeConfig  # noqa: PLC0415 - the cores: after the endpoints

        mapper_cfg = declare_config(self, MapperConfig, "mapper")
        gsplat_cfg = declare_config(self, GSplatConfig, "gsplat")
        check_device("gsplat.device", gsplat_cfg.device)
        trav_cfg = declare_front_config(self, TraversabilityConfig, "traversability", robot)
        ground_cfg = declare_config(self, GroundConfig, "ground")
        projected_cfg = declare_config(self, ProjectedVolumeConfig, "projected")
        self._scan_in_odom = scan_in_odom  # the callbacks' view of the core imported here
        self.mapper = make_traversability_mapper(LocalMapConfig(mapper=mapper_cfg, gsplat=gsplat_cfg, traversability=trav_cfg,
                                                                ground=ground_cfg, projected=projected_cfg))
        self._start_wall = time.monotonic()  # the camera timeout counts from here, the node complete
        self._free_since = self._start_wall  # end of the last update (see _waited_s)
        self._diag.set("backend", mapper_cfg.backend)
        self._diag.status(WARN, "waiting for cost images")
        self.get_logger().info(
            f"gsplat_mapper: backend {mapper_cfg.backend}, front region {trav_cfg.front_width} x {trav_cfg.front_depth} m "
            f"at {trav_cfg.resolution} m, d_max {trav_cfg.d_max} m, lethal >= {trav_cfg.lethal_threshold}")

    # -- callbacks: a few lines each ---------------------------------------------------------------
    def _on_info(self, msg: CameraInfo) -> None:
        key = (msg.width, msg.height, tuple(msg.k), tuple(msg.d), msg.distortion_model)
        if key == self._camera_key:
            return
        try:
            self._camera, self._camera_key = camera_from_info(msg), key
        except (ConversionError, ValueError) as exc:
            self._log.warn("bad_camera_info", f"dropping camera info: {exc}")

    def _on_points(self, msg: PointCloud2) -> None:
        self._diag.tick("scan")
        self._offer(self._sync.add_scan(stamp_to_ns(msg.header.stamp), msg))

    def _on_cost(self, msg: Image) -> None:
        self._diag.tick("cost_image")
        self._last_image_wall = time.monotonic()
        self._offer(self._sync.add_image(stamp_to_ns(msg.header.stamp), msg))
        if self._sync.waiting:
            self._waiting_since = time.monotonic()

    def _on_time_reset(self) -> None:
        """Time went backwards (``ros.tf``): the scans and the waiting image are of the old timeline (the
        pending pair is dropped by ``ros.pending``)."""
        self._sync.reset()

    def _on_confidence(self, msg: Image) -> None:
        self._confidence[stamp_to_ns(msg.header.stamp)] = msg
        while len(self._confidence) > CONFIDENCE_KEPT:
            self._confidence.pop(next(iter(self._confidence)))

    def _on_sync_drop(self, reason: str, stamp_ns: int) -> None:
        self._diag.drop(reason)
        if reason == "no_scan_within_tolerance":
            self._log.warn(reason, f"cost image at {stamp_ns * 1e-9:.3f} s has no LiDAR scan within "
                                   f"{self._sync.cfg.tolerance} s: dropped")

    def _offer(self, pair: Pair | None) -> None:
        if pair is not None:
            self._pending.offer(pair, max(pair.scan_stamp_ns, pair.image_stamp_ns))

    def _waited_s(self, since: float, now: float) -> float:
        """How long something has waited while this node was free to take its inputs.

        During an update no subscription callback runs (one executor thread), so a scan that arrived
        meanwhile is still queued: waiting time counts from the end of the last update.
        """
        return now - max(since, self._free_since)

    def _on_timer(self) -> None:
        now = time.monotonic()
        if self._sync.waiting and self._waited_s(self._waiting_since, now) > self.io.flush_after_s:
            self._offer(self._sync.flush())
        self._check_camera(now)
        self._pending.poll()

    def _try_pair(self, pair: Pair[Image, PointCloud2]) -> bool:
        """One update (True); False: dropped. ``ExtrapolationError``: a pose is not there (yet)."""
        try:
            self._process(pair)
        except _Drop as drop:
            self._diag.drop(drop.reason)
            self._log.warn(drop.reason, f"dropping cost image at {pair.image_stamp_ns * 1e-9:.3f} s: {drop}")
            return False
        return True

    def _check_camera(self, now: float) -> None:
        last = self._last_image_wall if self._last_image_wall is not None else self._start_wall
        if now - last > self.io.camera_timeout_s:
            self._diag.status(WARN, f"no cost image for {now - last:.1f} s: nothing new published (fusion uses LiDAR)")

    # -- one update --------------------------------------------------------------------------------
    def _pose(self, target: str, source: str, stamp_ns: int) -> np.ndarray:
        try:
            return self._tf.lookup(target, source, stamp_ns)
        except ExtrapolationError:
            raise  # the pending pair waits for the odometry, or is dropped (ros.pending)
        except TransformError as exc:
            raise _Drop("unknown_frame", str(exc)) from exc

    def _inputs(self, pair: Pair[Image, PointCloud2]):
        """Convert and check one pair: (points_odom, cost image, camera, T_odom_base, T_odom_cam)."""
        camera = self._camera
        if camera is None:
            raise _Drop("no_camera_info", "no camera info received yet")
        image, scan = pair.image, pair.scan
        try:
            cost = image_to_array(image)
            points_lidar = xyz_from_cloud(scan)
        except ConversionError as exc:
            raise _Drop("bad_message", str(exc)) from exc
        if cost.ndim != 2 or cost.dtype.kind != "f":
            raise _Drop("bad_cost_image", f"cost image must be 32FC1, got encoding '{image.encoding}'")
        if cost.shape != (camera.height, camera.width):
            raise _Drop("size_mismatch", f"cost image is {cost.shape[1]}x{cost.shape[0]} but camera info says "
                                         f"{camera.width}x{camera.height}")
        fixed = self._tf.fixed_frame
        T_odom_lidar = self._pose(fixed, scan.header.frame_id, pair.scan_stamp_ns)
        T_odom_base = self._pose(fixed, self._tf.base_frame, pair.scan_stamp_ns)
        T_odom_cam = self._pose(fixed, image.header.frame_id, pair.image_stamp_ns)
        return self._scan_in_odom(points_lidar, T_odom_lidar), np.ascontiguousarray(cost, dtype=np.float32), camera, T_odom_base, T_odom_cam

    def _confidence_for(self, stamp_ns: int, shape: tuple[int, int]) -> np.ndarray | None:
        """The confidence image with the cost image's stamp ([H, W] float32), or None (every pixel counts fully)."""
        msg = self._confidence.get(stamp_ns)
        if msg is None:
            return None
        try:
            conf = image_to_array(msg)
        except ConversionError as exc:
            self._log.warn("bad_confidence_image", f"confidence image ignored: {exc}")
            return None
        if conf.shape != shape or conf.dtype.kind != "f":
            self._log.warn("bad_confidence_image", f"confidence image ignored: {conf.shape} {conf.dtype}, cost image {shape}")
            return None
        return np.ascontiguousarray(conf, dtype=np.float32)

    def _process(self, pair: Pair[Image, PointCloud2]) -> None:
        points_odom, cost, camera, T_odom_base, T_odom_cam = self._inputs(pair)
        confidence = self._confidence_for(pair.image_stamp_ns, cost.shape)
        self._diag.set("confidence_weighted", confidence is not None)
        try:
            up = self.mapper.update(points_odom, pair.scan_stamp_ns, T_odom_base, cost, camera, T_odom_cam,
                                     confidence_image=confidence)
        except (ValueError, RuntimeError) as exc:  # torch raises RuntimeError on bad shapes/devices
            raise _Drop("update_failed", str(exc)) from exc
        finally:
            self._free_since = time.monotonic()
        t0 = time.perf_counter()
        header = make_header(self._tf.fixed_frame, pair.scan_stamp_ns)
        self._pub_esdf.publish(esdf_to_cloud(up.grids.esdf, header))
        try:  # the optional outputs: a failure there must not cost the ESDF or the node
            if self._pub_cloud.get_subscription_count() > 0:
                stride = max(1, -(-len(up.xyz) // self.io.cost_cloud_max_points))
                self._pub_cloud.publish(xyz_to_cloud(up.xyz[::stride], header, cost=up.cost[::stride],
                                                     opacity=up.opacity[::stride]))
            if self._pub_render.get_subscription_count() > 0:
                rendered = self.mapper.volume.render_cost(camera, T_odom_cam)
                if rendered is not None:
                    self._pub_render.publish(array_to_image(np.ascontiguousarray(rendered, dtype=np.float32), "32FC1",
                                                            pair.image.header))
        except (ConversionError, ValueError, RuntimeError) as exc:
            self._diag.drop("optional_output_failed")
            self._log.warn("optional_output_failed", f"cost cloud / rendered cost not published: {exc}")
        self._record(pair, up, 1e3 * (time.perf_counter() - t0))

    def _record(self, pair: Pair, up, publish_ms: float) -> None:
        self._updates += 1
        self._optimised += up.iterations > 0
        if up.optimise_stop:
            self._stops[up.optimise_stop] += 1
        if up.iterations == 0 and np.isfinite(up.optimise_next_ms):
            self._diag.timing("optimise_skipped_needed", up.optimise_next_ms)  # what the smallest iteration was predicted to take
        self._diag.tick("update")
        for stage, ms in up.timings_ms.items():
            self._diag.timing(stage, ms)
        self._diag.timing("publish", publish_ms)
        latency_ms = (self.get_clock().now().nanoseconds - pair.scan_stamp_ns) * 1e-6
        self._diag.timing("latency_scan_to_publish", latency_ms)
        self._diag.set("gaussians_active", up.size)
        self._diag.set("cost_points", len(up.xyz))
        self._diag.set("optimise_iterations", up.iterations)
        self._diag.set("optimise_stop", up.optimise_stop)
        self._diag.set("updates", self._updates)
        self._diag.set("updates_optimised", self._optimised)
        self._diag.set("optimise_stops", " ".join(f"{k}:{v}" for k, v in sorted(self._stops.items())))
        self._diag.set("pair_dt_ms", f"{pair.dt_ns * 1e-6:.1f}")
        self._diag.status(OK, "ok")


def main(args=None) -> int:
    return run_node(GSplatMapperNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
