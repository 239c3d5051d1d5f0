# lidar_esdf node parameters (ROS 2 params file). Units: metres, seconds, degrees where named.
# Every esdf.* key mirrors a field of splatblox_ros.core.esdf.LidarEsdfConfig (defaults shown).
lidar_esdf:
  ros__parameters:
    robot: ghost                       # robot preset (config/robots/<name>.yaml): height (obstacle band), inscribed radius, frames, extrinsics
    odometry_topic: /lio_sam/mapping/odometry   # LIO-SAM odometry (BEST_EFFORT)
    odometry_pose_frame: base          # base | lidar: whose pose the odometry reports
    tf_window_s: 10.0                  # [s] odometry history kept for pose lookups
    tf_tolerance_s: 0.06               # [s] how far past the newest odometry a lookup may reach
    odometry_timeout_s: 1.0            # [s] no odometry for this long (wall time): "odometry lost" in /diagnostics
    scan_timeout_s: 1.0                # [s] no scan for this long (wall time): "no LiDAR scan" in /diagnostics
    pending_timeout_s: 0.5             # [s] a scan whose stamp has no pose yet waits this long, then is dropped
    publish_size: 20.0                 # [m] side of the robot-centred window published (0: the whole map)
    inflation_radius: 0.8              # [m] Nav2 inflation radius of lidar_esdf/costmap (the paper: 0.8 m)
    cost_scaling_factor: 3.0           # [1/m] Nav2 exponential cost decay
    esdf.size_x: 40.0                  # [m] rolling window extent along x (odom)
    esdf.size_y: 40.0                  # [m] rolling window extent along y (odom)
    esdf.resolution: 0.05              # [m] cell size
    esdf.recenter_distance: 2.0        # [m] sensor offset from the window centre that moves the window
    esdf.min_range: 0.5                # [m] nearer returns are dropped (the robot's own body)
    esdf.max_range: 60.0               # [m] farther returns are dropped
    esdf.min_obstacle_height: 0.15     # [m] lowest obstacle height above the local ground (the simulator's rocks that the Ghost hit stood 0.20-0.22 m: docs/lidar_esdf.md)
    esdf.max_obstacle_height: 0.0      # [m] highest; 0 = robot height from the preset + height_margin
    esdf.height_margin: 0.5            # [m] added to the robot height when max_obstacle_height is 0
    esdf.azimuth_bins: 720             # [1] sectors of the free-space clearing (0.5 deg)
    esdf.clear_erode_bins: 1           # [1] a sector's obstacle limit also applies to this many neighbours each side
    esdf.clear_block_points: 2         # [1] a sector clears up to its k-th nearest obstacle return (stray returns do not blind it)
    esdf.clear_margin: 0.1             # [m] no clearing this close in front of an obstacle return
    esdf.clear_max_range: 30.0         # [m] no clearing beyond this range
    esdf.log_odds_hit: 0.85            # [1] log-odds added to a cell with an obstacle return
    esdf.log_odds_miss: -0.5           # [1] log-odds added to a cell a beam crossed (< 0)
    esdf.log_odds_min: -2.0            # [1] clamp (how free a cell can get)
    esdf.log_odds_max: 2.0             # [1] clamp: a removed obstacle clears in ceil(2.0 / 0.5) = 4 scans
    esdf.occupied_threshold: 0.0       # [1] cells above it are obstacles
    esdf.ground_weight_max: 5.0        # [scans] the ground map's running mean saturates here
    esdf.edt_threads: 1                # [1] threads of the distance transform
    esdf.deskew_knots: 8               # [1] pose knots across a scan for motion compensation (per-point t)
    esdf.ground.cell_size: 0.5         # [m] ground height lattice (a whole multiple of esdf.resolution)
    esdf.ground.max_slope_deg: 30.0    # [deg] steepest slope still followed as ground
    esdf.ground.low_quantile: 0.05     # [1] quantile of a cell's heights taken as its first ground guess
    esdf.ground.min_points: 1          # [1] points a ground cell needs
    esdf.ground.ground_tolerance: 0.12 # [m] ground inlier band half-width; wall-rejection height
    esdf.ground.fill_radius: 4.0       # [m] ground is interpolated this far from cells where it was seen
    esdf.ground.ridge: 0.1             # [1] plane-fit regulariser (fraction of a cell's spread)
    esdf.ground.column_size: 0.1       # [m] vertical columns for wall rejection
    esdf.ground.support_radius: 1.0    # [m] neighbourhood whose slope-consistent low returns support a cell's ground
    esdf.ground.min_support: 5         # [1] returns a cell's lowest band needs to sit below a supported neighbour (multipath rejection); 1 = off
