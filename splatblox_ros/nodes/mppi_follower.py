"""Node ``mppi_follower``: Nav2-style MPPI on ``fused_costmap`` (any OccupancyGrid) toward
``goal_pose`` or along ``waypoints``; publishes ``cmd_vel`` at ``controller_frequency``.

A thin shell: messages are converted (``splatblox_ros.convert``), the ROS-free
:class:`~splatblox_ros.core.mppi.MppiController` decides, the result is converted and published.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.node import Node
from visualization_msgs.msg import MarkerArray

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.navigation import (
    goal_from_pose_stamped,
    path_msg,
    poses_from_path,
    rollout_markers,
    twist_from_odometry_msg,
    twist_msg,
)
from splatblox_ros.convert.occupancy import costmap_to_occupancy, occupancy_to_grid
from splatblox_ros.convert.time import make_header, stamp_to_ns
from splatblox_ros.core.checks import check_range
from splatblox_ros.core.costmap import costs_from_occupancy
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi import FollowerState, Goal, GoalRejected, MppiConfig, MppiController, RobotState
from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.tf import TransformError
from splatblox_ros.core.transforms import yaw_of
from splatblox_ros.ros.diagnostics import ERROR, OK, WARN, Diagnostics
from splatblox_ros.ros.log import Throttled
from splatblox_ros.ros.main import run_node
from splatblox_ros.ros.params import ParameterError, declare_config
from splatblox_ros.ros.qos import COMMAND_QOS, MAP_QOS, ODOMETRY_QOS
from splatblox_ros.ros.tf import RosTfBuffer

# Goals: reliable and volatile, so RViz's goal tool (a volatile publisher) matches; a latched
# (transient-local) publisher matches too.
GOAL_SUB_QOS = COMMAND_QOS

_LEVEL = {
    FollowerState.IDLE: OK,
    FollowerState.FOLLOWING: OK,
    FollowerState.REACHED: OK,
    FollowerState.RECOVERING: WARN,
    FollowerState.FAILED: ERROR,
}


@dataclass(frozen=True)
class FollowerNodeConfig:
    """The node's own parameters (ROS I/O: the controller core never sees them).

    Attributes:
        controller_frequency: [Hz] rate of the control timer and of ``cmd_vel`` (Nav2's
            controller_server default 20); the controller measures the elapsed time from the stamps.
        use_twist_stamped: publish geometry_msgs/TwistStamped (frame base_link) instead of Twist.
        visualize_rollouts: candidate rollouts on ``mppi/rollouts`` (when subscribed); 0 = none.
    """

    controller_frequency: float = 20.0
    use_twist_stamped: bool = False
    visualize_rollouts: int = 50

    def __post_init__(self) -> None:
        check_range("controller_frequency", self.controller_frequency, 0.0, 1000.0, lo_open=True)
        check_range("visualize_rollouts", self.visualize_rollouts, 0, 100000)


@dataclass(frozen=True)
class GlobalCostmapIoConfig:
    """The node's own ``global_costmap.*`` parameter beside the core's (``GlobalCostmapConfig``).

    Attributes:
        publish_rate_hz: [Hz] rate of ``mppi/global_costmap`` while someone subscribes.
    """

    publish_rate_hz: float = 1.0

    def __post_init__(self) -> None:
        check_range("publish_rate_hz", self.publish_rate_hz, 0.0, 100.0, lo_open=True)


class MppiFollowerNode(Node):
    NODE_NAME = "mppi_follower"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        self._cfg = declare_config(self, MppiConfig)
        self._node_cfg = declare_config(self, FollowerNodeConfig)
        global_io = declare_config(self, GlobalCostmapIoConfig, "global_costmap")
        try:
            robot = load_robot(self._cfg.robot)
        except (FileNotFoundError, ValueError) as exc:
            raise ParameterError(f"parameter 'robot': {exc}") from exc
        self._ctrl = MppiController(self._cfg, robot)
        self._tf = RosTfBuffer(self, robot)
        self._log = Throttled(self.get_logger())
        self._diag = Diagnostics(self, self.NODE_NAME)
        self._diag.add_source(self._tf.diagnostics)
        self._diag.expect("costmap", self._cfg.costmap_timeout_s, "fused_costmap (zero command)")
        self._frame = self._tf.fixed_frame
        self._twist = np.zeros(3)
        self._n_events = 0
        self._unchecked: list[Goal] = []  # goals no costmap covered yet: checked when one does
        cmd_type = TwistStamped if self._node_cfg.use_twist_stamped else Twist
        self._pub_cmd = self.create_publisher(cmd_type, "cmd_vel", COMMAND_QOS)
        self._pub_plan = self.create_publisher(Path, "mppi/plan", MAP_QOS)
        self._pub_optimal = self.create_publisher(Path, "mppi/optimal_path", MAP_QOS)
        self._pub_rollouts = self.create_publisher(MarkerArray, "mppi/rollouts", MAP_QOS)
        self._pub_global = self.create_publisher(OccupancyGrid, "mppi/global_costmap", MAP_QOS)
        if self._cfg.global_costmap.enabled:
            self._global_timer = self.create_timer(1.0 / global_io.publish_rate_hz, self._on_global_timer)
        self._sub_costmap = self.create_subscription(OccupancyGrid, "fused_costmap", self._on_costmap, MAP_QOS)
        self._sub_goal = self.create_subscription(PoseStamped, "goal_pose", self._on_goal, GOAL_SUB_QOS)
        self._sub_waypoints = self.create_subscription(Path, "waypoints", self._on_waypoints, GOAL_SUB_QOS)
        odom_topic = self.get_parameter("odometry_topic").value
        self._sub_twist = self.create_subscription(Odometry, odom_topic, self._on_odometry, ODOMETRY_QOS)
        self._timer = self.create_timer(1.0 / self._node_cfg.controller_frequency, self._on_timer)
        self.get_logger().info(
            f"MPPI {self._cfg.batch_size} x {self._cfg.time_steps} rollouts, model '{self._ctrl.model.name}', robot "
            f"'{robot.name}', critics {list(self._cfg.critics)}, {self._node_cfg.controller_frequency} Hz"
        )

    # ------------------------------------------------------------------------------ inputs
    def _on_costmap(self, msg: OccupancyGrid) -> None:
        self._diag.tick("costmap")
        try:
            occ = occupancy_to_grid(msg)
        except ConversionError as exc:
            self._log.warn("bad_costmap", f"dropping fused_costmap: {exc}")
            self._diag.drop("bad_costmap")
            return
        if msg.header.frame_id and msg.header.frame_id != self._frame:
            self._log.warn("costmap_frame", f"dropping fused_costmap in frame '{msg.header.frame_id}': expected '{self._frame}'")
            self._diag.drop("costmap_frame")
            return
        grid = Grid2D(costs_from_occupancy(occ.data), occ.origin, occ.resolution, occ.z)
        self._ctrl.set_costmap(grid, stamp_to_ns(msg.header.stamp))
        self._check_late_goals(grid)

    def _check_late_goals(self, grid: Grid2D) -> None:
        """A goal given before a costmap covered it (none yet, or beyond the window) is checked as
        soon as one does: one inside a rigid obstacle ends the mission, said like a rejection."""
        if not self._unchecked:
            return
        inside = grid.index_of(np.array([[g.x, g.y] for g in self._unchecked]))[2]
        ready = [g for g, ok in zip(self._unchecked, inside) if ok]
        self._unchecked = [g for g, ok in zip(self._unchecked, inside) if not ok]
        for g in ready:
            try:
                self._ctrl.check_goal(g)
            except GoalRejected as exc:
                self._unchecked = []
                self._diag.drop("goal_rejected")
                self.get_logger().error(f"goal rejected (now that the costmap covers it), mission cancelled: {exc}")
                self._ctrl.cancel(self._now())
                return

    def _uncovered(self, goals: list[Goal]) -> list[Goal]:
        """The goals the current costmap does not cover (so set_goal could not check them)."""
        view = self._ctrl.costmap
        if view is None:
            return list(goals)
        inside = view.grid.index_of(np.array([[g.x, g.y] for g in goals]))[2]
        return [g for g, ok in zip(goals, inside) if not ok]

    def _on_odometry(self, msg: Odometry) -> None:
        try:
            self._twist = twist_from_odometry_msg(msg)
        except ConversionError as exc:
            self._log.warn("bad_twist", f"ignoring odometry twist: {exc}")

    def _to_fixed(self, frame: str, T: np.ndarray) -> Goal:
        """A pose in ``frame`` as a Goal in the fixed frame (robot frames use the newest pose)."""
        if frame and frame != self._frame:
            stamp = self._tf.buffer.latest_stamp_ns
            if stamp is None:
                raise TransformError(f"no odometry yet to place a goal given in '{frame}'")
            T = self._tf.lookup(self._frame, frame, stamp) @ T
        return Goal(float(T[0, 3]), float(T[1, 3]), float(yaw_of(T)))

    def _on_goal(self, msg: PoseStamped) -> None:
        try:
            frame, _, T = goal_from_pose_stamped(msg)
            goal = self._to_fixed(frame, T)
            self._ctrl.set_goal(goal, self._now())
            self._unchecked = self._uncovered([goal])
        except (ConversionError, TransformError, GoalRejected) as exc:
            self.get_logger().error(f"goal rejected: {exc}")
            self._diag.drop("goal_rejected")
            return
        self.get_logger().info(f"new goal ({goal.x:.2f}, {goal.y:.2f}, yaw {goal.yaw:.2f}) in '{self._frame}'")

    def _on_waypoints(self, msg: Path) -> None:
        try:
            frame, poses = poses_from_path(msg)
            goals = [self._to_fixed(frame, T) for T in poses]
            # intermediate waypoints are positions only; the last one keeps its heading
            goals = [Goal(g.x, g.y) for g in goals[:-1]] + goals[-1:]
            self._ctrl.set_waypoints(goals, self._now())
            self._unchecked = self._uncovered(goals)
        except (ConversionError, TransformError, GoalRejected) as exc:
            self.get_logger().error(f"waypoints rejected: {exc}")
            self._diag.drop("waypoints_rejected")
            return
        self.get_logger().info(f"{len(goals)} waypoints, final ({goals[-1].x:.2f}, {goals[-1].y:.2f})")

    # ------------------------------------------------------------------------------ control
    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def _robot_state(self) -> RobotState | None:
        stamp = self._tf.buffer.latest_stamp_ns
        if stamp is None:
            return None
        T = self._tf.lookup(self._frame, self._tf.base_frame, stamp)
        vx, vy, wz = self._twist
        return RobotState(float(T[0, 3]), float(T[1, 3]), float(yaw_of(T)), vx, vy, wz, stamp)

    def _on_timer(self) -> None:
        now = self._now()
        try:
            state = self._robot_state()
        except TransformError as exc:
            self._log.warn("tf", f"no robot pose: {exc}")
            state = None
        if state is None:
            cmd, reason = np.zeros(3), "no odometry yet"
            info = None
            if self._ctrl.state in (FollowerState.FOLLOWING, FollowerState.RECOVERING):
                self._log.warn("no_odom", "zero command: no odometry yet")
        else:
            try:
                cmd, info = self._ctrl.compute(state, now)
                reason = info.reason
            except Exception as exc:  # noqa: BLE001 - a controller fault must still stop the robot; logged
                self._log.error("controller_error", f"zero command: controller error {type(exc).__name__}: {exc}")
                self._diag.drop("controller_error")
                cmd, info, reason = np.zeros(3), None, f"controller error: {exc}"
        self._publish_cmd(cmd, now)
        if info is not None:
            self._publish_visuals(info, now)
            self._diag.timing("control_loop", info.loop_ms)
            self._diag.set("costmap_age [s]", f"{info.costmap_age_s:.2f}")
            self._diag.set("odom_age [s]", f"{info.odom_age_s:.2f}")
            self._diag.set("dist_to_goal [m]", f"{info.dist_to_goal:.2f}")
            self._diag.set("recoveries", str(info.recoveries))
            self._diag.set("route_switches", str(self._ctrl.route_switches))  # guide-path hysteresis let a new route in
            if info.freeze_reason:
                self._diag.set("last_freeze", info.freeze_reason)
        state_name = self._ctrl.state
        self._diag.set("state", state_name.value)
        self._diag.set("reason", reason)
        self._diag.tick("cmd_vel")
        self._diag.status(_LEVEL[state_name] if "stale" not in reason else WARN, f"{state_name.value}: {reason}")
        for ev in self._ctrl.events[self._n_events :]:  # new events since the last cycle
            if ev.kind == "safety_stop":  # its reason carries the age, so it changes every cycle: throttled per cause
                self._log.warn(f"safety_stop:{ev.detail.split(' (')[0]}", f"{ev.kind}: {ev.detail}")
            elif ev.kind in ("freeze", "failed"):  # rclpy: one severity per call site
                self.get_logger().warning(f"{ev.kind}: {ev.detail}")
            else:
                self.get_logger().info(f"{ev.kind}: {ev.detail}")
        self._n_events = len(self._ctrl.events)

    def _publish_cmd(self, cmd: np.ndarray, now: int) -> None:
        header = make_header(self._tf.base_frame, now) if self._node_cfg.use_twist_stamped else None
        self._pub_cmd.publish(twist_msg(cmd, header))

    def _on_global_timer(self) -> None:
        """The global costmap, only while someone listens (it is large: 1200 x 1200 cells by default)."""
        grid = self._ctrl.global_costmap
        if grid is not None and self._pub_global.get_subscription_count():
            self._pub_global.publish(costmap_to_occupancy(grid, make_header(self._frame, self._now())))

    def _publish_visuals(self, info, now: int) -> None:
        header = make_header(self._frame, now)
        if info.plan is not None and self._pub_plan.get_subscription_count():
            self._pub_plan.publish(path_msg(info.plan, header))
        if info.optimal_path is not None and self._pub_optimal.get_subscription_count():
            self._pub_optimal.publish(path_msg(info.optimal_path, header))
        if info.result is not None and self._node_cfg.visualize_rollouts and self._pub_rollouts.get_subscription_count():
            self._pub_rollouts.publish(rollout_markers(info.result.rollout_sample(self._node_cfg.visualize_rollouts), header))


def main(args=None) -> int:
    return run_node(MppiFollowerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
