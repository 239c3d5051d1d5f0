# gsplat_mapper node parameters (ROS 2 params file). Units: metres, seconds, radians unless stated.
# Every field of the core configs is a parameter (<prefix>.<field>); the GSplat ones not listed here
# keep the defaults of splatblox_ros/core/gsplat/config.py (see docs/gsplat_mapper.md).
gsplat_mapper:
  ros__parameters:
    robot: ghost                         # robot preset (config/robots/<name>.yaml): frames and extrinsics
    odometry_topic: /lio_sam/mapping/odometry
    odometry_pose_frame: base            # base | lidar: whose pose the odometry reports
    tf_window_s: 10.0                    # [s] odometry history kept for per-stamp poses
    tf_tolerance_s: 0.06                 # [s] how far a pose lookup may reach past the newest odometry
    odometry_timeout_s: 1.0              # [s] no odometry for this long (wall time): "odometry lost" in /diagnostics
    cost_cloud_max_points: 200000        # [count] most points per gsplat/cost_cloud message (strided)
    camera_timeout_s: 2.0                # [s] no cost image for this long -> /diagnostics warns
    pose_wait_s: 0.5                     # [s] a pair waits this long for odometry at its stamps, then drops
    flush_after_s: 0.2                   # [s] a cost image waiting for a later scan is decided after this
    poll_period_s: 0.02                  # [s] period of the processing timer

    # Synchronisation of cost images with LiDAR scans (core/sync.py)
    sync.tolerance: 0.06                 # [s] largest |t_image - t_scan| of a pair
    sync.history: 3.0                    # [s] scans kept behind the newest one
    sync.max_scans: 40                   # [count] scans kept at most

    # One mapper update (core/traversability/pipeline.py)
    mapper.backend: gsplat               # gsplat (Gaussian splats, the paper) | projected (LiDAR points painted with the cost image)
    mapper.sample_fraction: 1.0          # [0, 1] share of gsplat.samples_per_gaussian drawn per Gaussian; 0 = means only
    mapper.ground_memory: true           # keep the previous ground estimate as prior (LiDAR blind ring near the robot)
    mapper.ground_margin: 1.0            # [m] border around the front region that the ground estimate covers
    mapper.occlusion_check: true         # scan points hidden from the camera behind other scan points get no cost
    mapper.occlusion_cell_deg: 1.5       # [deg] coarse image cell of the occlusion test (about the LiDAR beam spacing)
    mapper.occlusion_margin: 0.5         # [m] depth tolerance of the occlusion test (at least 50 % of the depth)
    mapper.cost_median_px: 3             # [px] median filter of the cost image before painting (0/1: off, else odd): removes specks of a wrong cost (high or low) smaller than about half the square; robust to per-pixel class noise, unlike an opening (docs/gsplat_mapper.md)
    mapper.scan_memory: 10               # [count] recent scans the ESDF's standing-return checks use (traversability.raised_height)

    # Cost volume -> front-region ESDF (core/traversability/cost_esdf.py)
    # The front region F (traversability.front_*) is the robot preset's front_region (config/robots/),
    # shared with esdf_fusion: one setting for both nodes.
    traversability.resolution: 0.05      # [m] grid cell (the paper's 5 cm)
    traversability.height_min: -0.15     # [m] lowest counted point above the local ground (< 0 keeps the ground itself)
    traversability.height_max: 1.5       # [m] highest counted point above the local ground (tree canopy above is ignored)
    traversability.min_opacity: 0.05     # [0, 1] fainter points are ignored
    traversability.full_opacity: 0.5     # [0, 1] points at least this opaque count at full cost, fainter ones weighted o / full_opacity
    traversability.d_max: 3.2            # [m] distance of a zero-cost cell in (1 - c) * d_max (cost 0.75 high-resistance vegetation -> 0.8 m, the inflation edge)
    traversability.lethal_threshold: 0.9 # [0, 1] a cell whose cost reaches this is an obstacle (distance <= 0)
    traversability.fill_holes: 0.05      # [m] unknown cells this close to observed ones take their highest cost
    traversability.fill_unknown: 1.0     # [m] unseen cells of F this close to an observed pliable cell (their nearest observed cell) take its cost, unless the scan shows something taller than that vegetation there (0: off)
    traversability.fill_height_margin: 0.1 # [m] how far a filled cell's scan returns may rise above the nearby vegetation's top
    traversability.fill_speck_size: 0.3  # [m] patches of ground-cost cells narrower than this square do not stop fill_unknown behind them (label noise, ground seen through a gap; 0: off)
    traversability.lethal_min_size: 0.0  # [m] lethal specks narrower than this take the nearest non-lethal cost (0: off; thin shells of the projected backend would go too)
    traversability.lethal_min_height: 0.1 # [m] lethal points this low above the ground count only within lethal_support_radius of a higher lethal point: ground-level "obstacle" pixels alone never make a lethal cell (0: off)
    traversability.lethal_support_radius: 0.3 # [m] how far from a higher lethal point a low one still counts (an obstacle's base)
    traversability.raised_height: 0.15   # [m] a scan return (or a return the volume keeps) this high above the ground stands up: only pliable evidence frees its cell, else unknown (LiDAR decides); and a lethal cell needs a return above lethal_min_height (0: off)
    traversability.pliable_min_cost: 0.6 # [0, 1] lowest cost of pliable vegetation (segmentation classes: ground <= 0.5, high_resistance 0.75)
    traversability.edt_backend: edt      # edt (the `edt` package) | scipy

    # Local ground over F: core/esdf/ground.py's estimate_ground on one scan. Not the same settings as
    # lidar_esdf's esdf.ground.* (its coarse whole-map variant: min_points 1, wall and multipath rejection)
    ground.cell_size: 0.5                # [m] coarse ground lattice spacing
    ground.max_slope_deg: 30.0           # [deg] steepest slope still followed as ground
    ground.low_quantile: 0.05            # [0, 0.5] quantile of a cell's heights taken as its first ground guess
    ground.min_points: 3                 # [count] points a cell needs for a ground value
    ground.ground_tolerance: 0.12        # [m] half-width of the ground inlier band
    ground.fill_radius: 4.0              # [m] unsupported cells take the nearest supported height within this; NaN beyond
    ground.ridge: 0.1                    # [1] plane-fit regulariser

    # The projected backend (mapper.backend: projected)
    projected.voxel_size: 0.05           # [m] one point kept per voxel
    projected.max_points: 400000         # [count] points kept; the oldest go first

    # Gaussian splat core (core/gsplat/config.py): the ones the paper and the issue name
    gsplat.device: cpu                   # torch device: cpu | cuda | cuda:0
    gsplat.num_threads: 1                # [count] torch intra-op threads (0: torch's default); 1 leaves the other cores to the other nodes
    gsplat.rasterizer: auto              # auto | numba | torch: CPU compositing in numba kernels where numba imports (auto), else torch; CUDA always torch (docs/gsplat.md)
    gsplat.max_gaussians: 100000         # [count] active Gaussians at most (the paper's budget)
    gsplat.spawn_resolution: 0.1         # [m] at most one Gaussian spawned per voxel of this size
    gsplat.render_width: 160             # [px] width of rendered and keyframe cost images
    gsplat.render_height: 120            # [px] height of rendered and keyframe cost images
    gsplat.max_iterations: 10            # [count] optimisation iterations per update at most
    gsplat.update_budget_s: 0.2          # [s] time budget of the optimisation per update
    gsplat.samples_per_gaussian: 8       # [count] points drawn per Gaussian at mapper.sample_fraction 1
    gsplat.max_cost_shift: 0.1           # [0, 1] optimised costs stay within this of the cost the LiDAR points measured (1: unbounded; docs/gsplat.md)
    gsplat.cost_estimator: votes         # votes (median of per-view binned votes, robust to wrong views) | mean (running mean); docs/gsplat.md
    gsplat.max_unnamed_share: 0.5        # [0, 1] a Gaussian seen on unknown pixels in more than this share of its views gives no cost: the LiDAR decides there (1: off; docs/gsplat.md)
    gsplat.coverage_target: 0.9          # [alpha, (0, 1)] coverage the optimisation asks of pixels the LiDAR hits
    gsplat.coverage_weight: 1.0          # [0, 100] weight of the coverage shortfall in the loss (0: off)
