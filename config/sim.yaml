# Parameters of the `sim` node (splatblox_ros/nodes/sim.py); fields mirror sim.runner.SimConfig.
# Run the other nodes with use_sim_time:=true; the sim node itself runs on the wall clock.
sim:
  ros__parameters:
    scenario: S3               # one of S1, S2, S3, S4, L1, L2, T1 (docs/sim.md)
    seed: 0                    # scenario layout, start pose and sensor-noise seed (>= 0)
    robot: ghost               # robot preset in config/robots/ (ghost, jackal) or a YAML path
    physics_rate_hz: 50.0      # [Hz] physics and command rate; sensor rates must divide it
    lidar_rate_hz: 10.0        # [Hz] OS1 scans; odometry is published at this rate too (LIO-SAM)
    camera_rate_hz: 10.0       # [Hz] camera frames
    lidar_columns: 1024        # OS1 columns per scan: 512, 1024 or 2048
    lidar_range_noise: 0.02    # [m] LiDAR range noise, standard deviation
    start_time_s: 100.0        # [s] simulated time of the first tick (/clock starts here)
    odometry:
      drift_xy: 0.0            # [m/sqrt(m)] translation random walk: std per step = drift_xy * sqrt(step length)
      drift_yaw: 0.0           # [rad/sqrt(m)] heading random walk, likewise
      noise_xy: 0.0            # [m] white position noise std per published pose
      noise_yaw: 0.0           # [rad] white heading noise std per published pose
      scale_std: 0.0           # [1] std of the per-run scale error of the travelled distance (0.005 = 0.5 %)
      yaw_bias_std: 0.0        # [rad/m] std of the per-run heading error per metre travelled
      # splatblox-navbench uses scale 0.005, yaw bias 0.0002, walk 0.003 / 0.0005, noise 0.01 / 0.002 (docs/navbench.md)
    real_time_factor: 1.0      # simulated seconds per wall second at most (0 = as fast as possible)
    cmd_timeout_s: 0.5         # [s] of simulated time after which a stale /cmd_vel counts as zero
    cmd_vel_stamped: false     # subscribe to geometry_msgs/TwistStamped instead of Twist
    compressed_images: false   # publish camera/image_raw/compressed (jpeg) instead of raw rgb8
    odometry_pose_frame: base  # odometry child frame: base (base_link) or lidar (lidar_link)
    publish_ground_truth: true # also publish sim/ground_truth/odometry and class images
