"""``splatblox-dataset-to-bag FORMAT INPUT -o DIR``: public datasets as rosbag2 MCAP bags on the
package's default topics and frames.

Formats:

- ``semantickitti``: a sequence folder (``velodyne/``, optional ``labels/``, ``poses.txt``,
  ``times.txt``, ``calib.txt``, optional ``image_2/``). LiDAR poses ``inv(Tr) @ P @ Tr``; labels
  become the per-point fields ``label`` (semantic class) and ``instance``.
- ``kitti-object``: a training folder (``velodyne/``, ``image_2/``, ``calib/``): one frame per
  index, 1 s apart, the robot standing still (for projection checks).
- ``rellis3d``: a RELLIS-3D sequence folder (see ``splatblox_ros.datasets.rellis3d``).

Topics (the defaults of DESIGN.md): ``/ouster/points`` (PointCloud2 in the Ouster OS1 layout,
point_step 48: x, y, z, intensity from the file, ``range`` [mm] computed, ``t``, ``ring``,
``reflectivity``, ``ambient`` 0 because the files do not hold them; with labels, ``label`` and
``instance`` uint16 in the layout's padding at offsets 36 and 38), ``/camera/image_raw``
(rgb8; ``--compressed`` writes ``/camera/image_raw/compressed`` jpeg instead) and
``/camera/camera_info``, ``/lio_sam/mapping/odometry`` (nav_msgs/Odometry of the robot base in
``odom``, the first frame's base pose as origin, twist from central differences in the base
frame) and ``/clock``. Frame ids come from the robot preset (``--robot``).

The dataset's extrinsics do not fit a robot preset, so a ``robot.yaml`` is written next to the
bag's files: the preset with ``T_base_lidar`` and ``T_base_camera`` of the dataset (and, with a
camera, ``calib.yaml``: the calibration YAML of ``splatblox-frame`` for frames of the same data). Pass it to the
nodes as their robot preset (``robot:=DIR/robot.yaml``). ``T_base_lidar``: KITTI's Velodyne is
x forward at 1.73 m above the road, so the base sits on the road below it; for RELLIS-3D the base
yaw follows the camera's heading (an Ouster frame may have x backwards) at ``--lidar-height``.
"""

from __future__ import annotations

import argparse
import heapq
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml
from rosgraph_msgs.msg import Clock
from scipy.spatial.transform import Rotation

from splatblox_ros.bag.model import BagError
from splatblox_ros.bag.writer import write_bag
from splatblox_ros.convert.camera_info import info_from_camera
from splatblox_ros.convert.geometry import odometry_from_transform
from splatblox_ros.convert.image import array_to_image, rgb_to_compressed
from splatblox_ros.convert.pointcloud import OS1_DTYPE, array_to_cloud
from splatblox_ros.convert.time import make_header, ns_to_stamp
from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.robot import RobotConfig, config_dir, load_robot
from splatblox_ros.core.transforms import invert, make_transform, rot_z
from splatblox_ros.datasets.calib import (
    KITTI_LIDAR_HEIGHT,
    CalibrationError,
    FrameCalib,
    kitti_frame_calib,
    write_calib_yaml,
)
from splatblox_ros.datasets.kitti import read_calib
from splatblox_ros.datasets.pointfiles import PointFile, PointFileError, drop_no_returns, natural_key, read_bin
from splatblox_ros.datasets.rellis3d import Rellis3dSequence
from splatblox_ros.datasets.semantickitti import SemanticKittiSequence
from splatblox_ros.ros.qos import ODOMETRY_QOS, SENSOR_PUB_QOS

FORMATS = ("semantickitti", "kitti-object", "rellis3d")

TOPIC_POINTS = "/ouster/points"
TOPIC_IMAGE = "/camera/image_raw"
TOPIC_IMAGE_COMPRESSED = "/camera/image_raw/compressed"
TOPIC_INFO = "/camera/camera_info"
TOPIC_ODOM = "/lio_sam/mapping/odometry"
TOPIC_CLOCK = "/clock"

#: The OS1 layout with SemanticKITTI labels in its padding (point_step stays 48).
OS1_LABEL_DTYPE = np.dtype(
    {
        "names": [*OS1_DTYPE.names, "label", "instance"],
        "formats": [OS1_DTYPE.fields[n][0] for n in OS1_DTYPE.names] + ["<u2", "<u2"],
        "offsets": [OS1_DTYPE.fields[n][1] for n in OS1_DTYPE.names] + [36, 38],
        "itemsize": 48,
    }
)


class DatasetError(ValueError):
    """A dataset folder that cannot be converted."""


# ---------------------------------------------------------------------------------------- records
@dataclass
class ScanRecord:
    """One LiDAR scan: points (LiDAR frame), optional labels, its pose in the dataset's world."""

    stamp_ns: int
    points: PointFile
    labels: tuple[np.ndarray, np.ndarray] | None
    T_world_lidar: np.ndarray | None


@dataclass
class ImageRecord:
    """One camera image [H, W, 3] uint8 RGB with its camera model."""

    stamp_ns: int
    rgb: np.ndarray
    camera: CameraModel


@dataclass
class Dataset:
    """What a reader hands the writer: time-ordered scans and images plus the static extrinsics."""

    scans: Iterator[ScanRecord]
    images: Iterator[ImageRecord]
    T_base_lidar: np.ndarray
    T_cam_lidar: np.ndarray | None
    camera: CameraModel | None
    description: str
    static: bool = False  # every frame is its own scene: odometry identity


def os1_points(points: PointFile, labels: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """Structured [N] array in the OS1 layout (plus ``label``/``instance`` when labels are given)."""
    arr = np.zeros(len(points), dtype=OS1_LABEL_DTYPE if labels is not None else OS1_DTYPE)
    arr["x"], arr["y"], arr["z"] = points.xyz[:, 0], points.xyz[:, 1], points.xyz[:, 2]
    if "intensity" in points.fields:
        arr["intensity"] = points.fields["intensity"]
    arr["range"] = np.rint(np.linalg.norm(points.xyz.astype(np.float64), axis=1) * 1000.0).astype(np.uint32)
    if labels is not None:
        arr["label"], arr["instance"] = labels
    return arr


def read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DatasetError(f"{path}: cannot decode as an image")
    return np.ascontiguousarray(bgr[:, :, ::-1])


def _select(n: int, start: int, count: int | None) -> range:
    stop = n if count is None else min(n, start + count)
    if start >= n:
        raise DatasetError(f"--start {start} is past the last of {n} frames")
    return range(start, stop)


def _scan_with_labels(points: PointFile, labels, labelled: bool = False) -> tuple[PointFile, tuple | None]:
    """Drop no-returns, keeping labels aligned. ``labelled``: the sequence has labels, so a scan
    without a label file gets class 0 (SemanticKITTI's "unlabeled") and keeps the same layout."""
    if labels is None and labelled:
        zeros = np.zeros(len(points), dtype=np.uint16)
        labels = (zeros, zeros.copy())
    if labels is None:
        return drop_no_returns(points), None
    keep = np.isfinite(points.xyz).all(axis=1) & np.any(points.xyz != 0.0, axis=1)
    return points.select(keep), (labels[0][keep], labels[1][keep])


def open_semantickitti(root: Path, start: int = 0, count: int | None = None, time_offset_s: float = 1.0) -> Dataset:
    seq = SemanticKittiSequence.open(root)
    if seq.lidar_poses is None:
        raise DatasetError(f"{root}: no poses.txt: the odometry cannot be written")
    if seq.times_s is None:
        raise DatasetError(f"{root}: no times.txt: scan stamps unknown")
    idx = _select(len(seq), start, count)
    stamps = np.rint((seq.times_s + time_offset_s) * 1e9).astype(np.int64)
    if np.any(np.diff(stamps[list(idx)]) <= 0):
        raise DatasetError(f"{root / 'times.txt'}: scan times must increase")
    T_base_lidar = make_transform(None, (0.0, 0.0, KITTI_LIDAR_HEIGHT))
    cam = T_cam = None
    img_dir = root / "image_2"
    image_files: list[Path] = []
    if img_dir.is_dir():
        image_files = [img_dir / f"{seq.scan_files[i].stem}.png" for i in idx]
        image_files = [f for f in image_files if f.is_file()]
    if image_files:
        h, w = read_rgb(image_files[0]).shape[:2]
        c = read_calib(root / "calib.txt")
        fc = kitti_frame_calib(c, w, h, str(root / "calib.txt"))
        cam, T_cam = fc.camera, fc.T_cam_lidar

    labelled = any(seq.has_labels(i) for i in idx)

    def scans():
        for i in idx:
            pts = seq.scan(i)
            labels = seq.labels(i, len(pts)) if seq.has_labels(i) else None
            pts, labels = _scan_with_labels(pts, labels, labelled)
            yield ScanRecord(int(stamps[i]), pts, labels, seq.lidar_poses[i])

    def images():
        for i in idx:
            f = img_dir / f"{seq.scan_files[i].stem}.png"
            if cam is not None and f.is_file():
                yield ImageRecord(int(stamps[i]), read_rgb(f), cam)

    return Dataset(
        scans(), images(), T_base_lidar, T_cam, cam, f"SemanticKITTI {root} scans {idx.start}..{idx.stop - 1}"
    )


def open_kitti_object(root: Path, start: int = 0, count: int | None = None, time_offset_s: float = 1.0) -> Dataset:
    vel = root / "velodyne"
    if not vel.is_dir():
        raise FileNotFoundError(f"{root}: no velodyne/ folder (expected a KITTI object training folder)")
    files = sorted(vel.glob("*.bin"), key=natural_key)
    if not files:
        raise FileNotFoundError(f"{vel}: no .bin scans")
    idx = _select(len(files), start, count)
    frames = []
    for k in idx:
        stem = files[k].stem
        img, cal = root / "image_2" / f"{stem}.png", root / "calib" / f"{stem}.txt"
        for p in (img, cal):
            if not p.is_file():
                raise FileNotFoundError(f"{root}: frame {stem} lacks {p.relative_to(root)}")
        frames.append((stem, files[k], img, cal))
    first_rgb = read_rgb(frames[0][2])
    fc0 = kitti_frame_calib(read_calib(frames[0][3]), first_rgb.shape[1], first_rgb.shape[0], str(frames[0][3]))
    T_base_lidar = make_transform(None, (0.0, 0.0, KITTI_LIDAR_HEIGHT))

    def stamp(j: int) -> int:
        return int(round((time_offset_s + j) * 1e9))

    def scans():
        for j, (_, scan, _, _) in enumerate(frames):
            yield ScanRecord(stamp(j), drop_no_returns(read_bin(scan)), None, np.eye(4))

    def images():
        for j, (_, _, img, cal) in enumerate(frames):
            rgb = read_rgb(img)
            fc = kitti_frame_calib(read_calib(cal), rgb.shape[1], rgb.shape[0], str(cal))
            yield ImageRecord(stamp(j), rgb, fc.camera)

    return Dataset(
        scans(),
        images(),
        T_base_lidar,
        fc0.T_cam_lidar,
        fc0.camera,
        f"KITTI object {root} frames {frames[0][0]}..{frames[-1][0]}",
        static=True,
    )


def base_from_camera_heading(T_cam_lidar: np.ndarray, lidar_height: float = 0.0) -> np.ndarray:
    """``T_base_lidar`` whose x axis is the camera's heading (the optical axis in the LiDAR's xy
    plane, snapped to a multiple of 90 degrees), z up, the base ``lidar_height`` below the LiDAR."""
    axis = invert(T_cam_lidar)[:3, :3] @ np.array([0.0, 0.0, 1.0])  # optical axis in the LiDAR frame
    yaw = np.arctan2(axis[1], axis[0])
    snapped = np.round(yaw / (np.pi / 2)) * (np.pi / 2)
    # base <- lidar rotates by -yaw (the camera heading becomes base +x)
    return make_transform(rot_z(-snapped), (0.0, 0.0, lidar_height))


def open_rellis3d(root: Path, start: int = 0, count: int | None = None, lidar_height: float = 0.0) -> Dataset:
    seq = Rellis3dSequence.open(root)
    if seq.lidar_poses is None:
        raise DatasetError(f"{root}: no poses.txt: the odometry cannot be written")
    if seq.T_cam_lidar is None:
        raise DatasetError(f"{root}: no transforms.yaml (here or in the parent folder): camera extrinsic unknown")
    idx = _select(len(seq), start, count)
    t_lo = int(seq.scan_stamps_ns[idx.start])
    t_hi = int(seq.scan_stamps_ns[idx.stop - 1])
    cam = None
    sel_images = [k for k in range(len(seq.image_files)) if t_lo <= seq.image_stamps_ns[k] <= t_hi]
    if sel_images:
        h, w = read_rgb(seq.image_files[sel_images[0]]).shape[:2]
        cam = seq.camera(w, h)

    labelled = any(seq.has_labels(i) for i in idx)

    def scans():
        for i in idx:
            pts = seq.scan(i)
            labels = seq.labels(i, len(pts)) if seq.has_labels(i) else None
            pts, labels = _scan_with_labels(pts, labels, labelled)
            yield ScanRecord(int(seq.scan_stamps_ns[i]), pts, labels, seq.lidar_poses[i])

    def images():
        for k in sel_images:
            yield ImageRecord(int(seq.image_stamps_ns[k]), read_rgb(seq.image_files[k]), cam)

    return Dataset(
        scans(),
        images(),
        base_from_camera_heading(seq.T_cam_lidar, lidar_height),
        seq.T_cam_lidar,
        cam,
        f"RELLIS-3D {root} scans {idx.start}..{idx.stop - 1}, {len(sel_images)} images",
    )


# ---------------------------------------------------------------------------------------- writing
def base_poses(T_world_lidar: np.ndarray, T_base_lidar: np.ndarray) -> np.ndarray:
    """[S, 4, 4] ``T_odom_base``: the base poses relative to the first one."""
    T_world_base = T_world_lidar @ invert(T_base_lidar)[None]
    return np.linalg.inv(T_world_base[0])[None] @ T_world_base


def body_twists(T: np.ndarray, stamps_ns: np.ndarray) -> np.ndarray:
    """[S, 6] (vx, vy, vz, wx, wy, wz) in each pose's own frame from central differences (one-sided at the ends)."""

    n = len(T)
    if n < 2:
        return np.zeros((n, 6))
    t = stamps_ns.astype(np.float64) * 1e-9
    lo = np.clip(np.arange(n) - 1, 0, n - 1)
    hi = np.clip(np.arange(n) + 1, 0, n - 1)
    dt = (t[hi] - t[lo])[:, None]
    R = T[:, :3, :3]
    v_world = (T[hi, :3, 3] - T[lo, :3, 3]) / dt
    v_body = np.einsum("nji,nj->ni", R, v_world)  # R^T v
    R_rel = np.einsum("nji,njk->nik", R[lo], R[hi])  # R_lo^T R_hi
    w = Rotation.from_matrix(R_rel).as_rotvec() / dt
    return np.concatenate([v_body, w], axis=1)


def robot_yaml(
    robot_name: str, T_base_lidar: np.ndarray, T_base_camera: np.ndarray | None, camera: CameraModel | None, source: str
) -> dict:
    """The robot preset ``robot_name`` with the dataset's extrinsics (a dict for ``yaml.safe_dump``)."""
    p = Path(robot_name)
    path = p if p.suffix else config_dir() / "robots" / f"{robot_name}.yaml"
    d = yaml.safe_load(path.read_text())
    d["name"] = f"{d['name']}_dataset"
    d.setdefault("extrinsics", {})
    d["extrinsics"]["T_base_lidar"] = [float(v) for v in np.asarray(T_base_lidar).ravel()]
    if T_base_camera is not None:
        d["extrinsics"]["T_base_camera"] = [float(v) for v in np.asarray(T_base_camera).ravel()]
    if camera is not None:
        hfov = float(np.degrees(2 * np.arctan2(camera.width / 2.0, camera.fx)))
        d["camera"] = {
            **d.get("camera", {}),
            "width": int(camera.width),
            "height": int(camera.height),
            "hfov_deg": round(hfov, 3),
            "D": [float(v) for v in camera.D[:5]] if camera.D.size else [0.0] * 5,
        }
    d["source"] = source
    return d


def dataset_messages(
    ds: Dataset, robot: RobotConfig, compressed: bool = False, stats: dict | None = None
) -> Iterator[tuple]:
    """``(topic, msg, stamp_ns)`` of a dataset in log-time order (scans and images merged lazily)."""
    stats = {} if stats is None else stats
    lidar_frame, cam_frame, base_frame = robot.frame("lidar"), robot.frame("camera"), robot.frame("base")
    scans = list(ds.scans) if not ds.static else None  # poses of all scans are needed for the twist
    if scans is not None:
        stamps = np.array([s.stamp_ns for s in scans], dtype=np.int64)
        T_odom_base = base_poses(np.stack([s.T_world_lidar for s in scans]), ds.T_base_lidar)
        twists = body_twists(T_odom_base, stamps)
        scan_iter = ((s.stamp_ns, 0, k, s) for k, s in enumerate(scans))
    else:
        scan_iter = ((s.stamp_ns, 0, k, s) for k, s in enumerate(ds.scans))
    image_iter = ((im.stamp_ns, 1, k, im) for k, im in enumerate(ds.images))
    last_clock = None
    for stamp, kind, k, rec in heapq.merge(scan_iter, image_iter, key=lambda r: (r[0], r[1], r[2])):
        if stamp != last_clock:
            yield TOPIC_CLOCK, Clock(clock=ns_to_stamp(stamp)), stamp
            last_clock = stamp
        if kind == 0:
            T = np.eye(4) if scans is None else T_odom_base[k]
            tw = (0.0,) * 6 if scans is None else twists[k]
            yield TOPIC_ODOM, odometry_from_transform(T, make_header("odom", stamp), base_frame, tw), stamp
            arr = os1_points(rec.points, rec.labels)
            yield TOPIC_POINTS, array_to_cloud(arr, make_header(lidar_frame, stamp)), stamp
            stats["scans"] = stats.get("scans", 0) + 1
            stats["points"] = stats.get("points", 0) + len(arr)
        else:
            header = make_header(cam_frame, stamp)
            yield TOPIC_INFO, info_from_camera(rec.camera, header), stamp
            if compressed:
                yield TOPIC_IMAGE_COMPRESSED, rgb_to_compressed(rec.rgb, header, "jpeg"), stamp
            else:
                yield TOPIC_IMAGE, array_to_image(rec.rgb, "rgb8", header), stamp
            stats["images"] = stats.get("images", 0) + 1


def convert(
    fmt: str,
    src: Path,
    out: Path,
    robot_name: str = "ghost",
    start: int = 0,
    count: int | None = None,
    compressed: bool = False,
    time_offset_s: float | None = None,
    lidar_height: float = 0.0,
    overwrite: bool = False,
) -> dict:
    """Convert a dataset folder into a bag at ``out`` (plus ``out/robot.yaml``); returns counts."""
    src = Path(src)
    if not src.exists():
        raise FileNotFoundError(f"input not found: {src}")
    if fmt == "semantickitti":
        ds = open_semantickitti(src, start, count, 1.0 if time_offset_s is None else time_offset_s)
    elif fmt == "kitti-object":
        ds = open_kitti_object(src, start, count, 1.0 if time_offset_s is None else time_offset_s)
    elif fmt == "rellis3d":
        ds = open_rellis3d(src, start, count, lidar_height)
    else:
        raise DatasetError(f"unknown format '{fmt}' (one of {', '.join(FORMATS)})")
    robot = load_robot(robot_name)
    T_base_camera = ds.T_base_lidar @ invert(ds.T_cam_lidar) if ds.T_cam_lidar is not None else None
    stats: dict = {}
    qos = {
        TOPIC_POINTS: [SENSOR_PUB_QOS],
        TOPIC_IMAGE: [SENSOR_PUB_QOS],
        TOPIC_IMAGE_COMPRESSED: [SENSOR_PUB_QOS],
        TOPIC_INFO: [SENSOR_PUB_QOS],
        TOPIC_ODOM: [ODOMETRY_QOS],
    }
    write_bag(out, dataset_messages(ds, robot, compressed, stats), qos=qos, overwrite=overwrite)
    preset = robot_yaml(robot_name, ds.T_base_lidar, T_base_camera, ds.camera, ds.description)
    (Path(out) / "robot.yaml").write_text(
        "# Robot preset with this dataset's extrinsics (written by splatblox-dataset-to-bag). Units: metres.\n"
        + yaml.safe_dump(preset, sort_keys=False, default_flow_style=None)
    )
    if ds.camera is not None and ds.T_cam_lidar is not None:  # for splatblox-frame on the same data
        lidar_height = float(ds.T_base_lidar[2, 3]) if ds.T_base_lidar[2, 3] > 0 else None
        write_calib_yaml(Path(out) / "calib.yaml", FrameCalib(ds.camera, ds.T_cam_lidar, ds.T_base_lidar, lidar_height))
    stats["description"] = ds.description
    return stats


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="splatblox-dataset-to-bag",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("format", choices=FORMATS)
    p.add_argument("input", help="dataset folder (sequence or training folder)")
    p.add_argument("-o", "--out", required=True, help="bag directory to create")
    p.add_argument(
        "--robot", default="ghost", help="robot preset for frame names and footprint (ghost, jackal, or a YAML)"
    )
    p.add_argument("--start", type=int, default=0, help="first frame (position in the folder)")
    p.add_argument("--count", type=int, help="number of frames (default: all)")
    p.add_argument("--compressed", action="store_true", help="write jpeg CompressedImage instead of raw rgb8")
    p.add_argument("--time-offset", type=float, help="[s] added to KITTI's relative times (default 1.0)")
    p.add_argument("--lidar-height", type=float, default=0.0, help="[m] RELLIS-3D: LiDAR above the base frame")
    p.add_argument("--overwrite", action="store_true", help="replace an existing bag directory")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.start < 0 or (args.count is not None and args.count < 1):
        print("splatblox-dataset-to-bag: error: --start must be >= 0 and --count >= 1", file=sys.stderr)
        return 2
    try:
        stats = convert(
            args.format,
            Path(args.input),
            Path(args.out),
            args.robot,
            args.start,
            args.count,
            args.compressed,
            args.time_offset,
            args.lidar_height,
            args.overwrite,
        )
    except (FileNotFoundError, DatasetError, PointFileError, CalibrationError, BagError) as exc:
        print(f"splatblox-dataset-to-bag: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"splatblox-dataset-to-bag: {stats['description']}: {stats.get('scans', 0)} scans "
        f"({stats.get('points', 0)} points), {stats.get('images', 0)} images -> {args.out} (robot preset {args.out}/robot.yaml)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
