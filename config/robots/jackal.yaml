# Clearpath Jackal UGV (differential drive). Units: metres, seconds, radians.
name: jackal
footprint: {length: 0.50, width: 0.50}        # [m]
height: 0.45                                  # [m]
motion_model: diff_drive                      # vx and wz only
limits:
  vx_max: 1.0
  vx_min: -0.5
  vy_max: 0.0
  wz_max: 1.8
  ax_max: 1.5
  ay_max: 0.0
  az_max: 3.0
frames: {base: base_link, lidar: lidar_link, lidar_alias: os_sensor, camera: camera_optical_frame}
extrinsics:
  T_base_lidar: {xyz: [0.0, 0.0, 0.40], rpy: [0.0, 0.0, 0.0]}
  T_base_camera: {xyz: [0.22, 0.0, 0.30], rpy: [-1.5707963267948966, 0.0, -1.5707963267948966]}
camera: {width: 640, height: 480, hfov_deg: 100.0, D: [-0.08, 0.012, 0.0, 0.0, 0.0], rate_hz: 10.0}
lidar: {beams: 32, columns: 1024, vfov_deg: 45.0, rate_hz: 10.0, min_range: 0.3, max_range: 60.0}
# The front region F (robot frame) the GSplat mapper decides and the fusion takes from it, one setting
# for both nodes: width across, depth ahead of base_link, rear behind it (covers the footprint) [m].
front_region: {width: 8.0, depth: 4.0, rear: 1.0}
