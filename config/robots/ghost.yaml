# Ghost Robotics Vision 60 quadruped. Units: metres, seconds, radians.
name: ghost
footprint: {length: 0.85, width: 0.54}        # [m] rectangle centred on base_link
height: 0.65                                  # [m] top of the body above the ground
motion_model: omni                            # omnidirectional velocity commands (vx, vy, wz)
limits:
  vx_max: 1.0        # [m/s]
  vx_min: -0.4       # [m/s] reverse
  vy_max: 0.5        # [m/s] lateral, |vy| <= vy_max
  wz_max: 1.2        # [rad/s]
  ax_max: 1.5        # [m/s^2]
  ay_max: 1.0        # [m/s^2]
  az_max: 2.5        # [rad/s^2]
frames: {base: base_link, lidar: lidar_link, lidar_alias: os_sensor, camera: camera_optical_frame}
extrinsics:
  # base_link -> LiDAR (Ouster OS1-32 on the back plate, x forward) and camera optical frame.
  T_base_lidar: {xyz: [0.10, 0.0, 0.45], rpy: [0.0, 0.0, 0.0]}
  T_base_camera: {xyz: [0.38, 0.0, 0.35], rpy: [-1.5707963267948966, 0.0, -1.5707963267948966]}
camera: {width: 640, height: 480, hfov_deg: 100.0, D: [-0.08, 0.012, 0.0, 0.0, 0.0], rate_hz: 10.0}
lidar: {beams: 32, columns: 1024, vfov_deg: 45.0, rate_hz: 10.0, min_range: 0.3, max_range: 60.0}
# The front region F (robot frame) the GSplat mapper decides and the fusion takes from it, one setting
# for both nodes: width across, depth ahead of base_link, rear behind it (covers the footprint) [m].
front_region: {width: 8.0, depth: 4.0, rear: 1.0}
