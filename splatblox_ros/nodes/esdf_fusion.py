"""Node ``esdf_fusion``: GSplat ESDF in the front region + LiDAR ESDF elsewhere -> ``/fused_esdf``
(ESDF slice PointCloud2, the public output) and ``/fused_costmap`` (Nav2-convention OccupancyGrid).

A thin shell over ``core.pipeline.FusionStep``, the step navbench and ``splatblox-frame`` run too.

Runs once per LiDAR ESDF (its rate), with the robot pose at that ESDF's stamp; a LiDAR ESDF newer
than the odometry waits for it (``ros.pending``: the newest one, ``pending_timeout_s``). When time
goes backwards (a looped bag: ``ros.tf``) the GSplat ESDF and a waiting LiDAR ESDF of the old
timeline are forgotten; a GSplat ESDF from the future is stale anyway (``fusion.max_gsplat_lead``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.esdf import esdf_from_cloud, esdf_to_cloud
from splatblox_ros.convert.occupancy import costmap_to_occupancy
from splatblox_ros.convert.time import make_header, stamp_to_ns
from splatblox_ros.core.checks import check_range
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.tf import ExtrapolationError, TransformError
from splatblox_ros.ros.diagnostics import OK, WARN, Diagnostics
from splatblox_ros.ros.log import Throttled
from splatblox_ros.ros.main import run_node
from splatblox_ros.ros.params import declare_config, declare_front_config, declare_inflation, declare_robot
from splatblox_ros.ros.pending import PendingPose
from splatblox_ros.ros.qos import MAP_QOS
from splatblox_ros.ros.tf import RosTfBuffer


@dataclass
class _LidarEsdf:
    """A converted LiDAR ESDF waiting for (or getting) the robot pose at its stamp."""

    grid: Grid2D  # [rows, cols] float32 m, odom
    stamp_ns: int
    frame: str  # its header's frame (the output's)


@dataclass(frozen=True)
class FusionIoConfig:
    """Node plumbing.

    Attributes:
        pending_timeout_s: how long a LiDAR ESDF waits for odometry at its stamp [s], [0, 10].
        lidar_timeout_s: no LiDAR ESDF for this long -> ``/diagnostics`` warns [s], [0.05, 3600].
    """

    pending_timeout_s: float = 0.5
    lidar_timeout_s: float = 1.0

    def __post_init__(self) -> None:
        check_range("pending_timeout_s", self.pending_timeout_s, 0.0, 10.0, unit="s")
        check_range("lidar_timeout_s", self.lidar_timeout_s, 0.05, 3600.0, unit="s")


class EsdfFusionNode(Node):
    NODE_NAME = "esdf_fusion"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        # The DDS participant exists from here. /diagnostics and every input and output get their
        # endpoints before the cores are imported (scipy, edt: about a second of CPU on a loaded
        # machine), so a restarted node is discovered and matched meanwhile instead of after (issue
        # #20's "back within 5 s"). Nothing is published, and no input is taken, before rclpy.spin,
        # that is before the node is complete.
        self._diag = Diagnostics(self, self.NODE_NAME)
        self._robot = declare_robot(self)
        self._tf = RosTfBuffer(self, self._robot)
        self._tf.add_reset_listener(self._on_time_reset)
        io = declare_config(self, FusionIoConfig)
        pending_timeout_s, lidar_timeout_s = io.pending_timeout_s, io.lidar_timeout_s
        self._log = Throttled(self.get_logger())
        self._diag.add_source(self._tf.diagnostics)
        # never queue stale work: the newest LiDAR ESDF replaces one still waiting (capacity 1)
        self._pending = PendingPose(self, self._tf, self._diag, self._log, self._fuse, pending_timeout_s,
                                    capacity=1, what="lidar_esdf/esdf", period_s=0.1)
        self._gsplat: Grid2D | None = None
        self._gsplat_stamp: int | None = None
        self._pub_esdf = self.create_publisher(PointCloud2, "fused_esdf", MAP_QOS)
        self._pub_costmap = self.create_publisher(OccupancyGrid, "fused_costmap", MAP_QOS)
        self._sub_gsplat = self.create_subscription(PointCloud2, "gsplat/esdf", self._on_gsplat, MAP_QOS)
        self._sub_lidar = self.create_subscription(PointCloud2, "lidar_esdf/esdf", self._on_lidar, MAP_QOS)

        # the cores, imported once the endpoints exist (see above)
        from splatblox_ros.core.fusion import FusionConfig  # noqa: PLC0415 - the cores: after the endpoints
        from splatblox_ros.core.pipeline import FusionStep  # noqa: PLC0415 - the cores: after the endpoints

        self.step = FusionStep(declare_front_config(self, FusionConfig, "fusion", self._robot),
                               declare_inflation(self, self._robot))
        self._diag.expect("lidar_esdf", lidar_timeout_s, "LiDAR ESDF (nothing is published without one)")  # from here, complete
        cfg = self.step.cfg
        self.get_logger().info(
            f"fusing gsplat/esdf (front {cfg.front_depth} x {cfg.front_width} m) with lidar_esdf/esdf, "
            f"window {cfg.window_size} m at {cfg.resolution} m, robot '{self._robot.name}'"
        )

    def _on_gsplat(self, msg: PointCloud2) -> None:
        try:
            self._gsplat = esdf_from_cloud(msg)
        except ConversionError as exc:
            self._log.warn("bad_gsplat", f"dropping gsplat/esdf: {exc}")
            self._diag.drop("bad_gsplat")
            return
        self._gsplat_stamp = stamp_to_ns(msg.header.stamp)
        self._diag.tick("gsplat_esdf")

    def _on_time_reset(self) -> None:
        self._gsplat = self._gsplat_stamp = None

    def _on_lidar(self, msg: PointCloud2) -> None:
        self._diag.tick("lidar_esdf")
        stamp = stamp_to_ns(msg.header.stamp)
        try:
            lidar = _LidarEsdf(esdf_from_cloud(msg), stamp, msg.header.frame_id or self._tf.fixed_frame)
        except ConversionError as exc:
            self._drop("ConversionError", f"dropping lidar_esdf/esdf at {stamp} ns: {exc}")
            return
        self._pending.offer(lidar, stamp)

    def _fuse(self, lidar: _LidarEsdf) -> bool:
        """Fuse and publish (True); False: dropped. ``ExtrapolationError``: the pose is not there (yet)."""
        t0 = time.perf_counter()
        stamp = lidar.stamp_ns
        try:
            T_odom_base = self._tf.lookup(self._tf.fixed_frame, self._tf.base_frame, stamp)
        except ExtrapolationError:
            raise  # the pending queue decides: wait for the odometry or drop
        except TransformError as exc:
            self._drop(type(exc).__name__, f"dropping lidar_esdf/esdf at {stamp} ns: {exc}")
            return False
        fused = self.step(lidar.grid, stamp, self._gsplat, self._gsplat_stamp, T_odom_base)
        res = fused.fusion
        header = make_header(lidar.frame, stamp)
        self._pub_esdf.publish(esdf_to_cloud(res.esdf, header))
        self._pub_costmap.publish(costmap_to_occupancy(fused.costmap, header))
        self._diag.timing("fuse", (time.perf_counter() - t0) * 1e3)
        self._diag.tick("fused_esdf")
        self._diag.set("front_gsplat_fraction", f"{res.stats['front_gsplat_fraction']:.2f}")
        age = (stamp - self._gsplat_stamp) / 1e9 if self._gsplat_stamp is not None else float("nan")
        self._diag.set("gsplat_age [s]", f"{age:.2f}")
        if res.reason:
            self._diag.status(WARN, f"LiDAR fallback: {res.reason}")
        else:
            self._diag.status(OK, "fusing GSplat and LiDAR ESDFs")
        return True

    def _drop(self, cause: str, message: str) -> None:
        self._log.warn(cause, message)
        self._diag.drop(cause)


def main(args=None) -> int:
    return run_node(EsdfFusionNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
