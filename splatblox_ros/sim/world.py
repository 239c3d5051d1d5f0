"""A simulated outdoor world: objects of semantic classes on a non-flat ground, a robot, and its
sensors (OS1-32 LiDAR, camera). ROS-free; the ``sim`` node and ``splatblox-sim-bag`` wrap it.

Frames: the world frame *is* ``odom`` (z up). ``base_link`` sits on the ground under the robot's
centre, tilted with the ground normal; the LiDAR and camera hang off it with the robot preset's
extrinsics. Time is integer nanoseconds; sensor noise is drawn from generators seeded by
``(world seed, sensor, stamp)``, so the same world, pose and stamp give the same data.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.robot import RobotConfig
from splatblox_ros.core.transforms import make_transform, rot_z
from splatblox_ros.sim.classes import CLASS_TABLE, ClassTable
from splatblox_ros.sim.ground import GroundMap, Heightfield
from splatblox_ros.sim.lidar import LidarConfig, make_scan
from splatblox_ros.sim.objects import Objects, inside_xy
from splatblox_ros.sim.raycast import RayCaster
from splatblox_ros.sim.render import Frame, RenderConfig, Renderer
from splatblox_ros.sim.robots import RobotState, advance, footprint_samples

#: Codes of the ground-truth traversability grid.
FREE, PLIABLE, RIGID = 0, 1, 2
_STREAM_LIDAR, _STREAM_CAMERA = 1, 2


@dataclass(frozen=True)
class LidarScan:
    """An organized scan with its ground truth.

    points: [beams, columns] ``OS1_DTYPE`` structured array, sensor frame.
    class_id: [beams, columns] uint8 class of the surface each ray returned from (0 = no return).
    obj: [beams, columns] int32 object index (-1 ground, -2 no return).
    """

    points: np.ndarray
    class_id: np.ndarray
    obj: np.ndarray


@dataclass(frozen=True)
class StepResult:
    """What one ``World.step`` did.

    collided: the commanded motion would have put the footprint into a rigid object; the robot
        stayed where it was and its velocity was zeroed.
    objects: indices of the rigid objects the footprint touched.
    classes: their class names.
    in_pliable: indices of the pliable objects the footprint overlaps after the step (allowed).
    state: the robot state after the step.
    """

    collided: bool
    objects: tuple[int, ...]
    classes: tuple[str, ...]
    in_pliable: tuple[int, ...]
    state: RobotState


class World:
    """Objects + ground + sensors + one robot."""

    def __init__(self, objects: Objects, heightfield: Heightfield, ground_map: GroundMap,
                 bounds: tuple[float, float, float, float], seed: int = 0, classes: ClassTable = CLASS_TABLE,
                 lidar: LidarConfig | None = None, render: RenderConfig | None = None,
                 body_band: tuple[float, float] = (0.05, 1.0)) -> None:
        """``bounds``: (xmin, xmax, ymin, ymax) [m] of the world; ``body_band``: [m] heights above the
        ground that an object must reach into to block a robot (its cross-section there is what the
        traversability grid and the collision check use)."""
        lidar = LidarConfig() if lidar is None else lidar
        render = RenderConfig() if render is None else render
        self.objects = objects
        self.heightfield = heightfield
        self.ground_map = ground_map
        self.bounds = tuple(float(b) for b in bounds)
        self.seed = int(seed)
        self.classes = classes
        self.lidar_cfg = lidar
        self.body_band = body_band
        self.caster = RayCaster(objects, heightfield, ground_map, classes.hit_rate)
        self.renderer = Renderer(self.caster, render, classes)
        self._lidar_bundle = lidar.bundle()
        self._rigid = np.nonzero(classes.is_rigid[objects.class_id])[0] if len(objects) else np.zeros(0, np.int64)
        self._pliable = np.nonzero(classes.is_pliable[objects.class_id])[0] if len(objects) else np.zeros(0, np.int64)
        zmin, zmax = objects.footprints_z()
        self._obj_zmin, self._obj_zmax = zmin, zmax
        self._obj_reach = self._xy_reach()
        self.robot: RobotConfig | None = None
        self.state: RobotState | None = None
        self._footprint: np.ndarray | None = None

    # ------------------------------------------------------------------ ground
    def ground_height(self, x, y) -> np.ndarray:
        """Ground height [m] at (x, y)."""
        return self.heightfield.height(np.asarray(x, np.float64), np.asarray(y, np.float64))

    def ground_pose(self, x: float, y: float, yaw: float) -> np.ndarray:
        """``T_odom_base`` (4x4) of a robot standing at (x, y) with heading ``yaw``: on the ground,
        its z axis along the ground normal."""
        n = self.heightfield.normal(np.float64(x), np.float64(y))
        Rz = rot_z(yaw)
        z = np.array([0.0, 0.0, 1.0])
        v = np.cross(z, n)
        s, c = np.linalg.norm(v), float(np.dot(z, n))
        if s < 1e-12:
            R_tilt = np.eye(3)
        else:
            k = v / s
            K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
            R_tilt = np.eye(3) + s * K + (1 - c) * K @ K
        return make_transform(R_tilt @ Rz, (x, y, float(self.ground_height(x, y))))

    # ------------------------------------------------------------------ robot
    def place_robot(self, robot: RobotConfig, x: float, y: float, yaw: float) -> None:
        """Put ``robot`` at (x, y, yaw), at rest."""
        self.robot = robot
        self.state = RobotState(float(x), float(y), float(yaw))
        self._footprint = footprint_samples(robot)

    def _require_robot(self) -> None:
        if self.robot is None or self.state is None:
            raise RuntimeError("no robot in the world: call place_robot() first")

    @property
    def T_odom_base(self) -> np.ndarray:
        """True pose of the robot's base_link (4x4)."""
        self._require_robot()
        return self.ground_pose(self.state.x, self.state.y, self.state.yaw)

    @property
    def T_odom_lidar(self) -> np.ndarray:
        return self.T_odom_base @ self.robot.T_base_lidar

    @property
    def T_odom_camera(self) -> np.ndarray:
        """True pose of the camera optical frame."""
        return self.T_odom_base @ self.robot.T_base_camera

    def footprint_contacts(self, x: float, y: float, yaw: float, which: np.ndarray) -> np.ndarray:
        """Indices (from ``which``) of objects the footprint at (x, y, yaw) overlaps in the body band."""
        self._require_robot()
        if which.size == 0:
            return which
        centre = np.array([x, y])
        near = which[np.linalg.norm(self.objects.params[which, :2] - centre, axis=1) <= self._obj_reach[which] + self.robot.circumscribed_radius]
        if near.size == 0:
            return near
        c, s = np.cos(yaw), np.sin(yaw)
        pts = self._footprint @ np.array([[c, s], [-s, c]]) + centre
        h = self.heightfield.height(pts[:, 0], pts[:, 1])
        hit = inside_xy(self.objects, pts, h + self.body_band[0], h + min(self.robot.height, self.body_band[1]), near)
        return near[np.any(hit, axis=0)]

    def step(self, cmd, dt: float) -> StepResult:
        """Advance the robot by ``dt`` seconds under command ``cmd`` = (vx, vy, wz) (body frame).

        Driving into pliable vegetation is allowed. A motion that would make the footprint touch a
        rigid object is refused: the robot stays, its velocity drops to zero, and the result says
        which objects it touched."""
        self._require_robot()
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt}")
        new = advance(self.robot, self.state, cmd, dt)
        touch = self.footprint_contacts(new.x, new.y, new.yaw, self._rigid)
        collided = touch.size > 0
        if collided:
            new = replace(self.state, vx=0.0, vy=0.0, wz=0.0)
        self.state = new
        plia = self.footprint_contacts(new.x, new.y, new.yaw, self._pliable)
        names = tuple(self.classes[int(self.objects.class_id[i])].name for i in touch)
        return StepResult(collided, tuple(int(i) for i in touch), names, tuple(int(i) for i in plia), new)

    # ------------------------------------------------------------------ sensors
    def _rng(self, stream: int, stamp_ns: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, stream, int(stamp_ns) & 0xFFFFFFFFFFFFFFFF])

    def lidar_scan_labeled(self, T_odom_lidar: np.ndarray, stamp_ns: int) -> LidarScan:
        """One OS1 scan from the LiDAR pose ``T_odom_lidar`` (4x4), with per-ray ground truth."""
        cfg = self.lidar_cfg
        rng = self._rng(_STREAM_LIDAR, stamp_ns)
        b = self._lidar_bundle
        hits = self.caster.cast(b, T_odom_lidar, cfg.max_range + 1.0, min_range=cfg.min_range * 0.5, rng=rng)
        t = b.to_grid(hits.t)
        dirs = b.to_grid(b.dirs.reshape(-1, 3))
        cls = b.to_grid(hits.class_id)
        obj = b.to_grid(hits.obj)
        refl = self.classes.reflectivity[cls] * (1.0 + 0.15 * rng.standard_normal(cls.shape))
        ambient = np.where(np.isfinite(t), 0.3 + 0.7 * self.classes.albedo[cls].mean(-1), 1.0)
        scan = make_scan(cfg, t, dirs, refl, ambient, rng)
        no_ret = scan["range"] == 0
        return LidarScan(scan, np.where(no_ret, 0, cls).astype(np.uint8), np.where(no_ret, -2, obj).astype(np.int32))

    def lidar_scan(self, T_odom_lidar: np.ndarray, stamp_ns: int) -> np.ndarray:
        """One OS1 scan [beams, columns] (``OS1_DTYPE``, sensor frame) from pose ``T_odom_lidar``."""
        return self.lidar_scan_labeled(T_odom_lidar, stamp_ns).points

    def render(self, camera: CameraModel, T_odom_cam: np.ndarray, stamp_ns: int = 0) -> Frame:
        """Camera frame ``(rgb [H, W, 3] uint8, class_id [H, W] uint8, depth [H, W] float32 m)`` from
        the optical-frame pose ``T_odom_cam``."""
        return self.renderer.render(camera, T_odom_cam, self._rng(_STREAM_CAMERA, stamp_ns))

    # ------------------------------------------------------------------ ground truth grids
    def _xy_reach(self) -> np.ndarray:
        """[M] radius [m] of each object's footprint around its centre."""
        p = self.objects.params
        k = self.objects.kind
        return np.where(k == 0, p[:, 4], np.hypot(p[:, 3], p[:, 4]))

    def _grid(self, resolution: float, bounds) -> Grid2D:
        xmin, xmax, ymin, ymax = self.bounds if bounds is None else bounds
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"bounds must be (xmin, xmax, ymin, ymax) with max > min, got {bounds}")
        if not resolution > 0:
            raise ValueError(f"resolution must be > 0 m, got {resolution}")
        cols = int(np.ceil((xmax - xmin) / resolution))
        rows = int(np.ceil((ymax - ymin) / resolution))
        return Grid2D(np.zeros((rows, cols), np.uint8), (xmin + resolution / 2, ymin + resolution / 2), resolution)

    def _rasterize(self, grid: Grid2D, which: np.ndarray, offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """[rows, cols] bool: cells whose centre (+ ``offset`` [m]) lies in the body-band cross-section of ``which``."""
        out = np.zeros(grid.shape, bool)
        if which.size == 0:
            return out
        ys, xs = grid.ys() + offset[1], grid.xs() + offset[0]
        c = self.objects.params[which, :2]
        reach = self._obj_reach[which]
        block = max(1, int(20000 // max(1, grid.cols)))
        for r0 in range(0, grid.rows, block):  # row blocks bound the [cells, objects] work
            r1 = min(grid.rows, r0 + block)
            y0, y1 = ys[r0], ys[r1 - 1]
            sel = which[(c[:, 1] + reach >= y0) & (c[:, 1] - reach <= y1)]
            if sel.size == 0:
                continue
            X, Y = np.meshgrid(xs, ys[r0:r1])
            pts = np.stack([X.ravel(), Y.ravel()], 1)
            h = self.heightfield.height(pts[:, 0], pts[:, 1])
            ins = inside_xy(self.objects, pts, h + self.body_band[0], h + self.body_band[1], sel)
            out[r0:r1] = np.any(ins, axis=1).reshape(r1 - r0, grid.cols)
        return out

    def traversability_grid(self, resolution: float = 0.05, bounds=None, supersample: int = 1) -> Grid2D:
        """Ground-truth traversability: uint8 ``FREE`` (0), ``PLIABLE`` (1), ``RIGID`` (2) per cell,
        from the objects' cross-sections in the body band. ``bounds`` = (xmin, xmax, ymin, ymax) [m],
        default the world's. ``supersample`` n > 1: a cell is rigid when any of n x n points spread
        over it is (rigid objects thinner than a cell - rails, stakes - are not missed)."""
        grid = self._grid(resolution, bounds)
        grid.data[self._rasterize(grid, self._pliable)] = PLIABLE
        rigid = np.zeros(grid.shape, bool)
        offsets = (np.arange(supersample) - 0.5 * (supersample - 1)) / max(supersample, 1) * resolution
        for dx in offsets:
            for dy in offsets:
                rigid |= self._rasterize(grid, self._rigid, (float(dx), float(dy)))
        grid.data[rigid] = RIGID
        return grid

    def cost_grid(self, resolution: float = 0.05, bounds=None) -> Grid2D:
        """Ground-truth traversal cost in [0, 1] per cell (float32): the ground class's cost, raised
        to the pliable vegetation's cost where it grows, 1 on rigid objects."""
        grid = self._grid(resolution, bounds)
        X, Y = grid.cell_centres()
        cost = self.classes.cost[self.ground_map.lookup(X.ravel(), Y.ravel())].reshape(grid.shape)
        trav = self.traversability_grid(resolution, bounds).data
        if self._pliable.size:
            pl_cost = np.zeros(grid.shape, np.float32)
            for cid in np.unique(self.objects.class_id[self._pliable]):  # per pliable class (a handful)
                sel = self._pliable[self.objects.class_id[self._pliable] == cid]
                m = self._rasterize(grid, sel)
                pl_cost[m] = np.maximum(pl_cost[m], self.classes.cost[cid])
            cost = np.maximum(cost, pl_cost)
        cost = np.where(trav == RIGID, 1.0, cost)
        return Grid2D(cost.astype(np.float32), grid.origin, grid.resolution)
