"""The odometry tf buffer against an analytic trajectory: a 5 m circle at 1 m/s, odometry at 10 Hz."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.tf import ADDED, DROPPED, RESET, ExtrapolationError, FrameLookupError, OdometryTfBuffer
from splatblox_ros.core.transforms import apply, invert, make_transform, pose2d, quat_to_rot, rot_to_quat, yaw_of

R, V = 5.0, 1.0
W = V / R


def circle(t: float) -> np.ndarray:
    """T_odom_base on the circle at time t [s]: heading tangent to the circle."""
    a = W * t
    return pose2d(R * np.sin(a), R * (1 - np.cos(a)), a)


def _buffer(child="base_link") -> OdometryTfBuffer:
    buf = OdometryTfBuffer("odom", child, window_ns=20_000_000_000, tolerance_ns=50_000_000)
    for k in range(101):  # 10 s at 10 Hz
        buf.add_odometry(k * 100_000_000, circle(k * 0.1))
    return buf


def _angle(Ta, Tb) -> float:
    Rr = Ta[:3, :3].T @ Tb[:3, :3]
    return float(np.degrees(np.arccos(np.clip((np.trace(Rr) - 1) / 2, -1, 1))))


def test_interpolation_between_samples_is_sub_millimetre():
    buf = _buffer()
    for t in np.linspace(0.0, 10.0, 997):
        T = buf.lookup("odom", "base_link", int(round(t * 1e9)))
        ref = circle(t)
        # chord error of linear interpolation on a 5 m circle with 0.1 m steps: 0.1^2/(8*5) = 0.25 mm
        assert np.linalg.norm(T[:3, 3] - ref[:3, 3]) < 1e-3
        assert _angle(T, ref) < 0.01


def test_composes_static_frames_and_inverse():
    buf = _buffer()
    T_base_lidar = make_transform(None, (0.1, 0.0, 0.45))
    T_base_cam = pose2d(0.38, 0.0, 0.0, 0.35) @ make_transform(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]]))
    buf.add_static("base_link", "lidar_link", T_base_lidar)
    buf.add_static("base_link", "camera_optical_frame", T_base_cam)
    buf.add_alias("os_sensor", "lidar_link")
    t = 3.33
    ns = int(t * 1e9)
    T = buf.lookup("odom", "os_sensor", ns)
    np.testing.assert_allclose(T, circle(t) @ T_base_lidar, atol=1e-3)
    T_cam_lidar = buf.lookup("camera_optical_frame", "lidar_link", ns)
    np.testing.assert_allclose(T_cam_lidar, invert(T_base_cam) @ T_base_lidar, atol=1e-12)
    np.testing.assert_allclose(buf.lookup("lidar_link", "odom", ns) @ T, np.eye(4), atol=1e-9)


def test_lidar_pose_odometry_gives_base_through_the_static_inverse():
    # LIO-SAM reports the LiDAR pose: the buffer takes base_link -> lidar as a static edge anyway
    T_base_lidar = make_transform(None, (0.2, 0.0, 0.5))
    buf = OdometryTfBuffer("odom", "lidar_link")
    for k in range(11):
        buf.add_odometry(k * 100_000_000, circle(k * 0.1) @ T_base_lidar)
    buf.add_static("base_link", "lidar_link", T_base_lidar)
    np.testing.assert_allclose(buf.lookup("odom", "base_link", 500_000_000), circle(0.5), atol=1e-9)


def test_extrapolation_and_unknown_frames_raise():
    buf = _buffer()
    with pytest.raises(ExtrapolationError, match="outside the odometry window"):
        buf.lookup("odom", "base_link", 10_200_000_000)
    with pytest.raises(ExtrapolationError):
        buf.lookup("odom", "base_link", -100_000_000)
    # within tolerance of the newest sample: that sample
    np.testing.assert_allclose(buf.lookup("odom", "base_link", 10_040_000_000), circle(10.0))
    with pytest.raises(FrameLookupError, match="unknown frame 'camera_link'"):
        buf.lookup("odom", "camera_link", 1_000_000_000)
    with pytest.raises(ExtrapolationError, match="no odometry"):
        OdometryTfBuffer().lookup("odom", "base_link", 0)


def test_window_drops_old_samples_and_backward_jump_resets():
    buf = OdometryTfBuffer(window_ns=1_000_000_000, jump_samples=3, jump_min_ns=1_000_000_000)
    for k in range(30):
        buf.add_odometry(k * 100_000_000, circle(k * 0.1))
    assert buf.oldest_stamp_ns == 1_900_000_000 and len(buf) == 11
    # a looping bag: the run of samples from the start again is a new timeline once 3 agree
    assert buf.add_odometry(0, circle(0.0)) == DROPPED
    assert buf.add_odometry(100_000_000, circle(0.1)) == DROPPED
    assert len(buf) == 11 and buf.resets == 0  # not yet: the old history still answers meanwhile
    assert buf.add_odometry(200_000_000, circle(0.2)) == RESET
    assert len(buf) == 3 and buf.resets == 1 and buf.drops["out_of_order"] == 0  # the run is kept, nothing lost
    np.testing.assert_allclose(buf.lookup("odom", "base_link", 150_000_000)[:3, 3], circle(0.15)[:3, 3], atol=1e-3)
    with pytest.raises(ExtrapolationError):
        buf.lookup("odom", "base_link", 2_900_000_000)
    assert buf.add_odometry(300_000_000, circle(0.3)) == ADDED


def test_a_single_out_of_order_sample_is_dropped_and_counted_not_a_reset():
    # issue #20: one sample 100 s in the past cleared every consumer's buffer
    buf = _buffer()
    n = len(buf)
    assert buf.add_odometry(-100_000_000_000, circle(0.0)) == DROPPED
    assert buf.add_odometry(10_100_000_000, circle(10.1)) == ADDED  # the old timeline goes on
    assert len(buf) == n + 1 and buf.resets == 0 and buf.drops["out_of_order"] == 1
    np.testing.assert_allclose(buf.lookup("odom", "base_link", 5_000_000_000), circle(5.0), atol=1e-3)
    # a late (reordered) burst just behind the newest is never a jump, however long
    for k in range(5):
        assert buf.add_odometry(9_950_000_000 + k * 10_000_000, circle(9.95)) == DROPPED
    assert buf.resets == 0 and buf.drops["out_of_order"] == 6
    # backward samples that go backwards among themselves are no timeline either
    for t in (3.0, 2.0, 1.0, 0.5):
        buf.add_odometry(int(t * 1e9), circle(t))
    assert buf.resets == 0 and buf.latest_stamp_ns == 10_100_000_000


@pytest.mark.parametrize("bad", [np.full((4, 4), np.nan), np.diag([2.0, 1.0, 1.0, 1.0]), np.diag([1.0, 1.0, -1.0, 1.0]),
                                 np.eye(3)])
def test_a_bad_pose_is_dropped_and_counted(bad):
    buf = _buffer()
    n = len(buf)
    assert buf.add_odometry(10_100_000_000, bad) == DROPPED
    assert len(buf) == n and buf.drops["bad_pose"] == 1 and buf.resets == 0


def test_quaternion_helpers_round_trip():
    rng = np.random.default_rng(0)

    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[3] >= 0 else -q
        np.testing.assert_allclose(rot_to_quat(quat_to_rot(q)), q, atol=1e-9)
    T = pose2d(1, 2, 0.3)
    assert abs(yaw_of(T) - 0.3) < 1e-12
    p = rng.normal(size=(5, 3))
    np.testing.assert_allclose(apply(invert(T), apply(T, p)), p, atol=1e-12)
