"""Calibration files: the YAML format round-trips, KITTI calibs match the raw P2 R0 Tr chain, errors name the key."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.robot import rpy_to_rot
from splatblox_ros.core.transforms import make_transform
from splatblox_ros.datasets.calib import CalibrationError, FrameCalib, read_frame_calib, write_calib_yaml
from splatblox_ros.datasets.kitti import read_calib


def _calib() -> FrameCalib:
    cam = CameraModel(640, 480, np.array([[500.0, 0, 320], [0, 505.0, 241], [0, 0, 1]]), np.array([-0.1, 0.02, 0.001, 0, 0]))
    T_cam_lidar = make_transform(rpy_to_rot(-np.pi / 2, 0, -np.pi / 2).T, (0.02, 0.1, -0.05))
    return FrameCalib(cam, T_cam_lidar, make_transform(rpy_to_rot(0, 0, np.pi), (0.1, 0, 0.5)), 0.8)


def test_yaml_roundtrip(tmp_path):
    c = _calib()
    write_calib_yaml(tmp_path / "c.yaml", c)
    r = read_frame_calib(tmp_path / "c.yaml", (640, 480))
    np.testing.assert_allclose(r.camera.K, c.camera.K)
    np.testing.assert_allclose(r.camera.D, c.camera.D)
    np.testing.assert_allclose(r.T_cam_lidar, c.T_cam_lidar)
    np.testing.assert_allclose(r.T_base_lidar, c.T_base_lidar)
    assert r.lidar_height == pytest.approx(0.8)
    # T_base_cam composes base <- lidar <- cam: a LiDAR point reaches the base either way
    p = np.array([1.0, 2.0, 3.0, 1.0])
    np.testing.assert_allclose(r.T_base_cam @ (r.T_cam_lidar @ p), r.T_base_lidar @ p, atol=1e-12)


def test_yaml_defaults_and_size_mismatch(tmp_path):
    (tmp_path / "c.yaml").write_text(
        "camera: {width: 1920, height: 1200, K: [1000, 0, 960, 0, 1000, 600, 0, 0, 1], distortion_model: plumb_bob,"
        " D: [0, 0, 0, 0, 0]}\nT_cam_lidar: [0, -1, 0, 0,  0, 0, -1, 0,  1, 0, 0, 0,  0, 0, 0, 1]\n"
    )
    r = read_frame_calib(tmp_path / "c.yaml", (1920, 1200))
    np.testing.assert_array_equal(r.T_base_lidar, np.eye(4))
    assert r.lidar_height is None
    with pytest.raises(CalibrationError, match="mismatched image and calibration size"):
        read_frame_calib(tmp_path / "c.yaml", (1280, 720))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("T_cam_lidar: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n", "missing 'camera'"),
        ("camera: {width: 10, height: 10, K: [1, 0, 5, 0, 1, 5, 0, 0]}\nT_cam_lidar: [1]\n", "'K' must hold 9"),
        ("camera: {width: 0, height: 10, K: [1, 0, 5, 0, 1, 5, 0, 0, 1]}\n", "'width' must be a positive"),
        ("camera: {width: 10, height: 10, K: [1, 0, 5, 0, 1, 5, 0, 0, 1], distortion_model: fisheye7}\n", "distortion_model"),
        ("camera: {width: 10, height: 10, K: [1, 0, 5, 0, 1, 5, 0, 0, 1]}\n", "missing 'T_cam_lidar'"),
        ("camera: {width: 10, height: 10, K: [1, 0, 5, 0, 1, 5, 0, 0, 1]}\nT_cam_lidar: [2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n",
         "T_cam_lidar: the upper-left 3x3 block is not a rotation"),
        ("camera: {width: 10, height: 10, K: [1, 0, 5, 0, 1, 5, 0, 0, 1]}\nT_cam_lidar: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n"
         "lidar_height: -3\n", "lidar_height must be in"),
    ],
)
def test_yaml_errors_name_the_key(tmp_path, text, match):
    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(CalibrationError, match=match):
        read_frame_calib(tmp_path / "c.yaml")


def test_kitti_calib_matches_the_raw_projection_chain(kitti_object):
    path = kitti_object / "calib" / "000001.txt"
    raw = read_calib(path)
    c = read_frame_calib(path, (1242, 375))
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(5, 40, 50), rng.uniform(-5, 5, 50), rng.uniform(-1.5, 1, 50)])
    R0 = np.eye(4)
    R0[:3, :3] = raw["R0_rect"].reshape(3, 3)
    Tr = np.eye(4)
    Tr[:3] = raw["Tr_velo_to_cam"].reshape(3, 4)
    h = raw["P2"].reshape(3, 4) @ R0 @ Tr @ np.column_stack([pts, np.ones(50)]).T
    uv_ref = (h[:2] / h[2]).T
    pc = (c.T_cam_lidar @ np.column_stack([pts, np.ones(50)]).T).T[:, :3]
    uv, _ = c.camera.project(pc)
    np.testing.assert_allclose(uv, uv_ref, atol=0.05)  # R0_rect re-orthonormalised: sub-pixel
    assert c.lidar_height == pytest.approx(1.73)


def test_kitti_calib_with_the_wrong_image(kitti_object):
    with pytest.raises(CalibrationError, match="principal point"):
        read_frame_calib(kitti_object / "calib" / "000001.txt", (320, 240))


def test_not_a_calibration(tmp_path):
    (tmp_path / "x.txt").write_text("hello world\n")
    with pytest.raises(CalibrationError, match="KITTI calib"):
        read_frame_calib(tmp_path / "x.txt", (100, 100))
    with pytest.raises(FileNotFoundError):
        read_frame_calib(tmp_path / "missing.yaml")

