"""Node ``lidar_esdf``: LiDAR scans + odometry -> a rolling 360-degree ESDF (``lidar_esdf/esdf``,
the ESDF slice PointCloud2 of DESIGN.md) and its Nav2-convention costmap (``lidar_esdf/costmap``).

A thin shell over ``core.pipeline.LidarStep`` (the step navbench and ``splatblox-frame`` run too):
convert the cloud, look up the sensor pose at the scan stamp (and across the scan when it carries
a per-point ``t``), integrate, publish the robot-centred window and its costmap. Every scan is
integrated; the ESDF and the costmap are computed only while someone subscribes. Bad input never
stops the node: clouds without x/y/z or without one finite point are dropped (throttled warning);
a scan whose stamp has no pose yet waits (``ros.pending``: up to 4 scans, ``pending_timeout_s``)
and is retried; a scan older than the last one resets the map (logged), and so does time going
backwards (``ros.tf``: a looped bag), which also drops the scans waiting.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.esdf import esdf_to_cloud
from splatblox_ros.convert.occupancy import costmap_to_occupancy
from splatblox_ros.convert.pointcloud import cloud_fields, cloud_to_array, xyz_from_cloud
from splatblox_ros.convert.time import make_header, stamp_to_ns
from splatblox_ros.core.checks import check_range
from splatblox_ros.core.esdf import LidarEsdfConfig, knot_times
from splatblox_ros.core.pipeline import LidarStep
from splatblox_ros.core.tf import ExtrapolationError, TransformError
from splatblox_ros.ros.diagnostics import OK, WARN, Diagnostics
from splatblox_ros.ros.log import Throttled
from splatblox_ros.ros.main import run_node
from splatblox_ros.ros.params import declare_config, declare_inflation, declare_robot
from splatblox_ros.ros.pending import PendingPose
from splatblox_ros.ros.qos import MAP_QOS, SENSOR_QOS
from splatblox_ros.ros.tf import RosTfBuffer


@dataclass
class _Scan:
    """A converted scan waiting for (or getting) its pose."""

    points: np.ndarray  # [N, 3] float32, sensor frame
    times_ns: np.ndarray | None  # [N] int64 absolute point times, or None
    stamp_ns: int
    frame: str

    @property
    def newest_ns(self) -> int:
        """The newest stamp it needs a pose for (the end of the sweep when it is deskewed)."""
        return self.stamp_ns if self.times_ns is None else max(self.stamp_ns, int(self.times_ns.max()))


@dataclass(frozen=True)
class LidarEsdfIoConfig:
    """Node plumbing.

    Attributes:
        pending_timeout_s: how long a scan waits for odometry at its stamp [s], [0, 10].
        publish_size: side of the robot-centred window published on ``lidar_esdf/esdf`` [m], [0, 1000]
            (0: the whole map).
        scan_timeout_s: no scan for this long -> ``/diagnostics`` warns [s], [0.05, 3600].
    """

    pending_timeout_s: float = 0.5
    publish_size: float = 20.0
    scan_timeout_s: float = 1.0

    def __post_init__(self) -> None:
        check_range("pending_timeout_s", self.pending_timeout_s, 0.0, 10.0, unit="s")
        check_range("publish_size", self.publish_size, 0.0, 1000.0, unit="m", hint="0: the whole map")
        check_range("scan_timeout_s", self.scan_timeout_s, 0.05, 3600.0, unit="s")


class LidarEsdfNode(Node):
    NODE_NAME = "lidar_esdf"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        self._robot = declare_robot(self)
        cfg = declare_config(self, LidarEsdfConfig, "esdf")
        inflation = declare_inflation(self, self._robot)
        io = declare_config(self, LidarEsdfIoConfig)
        pending_timeout_s, scan_timeout_s = io.pending_timeout_s, io.scan_timeout_s
        self.step = LidarStep(cfg, self._robot.height, io.publish_size, inflation)
        self._tf = RosTfBuffer(self, self._robot)
        self._tf.add_reset_listener(self.step.mapper.reset)
        self._log = Throttled(self.get_logger())
        self._diag = Diagnostics(self, self.NODE_NAME)
        self._diag.add_source(self._tf.diagnostics)
        self._diag.expect("points", scan_timeout_s, "LiDAR scan")
        self._pending = PendingPose(self, self._tf, self._diag, self._log, self._integrate, pending_timeout_s,
                                    capacity=4, what="scan", period_s=0.02)
        self._pub_esdf = self.create_publisher(PointCloud2, "lidar_esdf/esdf", MAP_QOS)
        self._pub_costmap = self.create_publisher(OccupancyGrid, "lidar_esdf/costmap", MAP_QOS)
        self._sub_points = self.create_subscription(PointCloud2, "ouster/points", self._on_points, SENSOR_QOS)
        c = self.step.mapper.cfg
        self.get_logger().info(
            f"LiDAR ESDF {c.size_x} x {c.size_y} m at {c.resolution} m, obstacle band "
            f"{c.min_obstacle_height}..{c.max_obstacle_height:.2f} m above local ground, robot '{self._robot.name}'"
        )

    # ------------------------------------------------------------------ input
    def _on_points(self, msg: PointCloud2) -> None:
        self._diag.tick("points")
        stamp = stamp_to_ns(msg.header.stamp)
        try:
            xyz = xyz_from_cloud(msg, skip_nans=False)
            times = None
            if "t" in cloud_fields(msg):  # Ouster: ns since the scan's stamp
                times = stamp + cloud_to_array(msg)["t"].astype(np.int64)
        except ConversionError as exc:
            self._drop("bad_cloud", f"dropping cloud at {stamp} ns: {exc}")
            return
        finite = np.isfinite(xyz).all(axis=1) & (np.abs(xyz).sum(axis=1) > 0)  # (0, 0, 0): no return
        if not finite.any():
            self._drop("empty_cloud", f"dropping cloud at {stamp} ns: no finite point among {len(xyz)}")
            return
        last = self.step.mapper.last_stamp_ns
        if last is not None and stamp < last:
            self._pending.clear()  # time went backwards: what waits belongs to the old timeline
        scan = _Scan(xyz, times, stamp, msg.header.frame_id or self._tf.lidar_frame)
        self._pending.offer(scan, scan.newest_ns)

    def _integrate(self, scan: _Scan) -> bool:
        """Integrate and publish (True); False: dropped. ``ExtrapolationError``: its pose is not there (yet)."""
        last = self.step.mapper.last_stamp_ns
        t0 = time.perf_counter()
        fixed = self._tf.fixed_frame
        try:
            T = self._tf.lookup(fixed, scan.frame, scan.stamp_ns)
            # the published window is centred on the robot: its pose is needed too (a cloud already in
            # odom needs no pose to integrate, but still one to publish)
            centre = self._tf.lookup(fixed, self._tf.base_frame, scan.stamp_ns)[:2, 3]
            knots = T_knots = None
            if scan.times_ns is not None:
                t_lo, t_hi = int(scan.times_ns.min()), int(scan.times_ns.max())
                if t_hi > t_lo:
                    knots = knot_times(t_lo, t_hi, self.step.mapper.cfg.deskew_knots)
                    T_knots = np.stack([self._tf.lookup(fixed, scan.frame, int(t)) for t in knots])  # K lookups
        except ExtrapolationError:
            raise  # the pending queue decides: wait for the odometry or drop
        except TransformError as exc:
            self._drop(type(exc).__name__, f"dropping scan at {scan.stamp_ns} ns: {exc}")
            return False
        try:
            stats = self.step.integrate(scan.points, T, scan.stamp_ns, scan.times_ns, knots, T_knots)
        except ValueError as exc:
            self._drop("bad_scan", f"dropping scan at {scan.stamp_ns} ns: {exc}")
            return False
        if stats.reset:
            self.get_logger().warning(
                f"scan stamp {scan.stamp_ns} ns is {(last - scan.stamp_ns) / 1e9:.3f} s before the previous scan "
                "(bag loop?): LiDAR ESDF map reset"
            )
        for stage, ms in stats.timings_ms.items():
            self._diag.timing(stage, ms)
        self._diag.set("obstacle_points", stats.n_obstacle)
        self._diag.set("cleared_cells", stats.n_cleared_cells)
        self._publish(scan.stamp_ns, centre)
        self._diag.timing("total", (time.perf_counter() - t0) * 1e3)
        self._diag.status(OK, "integrating scans")
        return True

    # ------------------------------------------------------------------ output
    def _publish(self, stamp_ns: int, centre: np.ndarray) -> None:
        want_esdf = self._pub_esdf.get_subscription_count() > 0
        want_cost = self._pub_costmap.get_subscription_count() > 0
        if not (want_esdf or want_cost):
            return
        t0 = time.perf_counter()
        # the map stays 360 deg and large; what goes on the wire is the robot-centred window that
        # consumers (fusion, follower) use: a 40 m map is 10 MB per slice, the 20 m window 2.5 MB
        esdf = self.step.esdf(centre)
        self._diag.timing("esdf", (time.perf_counter() - t0) * 1e3)
        header = make_header(self._tf.fixed_frame, stamp_ns)
        if want_esdf:
            self._pub_esdf.publish(esdf_to_cloud(esdf, header))
            self._diag.tick("esdf")
        if want_cost:
            self._pub_costmap.publish(costmap_to_occupancy(self.step.costmap(esdf), header))
            self._diag.tick("costmap")

    def _drop(self, cause: str, message: str) -> None:
        self._log.warn(cause, message)
        self._diag.drop(cause)
        self._diag.status(WARN, message)


def main(args=None) -> int:
    return run_node(LidarEsdfNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
