# esdf_fusion node parameters (ROS 2 params file). Units: metres, seconds.
esdf_fusion:
  ros__parameters:
    robot: ghost                       # robot preset (config/robots/<name>.yaml): inscribed radius, frames
    odometry_topic: /lio_sam/mapping/odometry
    odometry_pose_frame: base          # base | lidar: whose pose the odometry reports
    odometry_timeout_s: 1.0            # [s] no odometry for this long (wall time): "odometry lost" in /diagnostics
    fusion.window_size: 20.0           # [m] side of the robot-centred output window
    fusion.resolution: 0.05            # [m] output cell size
    # The front region F (fusion.front_*) is the robot preset's front_region (config/robots/),
    # shared with gsplat_mapper: one setting for both nodes.
    fusion.max_gsplat_age: 1.5         # [s] older GSplat ESDFs are ignored (LiDAR fallback, in /diagnostics)
    fusion.max_gsplat_lead: 0.5        # [s] a GSplat ESDF this much newer than the LiDAR ESDF is from before a clock jump: ignored too
    pending_timeout_s: 0.5             # [s] how long a LiDAR ESDF newer than the odometry waits for its pose
    lidar_timeout_s: 1.0               # [s] no LiDAR ESDF for this long (wall time): said in /diagnostics (nothing is fused without one)
    inflation_radius: 0.8              # [m] Nav2 inflation radius (the paper: 0.8 m for every method)
    cost_scaling_factor: 3.0           # [1/m] Nav2 exponential decay
