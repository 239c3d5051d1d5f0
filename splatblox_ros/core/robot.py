"""Robot presets (``config/robots/<name>.yaml``): footprint, limits, motion model, extrinsics."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.checks import check_choice, check_range
from splatblox_ros.core.transforms import make_transform

PACKAGE = "splatblox_ros"
MOTION_MODELS = ("omni", "diff_drive")


def config_dir() -> Path:
    """The package's ``config/`` folder: the source tree's, or the installed share folder."""
    here = Path(__file__).resolve().parents[2] / "config"
    if here.is_dir():
        return here
    try:  # installed with colcon / ament
        return ament_share_dir(PACKAGE) / "config"
    except LookupError as exc:
        raise FileNotFoundError(f"cannot find splatblox_ros config/ (looked in {here}): {exc}") from exc


def ament_share_dir(package: str) -> Path:
    """``<prefix>/share/<package>`` for the first prefix on ``AMENT_PREFIX_PATH`` whose ament resource
    index lists the package: what ``ament_index_python.packages.get_package_share_directory`` returns,
    read from the index's marker files, so that core imports no ROS package.

    Raises:
        LookupError: ``AMENT_PREFIX_PATH`` is unset or empty, or no prefix on it lists ``package``.
    """
    env = os.environ.get("AMENT_PREFIX_PATH")
    if not env:
        raise LookupError("Environment variable 'AMENT_PREFIX_PATH' is not set or empty")
    prefixes = [p for p in env.split(os.pathsep) if p and os.path.exists(p)]
    for prefix in prefixes:
        if (Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / package).is_file():
            return Path(prefix) / "share" / package
    raise LookupError(f"package '{package}' not found, searching: {prefixes}")


def rpy_to_rot(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (URDF / REP 103 fixed-axis rpy)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _transform(spec, name: str) -> np.ndarray:
    if isinstance(spec, dict) and "xyz" in spec:
        return make_transform(rpy_to_rot(*spec.get("rpy", (0.0, 0.0, 0.0))), spec["xyz"])
    m = np.asarray(spec, dtype=np.float64)
    if m.size != 16:
        raise ValueError(f"robot extrinsic '{name}' must be {{xyz, rpy}} or 16 numbers, got {spec!r}")
    return m.reshape(4, 4)


@dataclass(frozen=True)
class Limits:
    vx_max: float
    vx_min: float
    vy_max: float
    wz_max: float
    ax_max: float
    ay_max: float
    az_max: float


#: The front region's fields in the mapper's and the fusion's configs (set by the robot preset only).
FRONT_REGION_FIELDS = ("front_width", "front_depth", "front_rear")


@dataclass(frozen=True)
class FrontRegionSize:
    """The front region F (robot frame) that the GSplat mapper decides and the fusion takes from it,
    defined once per robot preset (``front_region: {width, depth, rear}``) [m]: ``width`` across,
    ``depth`` ahead of base_link, ``rear`` behind it (0: the paper's region; the default 1 m covers the
    Ghost's footprint plus its inscribed radius). Checked where it is used (``FrontRegion``)."""

    width: float = 8.0
    depth: float = 4.0
    rear: float = 1.0

    def fields(self) -> dict[str, float]:
        """As the ``front_width`` / ``front_depth`` / ``front_rear`` fields of the mapper's and the fusion's configs."""
        return dict(zip(FRONT_REGION_FIELDS, (self.width, self.depth, self.rear), strict=True))


@dataclass(frozen=True)
class RobotConfig:
    """A robot preset. Lengths in metres; ``T_base_lidar`` and ``T_base_camera`` are 4x4 with
    the camera transform to its optical frame (z forward, x right, y down)."""

    name: str
    length: float
    width: float
    height: float
    motion_model: str
    limits: Limits
    T_base_lidar: np.ndarray
    T_base_camera: np.ndarray
    frames: dict = field(default_factory=dict)
    camera: dict = field(default_factory=dict)
    lidar: dict = field(default_factory=dict)
    front_region: FrontRegionSize = field(default_factory=FrontRegionSize)

    @property
    def inscribed_radius(self) -> float:
        return 0.5 * min(self.length, self.width)

    @property
    def circumscribed_radius(self) -> float:
        return 0.5 * float(np.hypot(self.length, self.width))

    @property
    def T_lidar_camera(self) -> np.ndarray:
        return np.linalg.inv(self.T_base_lidar) @ self.T_base_camera

    @property
    def T_camera_lidar(self) -> np.ndarray:
        """The paper's T_lidar->cam: maps LiDAR points into the camera optical frame."""
        return np.linalg.inv(self.T_base_camera) @ self.T_base_lidar

    def footprint_polygon(self) -> np.ndarray:
        """Footprint corners [4, 2] in base_link."""
        hl, hw = self.length / 2, self.width / 2
        return np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])

    def camera_model(self) -> CameraModel:
        c = self.camera
        return CameraModel.from_fov(int(c["width"]), int(c["height"]), float(c["hfov_deg"]), c.get("D", (0, 0, 0, 0, 0)))

    def frame(self, role: str) -> str:
        return self.frames.get(role, {"base": "base_link", "lidar": "lidar_link", "camera": "camera_optical_frame"}[role])


@dataclass(frozen=True)
class RobotState:
    """Robot pose in the fixed frame and body velocity: the MPPI follower's input and the
    simulator's state.

    Attributes:
        x, y: [m] base_link position; yaw: [rad] heading (odom / world frame).
        vx, vy: [m/s]; wz: [rad/s] (base_link).
        stamp_ns: time of the odometry sample (None: as fresh as the compute call; the simulator
            leaves it None).
    """

    x: float
    y: float
    yaw: float
    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0
    stamp_ns: int | None = None

    @property
    def pose(self) -> np.ndarray:
        """[x, y, yaw] float64."""
        return np.array([self.x, self.y, self.yaw])

    @property
    def velocity(self) -> np.ndarray:
        """[vx, vy, wz] float32."""
        return np.array([self.vx, self.vy, self.wz], np.float32)

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])

    @property
    def twist(self) -> tuple[float, float, float]:
        return (self.vx, self.vy, self.wz)


def load_robot(name_or_path: str) -> RobotConfig:
    """Load a preset by name (``ghost``, ``jackal``) or from a YAML path."""
    p = Path(name_or_path)
    if not p.suffix:
        p = config_dir() / "robots" / f"{name_or_path}.yaml"
    if not p.is_file():
        avail = sorted(f.stem for f in (config_dir() / "robots").glob("*.yaml"))
        raise FileNotFoundError(f"robot preset '{name_or_path}' not found ({p}); available: {avail}")
    d = yaml.safe_load(p.read_text())
    try:
        mm = d["motion_model"]
        check_choice("motion_model", mm, MOTION_MODELS, hint=f"robot preset {p}")
        fp = d["footprint"]
        robot = RobotConfig(
            name=d["name"],
            length=float(fp["length"]),
            width=float(fp["width"]),
            height=float(d["height"]),
            motion_model=mm,
            limits=Limits(**{k: float(v) for k, v in d["limits"].items()}),
            T_base_lidar=_transform(d["extrinsics"]["T_base_lidar"], "T_base_lidar"),
            T_base_camera=_transform(d["extrinsics"]["T_base_camera"], "T_base_camera"),
            frames=dict(d.get("frames", {})),
            camera=dict(d.get("camera", {})),
            lidar=dict(d.get("lidar", {})),
            front_region=FrontRegionSize(**{k: float(v) for k, v in d.get("front_region", {}).items()}),
        )
    except KeyError as exc:
        raise ValueError(f"robot preset {p} lacks key {exc}") from exc
    except TypeError as exc:  # an unknown front_region key
        raise ValueError(f"robot preset {p}: front_region: {exc}") from exc
    for name in ("length", "width", "height"):
        check_range(name, getattr(robot, name), 0, lo_open=True, unit="m", hint=f"robot preset {p}")
    return robot
