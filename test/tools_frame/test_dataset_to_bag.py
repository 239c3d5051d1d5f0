"""Dataset adapters: the bags hold the default topics in the OS1 layout with the dataset's poses,
labels, stamps and calibration; SemanticKITTI scans 0-5 replayed into the LiDAR ESDF agree with
their ground-truth labels (ground free, obstacles lethal)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy import ndimage

from splatblox_ros.bag.messages import deserialize
from splatblox_ros.bag.reader import bag_info, read_bag
from splatblox_ros.convert.camera_info import camera_from_info
from splatblox_ros.convert.geometry import transform_from_odometry, twist_from_odometry
from splatblox_ros.convert.image import image_to_array
from splatblox_ros.convert.pointcloud import cloud_to_array
from splatblox_ros.core.esdf import LidarEsdfConfig, LidarEsdfMapper
from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.transforms import apply, invert, make_transform, rot_to_quat, transform_from_quat
from splatblox_ros.datasets.calib import read_frame_calib
from splatblox_ros.datasets.kitti import read_calib, read_poses
from splatblox_ros.datasets.semantickitti import GROUND_CLASSES, OBSTACLE_CLASSES
from splatblox_ros.tools.dataset_to_bag import (
    TOPIC_CLOCK,
    TOPIC_IMAGE,
    TOPIC_INFO,
    TOPIC_ODOM,
    TOPIC_POINTS,
    base_from_camera_heading,
    main,
)
from test.conftest import shared_data


def _messages(bag):
    out: dict[str, list] = {}
    for topic, type_name, raw, stamp in read_bag(bag):
        out.setdefault(topic, []).append((stamp, deserialize(raw, type_name)))
    return out


@pytest.fixture(scope="module")
def sk_bag(tmp_path_factory):
    seq = shared_data("semantickitti_seq00", "sequences", "00")
    out = tmp_path_factory.mktemp("sk") / "bag"
    assert main(["semantickitti", str(seq), "-o", str(out)]) == 0
    return seq, out, _messages(out)


def test_semantickitti_bag_contents(sk_bag):
    seq, out, msgs = sk_bag
    assert set(msgs) == {TOPIC_POINTS, TOPIC_ODOM, TOPIC_CLOCK}
    assert len(msgs[TOPIC_POINTS]) == len(msgs[TOPIC_ODOM]) == 6
    times = np.loadtxt(seq / "times.txt")[:6]
    stamps = np.array([s for s, _ in msgs[TOPIC_POINTS]])
    np.testing.assert_array_equal(stamps, np.rint((times + 1.0) * 1e9).astype(np.int64))
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in msgs[TOPIC_POINTS]] == stamps.tolist()
    assert [s for s, _ in msgs[TOPIC_CLOCK]] == stamps.tolist()
    assert bag_info(out).duration_ns == stamps[-1] - stamps[0]
    robot = load_robot(str(out / "robot.yaml"))
    np.testing.assert_allclose(robot.T_base_lidar, make_transform(None, (0, 0, 1.73)))
    for k, (_, cloud) in enumerate(msgs[TOPIC_POINTS]):
        assert cloud.point_step == 48 and cloud.header.frame_id == robot.frame("lidar")
        offsets = {f.name: f.offset for f in cloud.fields}
        assert offsets["x"] == 0 and offsets["intensity"] == 16 and offsets["range"] == 32
        assert offsets["label"] == 36 and offsets["instance"] == 38
        arr = cloud_to_array(cloud)
        raw = np.fromfile(seq / "velodyne" / f"{k:06d}.bin", dtype="<f4").reshape(-1, 4)
        keep = np.any(raw[:, :3] != 0, axis=1)
        np.testing.assert_array_equal(arr["x"], raw[keep, 0])
        np.testing.assert_array_equal(arr["intensity"], raw[keep, 3])
        np.testing.assert_allclose(arr["range"], np.linalg.norm(raw[keep, :3], axis=1) * 1000, atol=1.0)
        lf = seq / "labels" / f"{k:06d}.label"
        if lf.is_file():
            lab = np.fromfile(lf, dtype="<u4")[keep]
            np.testing.assert_array_equal(arr["label"], lab & 0xFFFF)
            np.testing.assert_array_equal(arr["instance"], lab >> 16)
        else:
            assert (arr["label"] == 0).all()


def test_semantickitti_odometry_is_the_lidar_poses(sk_bag):
    seq, out, msgs = sk_bag
    c = read_calib(seq / "calib.txt")
    Tr = np.eye(4)
    Tr[:3] = c["Tr"].reshape(3, 4)
    P = read_poses(seq / "poses.txt")[:6]
    T_w_velo = [np.linalg.inv(Tr) @ p @ Tr for p in P]
    robot = load_robot(str(out / "robot.yaml"))
    for k, (_, odo) in enumerate(msgs[TOPIC_ODOM]):
        assert odo.header.frame_id == "odom" and odo.child_frame_id == robot.frame("base")
        T_odom_lidar = transform_from_odometry(odo) @ robot.T_base_lidar
        expected = robot.T_base_lidar @ np.linalg.inv(T_w_velo[0]) @ T_w_velo[k]  # odom = base at scan 0
        np.testing.assert_allclose(T_odom_lidar, expected, atol=1e-6)
    # the car drives forward at roughly constant speed: the twist says so
    dt = (msgs[TOPIC_ODOM][5][0] - msgs[TOPIC_ODOM][0][0]) * 1e-9
    dist = np.linalg.norm(transform_from_odometry(msgs[TOPIC_ODOM][5][1])[:3, 3])
    vx = twist_from_odometry(msgs[TOPIC_ODOM][2][1])[0]
    assert vx == pytest.approx(dist / dt, rel=0.1) and vx > 0.3


def test_semantickitti_bag_through_the_lidar_esdf(sk_bag):
    """The LiDAR ESDF core fed from the bag alone (clouds with their label field, odometry,
    robot.yaml), scans 0-5 in order. Each labelled scan is checked against the map right after it
    was integrated (what the node publishes at that scan): >= 95% of ground-class points in
    non-obstacle cells, >= 90% of obstacle-class points within 10 m whose height above the local
    ground lies in the obstacle band in (or next to) an obstacle cell."""
    seq, out, msgs = sk_bag
    robot = load_robot(str(out / "robot.yaml"))
    mapper = LidarEsdfMapper(LidarEsdfConfig(), robot_height=robot.height)
    band_lo, band_hi = mapper.cfg.min_obstacle_height, mapper.cfg.max_obstacle_height
    ground_ok = ground_n = obst_ok = obst_n = checked = 0
    for (stamp, cloud), (_, odo) in zip(msgs[TOPIC_POINTS], msgs[TOPIC_ODOM], strict=True):
        arr = cloud_to_array(cloud)
        xyz = np.column_stack([arr["x"], arr["y"], arr["z"]])
        T_odom_lidar = transform_from_odometry(odo) @ robot.T_base_lidar
        mapper.integrate(xyz, T_odom_lidar, stamp)
        label = arr["label"]
        if not (label > 0).any():
            continue
        checked += 1
        p_odom = apply(T_odom_lidar, xyz.astype(np.float64))
        occ = mapper.occupied()
        near = ndimage.binary_dilation(occ, np.ones((3, 3), bool))
        row, col, inside = mapper.esdf().index_of(p_odom[:, :2])
        g = np.isin(label, GROUND_CLASSES) & inside
        ground_ok += int((~occ[row[g], col[g]]).sum())
        ground_n += int(g.sum())
        h = p_odom[:, 2] - mapper.last_ground.height_at(p_odom[:, :2])
        sensor = T_odom_lidar[:2, 3]
        close = np.hypot(p_odom[:, 0] - sensor[0], p_odom[:, 1] - sensor[1]) < 10.0
        o = np.isin(label, OBSTACLE_CLASSES) & inside & close & (h >= band_lo) & (h <= band_hi)
        obst_ok += int(near[row[o], col[o]].sum())
        obst_n += int(o.sum())
    assert checked == 3 and ground_n > 10000 and obst_n > 1000
    assert ground_ok / ground_n >= 0.95, f"ground points in free cells: {100 * ground_ok / ground_n:.1f}%"
    assert obst_ok / obst_n >= 0.90, f"obstacle points in/next to obstacle cells: {100 * obst_ok / obst_n:.1f}%"


def test_kitti_object_bag(tmp_path):
    root = shared_data("kitti_object")
    out = tmp_path / "bag"
    assert main(["kitti-object", str(root), "-o", str(out), "--compressed"]) == 0
    msgs = _messages(out)
    assert set(msgs) == {TOPIC_POINTS, TOPIC_ODOM, TOPIC_CLOCK, TOPIC_INFO, TOPIC_IMAGE + "/compressed"}
    assert [s for s, _ in msgs[TOPIC_POINTS]] == [1_000_000_000, 2_000_000_000]
    for k, (_, info) in enumerate(msgs[TOPIC_INFO]):
        P2 = read_calib(root / "calib" / f"{k:06d}.txt")["P2"].reshape(3, 4)
        cam = camera_from_info(info)
        np.testing.assert_allclose(cam.K, P2[:, :3])
        img = cv2.imread(str(root / "image_2" / f"{k:06d}.png"))
        assert (cam.width, cam.height) == (img.shape[1], img.shape[0])
        np.testing.assert_allclose(transform_from_odometry(msgs[TOPIC_ODOM][k][1]), np.eye(4), atol=1e-12)
    # robot.yaml's camera extrinsic reproduces KITTI's projection of frame 000000
    robot = load_robot(str(out / "robot.yaml"))
    raw = read_calib(root / "calib" / "000000.txt")
    R0 = np.eye(4)
    R0[:3, :3] = raw["R0_rect"].reshape(3, 3)
    Tr = np.eye(4)
    Tr[:3] = raw["Tr_velo_to_cam"].reshape(3, 4)
    pts = np.array([[10.0, 1.0, -1.0], [20.0, -3.0, 0.5]])
    h = raw["P2"].reshape(3, 4) @ R0 @ Tr @ np.column_stack([pts, np.ones(2)]).T
    uv, _ = camera_from_info(msgs[TOPIC_INFO][0][1]).project(apply(robot.T_camera_lidar, pts))
    np.testing.assert_allclose(uv, (h[:2] / h[2]).T, atol=0.1)
    # ... and so does the calibration YAML written for splatblox-frame
    calib = read_frame_calib(out / "calib.yaml", (1224, 370))
    uv2, _ = calib.camera.project(apply(calib.T_cam_lidar, pts))
    np.testing.assert_allclose(uv2, (h[:2] / h[2]).T, atol=0.1)
    assert calib.lidar_height == pytest.approx(1.73)


def _write_rellis(root, n_scans=4):
    """A tiny RELLIS-3D-style sequence: LiDAR x backwards (camera looks along LiDAR -x)."""
    (root / "os1_cloud_node_kitti_bin").mkdir(parents=True)
    (root / "os1_cloud_node_semantickitti_label_id").mkdir()
    (root / "pylon_camera_node").mkdir()
    rng = np.random.default_rng(0)
    for i in range(n_scans):
        pts = np.column_stack([rng.uniform(-10, 10, (200, 3)), rng.uniform(0, 1, 200)]).astype("<f4")
        pts[0, :3] = 0.0  # a no-return
        pts.tofile(root / "os1_cloud_node_kitti_bin" / f"{i:06d}.bin")
        np.arange(200, dtype="<u4").tofile(root / "os1_cloud_node_semantickitti_label_id" / f"{i:06d}.label")
    t0 = 1581624652
    for i in range(n_scans):  # images at frames 0 and 2 only: scan times interpolate between them
        if i % 2 == 0:
            img = np.full((48, 64, 3), 40 * i, np.uint8)
            cv2.imwrite(str(root / "pylon_camera_node" / f"frame{i:06d}-{t0 + i // 2}_{500 if i == 2 else 250:03d}.jpg"), img)
    poses = np.tile(np.eye(4)[:3].ravel(), (n_scans, 1))
    poses[:, 3] = -np.arange(n_scans) * 0.5  # LiDAR moves along its -x: forward for the robot
    np.savetxt(root / "poses.txt", poses)
    # camera -> LiDAR: optical z along LiDAR -x, optical x along LiDAR +y, optical y along LiDAR -z
    R_lidar_cam = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

    q = rot_to_quat(R_lidar_cam)
    (root / "transforms.yaml").write_text(
        f"os1_cloud_node-pylon_camera_node:\n  q: {{w: {q[3]}, x: {q[0]}, y: {q[1]}, z: {q[2]}}}\n"
        "  t: {x: -0.2, y: 0.05, z: -0.3}\n"
    )
    (root / "camera_info.txt").write_text("50.0 52.0 31.5 23.5\n")
    return R_lidar_cam


def test_rellis3d_bag_from_a_synthetic_sequence(tmp_path):
    R_lidar_cam = _write_rellis(tmp_path / "00000")
    out = tmp_path / "bag"
    assert main(["rellis3d", str(tmp_path / "00000"), "-o", str(out), "--lidar-height", "0.6"]) == 0
    msgs = _messages(out)
    assert len(msgs[TOPIC_POINTS]) == 4 and len(msgs[TOPIC_IMAGE]) == 2
    s = [st for st, _ in msgs[TOPIC_POINTS]]
    t_img = [st for st, _ in msgs[TOPIC_IMAGE]]
    assert t_img == [1581624652_250_000_000, 1581624653_500_000_000]
    assert s[0] == t_img[0] and s[2] == t_img[1] and s[1] == (t_img[0] + t_img[1]) // 2
    assert s[3] - s[2] == s[2] - s[1]  # extrapolated past the last image at the same period
    arr = cloud_to_array(msgs[TOPIC_POINTS][0][1])
    assert len(arr) == 199 and (arr["label"] == np.arange(1, 200)).all()  # the no-return and its label dropped
    info = msgs[TOPIC_INFO][0][1]
    assert info.distortion_model == "plumb_bob" and len(info.d) == 5 and info.d[0] != 0.0  # the pylon coefficients
    assert image_to_array(msgs[TOPIC_IMAGE][1][1]).shape == (48, 64, 3)
    robot = load_robot(str(out / "robot.yaml"))
    # the LiDAR's x points backwards: the base is turned 180 degrees about z, 0.6 m below the LiDAR
    np.testing.assert_allclose(robot.T_base_lidar, make_transform(np.diag([-1.0, -1.0, 1.0]), (0, 0, 0.6)), atol=1e-12)
    # a point 5 m along the optical axis projects to the principal point through robot.yaml + camera_info
    T_lidar_cam = make_transform(R_lidar_cam, (-0.2, 0.05, -0.3))
    p_lidar = apply(T_lidar_cam, np.array([[0.0, 0.0, 5.0]]))
    uv, ok = camera_from_info(info).project(apply(robot.T_camera_lidar, p_lidar))
    assert ok.all()
    np.testing.assert_allclose(uv[0], [31.5, 23.5], atol=1e-6)
    calib = read_frame_calib(out / "calib.yaml", (64, 48))
    np.testing.assert_allclose(calib.T_cam_lidar, invert(T_lidar_cam), atol=1e-12)
    np.testing.assert_allclose(calib.T_base_lidar, robot.T_base_lidar, atol=1e-12)
    # odometry: the robot moves forward (base +x) 0.5 m per scan
    x = [transform_from_odometry(o)[0, 3] for _, o in msgs[TOPIC_ODOM]]
    np.testing.assert_allclose(x, [0.0, 0.5, 1.0, 1.5], atol=1e-9)


def test_base_from_camera_heading_snaps_to_quarter_turns():
    # camera looking along LiDAR +y (yaw 90 deg), slightly tilted and yawed by 10 degrees
    R_cam_lidar = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # optical z = LiDAR y
    tilt = transform_from_quat([0, 0, np.sin(np.radians(5)), np.cos(np.radians(5))], [0, 0, 0])
    T = make_transform(R_cam_lidar) @ invert(tilt)
    B = base_from_camera_heading(T)
    np.testing.assert_allclose(B[:3, :3] @ [0, 1, 0], [1, 0, 0], atol=1e-12)


@pytest.mark.parametrize(("fmt", "make", "match"), [
    ("semantickitti", lambda p: p.mkdir(), "no velodyne/"),
    ("rellis3d", lambda p: p.mkdir(), "no os1_cloud_node_kitti_bin/"),
    ("kitti-object", lambda p: (p / "velodyne").mkdir(parents=True), "no .bin scans"),
])
def test_adapter_errors(tmp_path, capsys, fmt, make, match):
    make(tmp_path / "d")
    assert main([fmt, str(tmp_path / "d"), "-o", str(tmp_path / "bag")]) == 2
    err = capsys.readouterr().err
    assert match in err and err.startswith("splatblox-dataset-to-bag: error:")


def test_existing_bag_is_not_overwritten(tmp_path, capsys):
    _write_rellis(tmp_path / "00000")
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "keep.txt").write_text("x")
    assert main(["rellis3d", str(tmp_path / "00000"), "-o", str(tmp_path / "bag")]) == 2
    assert "exists" in capsys.readouterr().err and (tmp_path / "bag" / "keep.txt").exists()
