"""Motion compensation of a spinning-LiDAR scan from per-point times.

A 10 Hz scan spans 100 ms; a robot turning at 1 rad/s smears it by 0.1 rad (2 m at 20 m range)
if every point is transformed with one pose. Given the sensor pose at a few knot times across
the scan (looked up from odometry by the node), every point is transformed with the knot poses
on either side of its own time and the two results are blended linearly. Between knots 1/K of a
scan apart the blend's error is about ``r * dtheta^2 / 8`` (< 1 mm at 20 m for 8 knots at 1 rad/s).
"""

from __future__ import annotations

import numpy as np


def knot_times(t_min_ns: int, t_max_ns: int, count: int) -> np.ndarray:
    """``count`` evenly spaced knot times [count] int64 covering [t_min_ns, t_max_ns]."""
    if count < 2 or t_max_ns <= t_min_ns:
        return np.array([t_min_ns], dtype=np.int64)
    return np.linspace(t_min_ns, t_max_ns, count).round().astype(np.int64)


def deskew(
    points_sensor: np.ndarray,
    point_times_ns: np.ndarray,
    knot_times_ns: np.ndarray,
    T_fixed_sensor_knots: np.ndarray,
) -> np.ndarray:
    """Points in the fixed frame, each transformed with the sensor pose at its own time.

    Args:
        points_sensor: [N, 3] float32 points in the sensor frame [m].
        point_times_ns: [N] int64 absolute time of each point [ns].
        knot_times_ns: [K] int64 increasing knot times [ns] (K >= 1); times outside the knot
            span use the nearest knot's pose.
        T_fixed_sensor_knots: [K, 4, 4] float64 sensor poses at the knots (``T_odom_lidar``).

    Returns:
        [N, 3] float32 points in the fixed frame [m].
    """
    p = np.asarray(points_sensor, dtype=np.float64).reshape(-1, 3)
    kt = np.asarray(knot_times_ns, dtype=np.int64).reshape(-1)
    T = np.asarray(T_fixed_sensor_knots, dtype=np.float64).reshape(-1, 4, 4)
    if len(kt) != len(T):
        raise ValueError(f"knot_times_ns has {len(kt)} entries but T_fixed_sensor_knots has {len(T)}")
    if len(kt) == 1:
        return (p @ T[0, :3, :3].T + T[0, :3, 3]).astype(np.float32)
    t = np.asarray(point_times_ns, dtype=np.int64).reshape(-1)
    seg = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
    span = (kt[seg + 1] - kt[seg]).astype(np.float64)
    a = np.clip((t - kt[seg]).astype(np.float64) / np.maximum(span, 1.0), 0.0, 1.0)
    # each point through the two knot poses around it (one matmul per knot pair, not per point)
    R, tr = T[:, :3, :3], T[:, :3, 3]
    p0 = np.einsum("nij,nj->ni", R[seg], p) + tr[seg]
    p1 = np.einsum("nij,nj->ni", R[seg + 1], p) + tr[seg + 1]
    return ((1.0 - a)[:, None] * p0 + a[:, None] * p1).astype(np.float32)
