# mppi_follower node parameters (ROS 2 params file). Units: metres, seconds, radians.
# Every key except the odometry/tf ones and the node's own (controller_frequency, use_twist_stamped,
# visualize_rollouts: FollowerNodeConfig in nodes/mppi_follower.py) mirrors a field of splatblox_ros.core.mppi.MppiConfig
# (defaults shown); names and defaults follow Nav2's MPPI controller where it has the parameter.
# Velocity and acceleration limits come from the robot preset (config/robots/<robot>.yaml).
mppi_follower:
  ros__parameters:
    robot: ghost                       # robot preset (the same in every node's YAML): footprint, limits, motion model, frames
    odometry_topic: /lio_sam/mapping/odometry   # pose (tf buffer) and twist (velocity) of the robot
    odometry_pose_frame: base          # base | lidar: whose pose the odometry reports
    tf_window_s: 10.0                  # [s] odometry history kept
    tf_tolerance_s: 0.06               # [s] how far past the newest odometry a lookup may reach
    odometry_timeout_s: 1.0            # [s] no odometry for this long (wall time): "odometry lost" in /diagnostics
    motion_model: ""                   # "" = the preset's; diff_drive | omni
    controller_frequency: 20.0         # [Hz] control rate (cmd_vel)
    time_steps: 56                     # [steps] rollout length (horizon = time_steps * model_dt)
    model_dt: 0.05                     # [s] rollout step
    batch_size: 2000                   # rollouts per iteration
    iteration_count: 1                 # optimizer iterations per control cycle
    vx_std: 0.2                        # [m/s] sampling noise std of vx
    vy_std: 0.2                        # [m/s] sampling noise std of vy (omni only)
    wz_std: 0.4                        # [rad/s] sampling noise std of wz
    temperature: 0.3                   # softmax temperature (lower = greedier)
    gamma: 0.015                       # control-cost weight (Nav2's gamma; higher = smoother, slower)
    regenerate_noises: false           # fresh noise each iteration (false: one set, as Nav2's default)
    seed: 0                            # noise generator seed
    critics: [constraint, cost, goal, goal_angle, path_align, path_follow, path_angle, prefer_forward]  # active critics (+ twirling for omni)
    xy_goal_tolerance: 0.25            # [m] final goal position tolerance
    yaw_goal_tolerance: 0.25           # [rad] final goal heading tolerance (goals with a heading)
    waypoint_tolerance: 0.5            # [m] an intermediate waypoint counts as visited this close
    costmap_timeout_s: 1.0             # [s] an older costmap gives a zero command
    odom_timeout_s: 0.5                # [s] older odometry gives a zero command
    use_twist_stamped: false           # publish TwistStamped (frame base_link) instead of Twist
    visualize_rollouts: 50             # candidate rollouts on mppi/rollouts (when subscribed); 0 = none
    constraint.cost_weight: 4.0        # ConstraintCritic: velocity beyond the limits
    constraint.cost_power: 1
    cost.cost_weight: 3.81             # CostCritic: costmap cost (normalised by 254) along the rollout
    cost.cost_power: 1
    cost.consider_footprint: true      # footprint-aware collision (yaw-binned), not only the centre
    cost.collision_cost: 1000000.0     # added to a colliding rollout (lethal under the footprint, inscribed centre)
    cost.critical_cost: 300.0          # per point whose footprint touches near_collision_cost
    cost.near_collision_cost: 253      # [cost 0..253] "near collision" footprint cost
    cost.near_goal_distance: 0.5       # [m] only collisions are scored this close to the goal
    cost.unknown_cost: 200             # [cost 0..254] cost of unknown cells and off-map points (254 = collision)
    cost.trajectory_point_step: 2      # score every n-th rollout point
    cost.footprint_yaw_bins: 16        # footprint orientations precomputed over [0, pi)
    goal.cost_weight: 5.0              # GoalCritic: mean distance to the final goal
    goal.cost_power: 1
    goal.threshold_to_consider: 1.4    # [m] applied within this distance of the goal
    goal_angle.cost_weight: 3.0        # GoalAngleCritic: heading error to the goal's yaw
    goal_angle.cost_power: 1
    goal_angle.threshold_to_consider: 0.5   # [m]
    path_align.cost_weight: 14.0       # PathAlignCritic: mean distance of rollout points to the guide path
    path_align.cost_power: 1
    path_align.max_path_occupancy_ratio: 0.05  # skip when this fraction of the local path is in collision
    path_align.trajectory_point_step: 4
    path_align.threshold_to_consider: 0.5      # [m] not applied this close to the goal
    path_align.local_path_length: 3.0          # [m] path ahead checked for occupancy
    path_follow.cost_weight: 5.0       # PathFollowCritic: rollout end to a path point ahead
    path_follow.cost_power: 1
    path_follow.offset_from_furthest: 5        # [path points, one costmap cell apart]
    path_follow.threshold_to_consider: 1.4     # [m]
    path_angle.cost_weight: 2.0        # PathAngleCritic: heading toward a path point ahead
    path_angle.cost_power: 1
    path_angle.offset_from_furthest: 4         # [path points]
    path_angle.threshold_to_consider: 0.5      # [m]
    path_angle.max_angle_to_furthest: 1.0      # [rad] applied when the robot faces away more than this
    path_angle.mode: 0                         # 0 forward preference, 1 no direction preference
    prefer_forward.cost_weight: 5.0    # PreferForwardCritic: reverse motion
    prefer_forward.cost_power: 1
    prefer_forward.threshold_to_consider: 0.5  # [m]
    twirling.cost_weight: 10.0         # TwirlingCritic: mean |wz| (omni robots)
    twirling.cost_power: 1
    planner.replan_rate_hz: 2.0        # [Hz] guide path replanning rate
    planner.downsample: 2              # plan on a grid this many times coarser (2: 10 cm on a 5 cm costmap)
    planner.cost_penalty: 3.0          # edge cost = length * (1 + cost_penalty * cost / 252)
    planner.near_collision_penalty: 10.0 # added to that factor where every footprint orientation is near collision (0: centre cost only)
    planner.allow_unknown: true        # the guide path may cross unknown cells
    planner.unknown_cost: 150          # [cost 0..252] of an unknown cell for the planner
    planner.any_angle: true            # straighten the grid path by line of sight (Theta*-like)
    planner.smoothing_window: 0.0      # [m] moving-average window on the path (0 = none)
    planner.start_escape_radius: 0.3   # [m] free cells this close let a robot in an inscribed band plan out
    planner.switch_ratio: 0.8          # hysteresis: a new route to the same goal replaces the current one only when it costs < this x the current one (or that one is blocked); 1.0 = always replace
    planner.block_horizon: 3.0         # [m] only a blocking cell this close along the current route blocks it; farther ones cost as unknown (0: the whole route)
    global_costmap.enabled: true       # plan the guide path on a rolling global costmap fed with every fused_costmap (false: on the latest costmap only)
    global_costmap.size: 120.0         # [m] side of the square global costmap (a 100 m mission with margins)
    global_costmap.resolution: 0.1     # [m] its cells (local cells are max-pooled into them)
    global_costmap.coarse_resolution: 0.5  # [m] far-route search grid beyond the local window (a whole multiple of resolution)
    global_costmap.recentre_margin: 5.0    # [m] the local window (and the final goal, where both fit) stay this far inside the border
    global_costmap.coarse_replan_distance: 1.0  # [m] the coarse search beyond the window is redone once the window moved this far (0 = every replan)
    global_costmap.publish_rate_hz: 1.0    # [Hz] mppi/global_costmap rate while subscribed
    freeze.freeze_time_s: 10.0         # [s] no progress this long = frozen (the paper's 10 s)
    freeze.min_progress: 0.5           # [m] the remaining distance must shrink this much per freeze_time_s
    freeze.stuck_radius: 0.3           # [m] frozen within this radius = "stuck", else "oscillating"
    freeze.max_recoveries: 3           # recoveries per goal/waypoint before the state becomes failed
    freeze.backup_distance: 0.4        # [m] recovery back-up distance (skipped if the footprint behind collides)
    freeze.backup_speed: 0.2           # [m/s] back-up speed
    freeze.rotate_tolerance: 0.3       # [rad] recovery rotation ends this close to the plan heading
    freeze.recovery_timeout_s: 6.0     # [s] longest recovery phase
