"""A real KITTI frame: every LiDAR point inside a labelled 3D box projects inside its 2D box (2 px),
using the package's camera model (issue: foundation)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from splatblox_ros.convert.camera_info import camera_from_info, info_from_camera
from splatblox_ros.convert.pointcloud import KITTI_DTYPE, array_to_cloud, xyz_from_cloud
from splatblox_ros.convert.time import make_header
from splatblox_ros.core.transforms import apply
from splatblox_ros.datasets.kitti import object_camera, read_calib, read_labels, read_velodyne
from test.conftest import shared_data


@pytest.mark.data
@pytest.mark.parametrize("frame", ["000000", "000001"])
def test_points_in_3d_boxes_land_in_2d_boxes(frame):
    root = shared_data("kitti_object")
    scan = read_velodyne(root / "velodyne" / f"{frame}.bin")
    image = cv2.imread(str(root / "image_2" / f"{frame}.png"))
    calib = read_calib(root / "calib" / f"{frame}.txt")
    cam, T_cam_velo = object_camera(calib, image.shape[1], image.shape[0])
    # through the messages, as a node would get them
    cloud = array_to_cloud(scan.copy().view(KITTI_DTYPE).ravel(), make_header("velodyne", 0))
    cam = camera_from_info(info_from_camera(cam, make_header("camera", 0)))
    pts = xyz_from_cloud(cloud).astype(np.float64)
    uv, valid = cam.project(apply(T_cam_velo, pts))
    # rectified-camera coordinates for the 3D boxes (without P2's baseline offset)
    R0 = np.eye(4)
    R0[:3, :3] = calib["R0_rect"].reshape(3, 3)
    Tr = np.eye(4)
    Tr[:3, :] = calib["Tr_velo_to_cam"].reshape(3, 4)
    rect = apply(R0 @ Tr, pts)
    labels = [lab for lab in read_labels(root / "label_2" / f"{frame}.txt") if lab.type != "DontCare"]
    assert labels
    checked = 0
    for lab in labels:
        # 5 cm ground slab left out: those returns are the road the object stands on
        inside = lab.points_inside(rect, ground_margin=0.05)
        assert inside.sum() >= 5, f"{lab.type}: too few points in its box to test"
        sel = inside & valid
        x1, y1, x2, y2 = lab.bbox
        u, v = uv[sel, 0], uv[sel, 1]
        assert np.all((u >= x1 - 2) & (u <= x2 + 2) & (v >= y1 - 2) & (v <= y2 + 2)), (
            f"{lab.type}: {np.sum(~((u >= x1 - 2) & (u <= x2 + 2) & (v >= y1 - 2) & (v <= y2 + 2)))} of {sel.sum()} points outside"
        )
        checked += sel.sum()
    assert checked > 20
    # and a point inside the image must not be missed: most of the front hemisphere projects
    assert valid.sum() > 10000
