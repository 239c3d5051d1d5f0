"""Reference checks of a ``splatblox-frame`` output folder on a KITTI object frame (issue #19).

The reference is what the data themselves say, not what the pipeline computed: the labelled 3D
boxes (objects) and the LiDAR geometry (the LiDAR ESDF of the same scan, and which cells hold a
LiDAR point that projects into the image, i.e. what the camera sees). All grids are the frame
tool's, in the base (= Velodyne) frame.

- ``road_kept``: of the front-region cells the LiDAR ESDF keeps free (> ``FREE_M``), that the camera
  sees and that lie outside every labelled box, the share the fused ESDF keeps free (> ``FREE_M``).
- ``object_lethal``: per labelled object inside the front region, the share of its in-band LiDAR
  points (0.3-1.1 m above the box bottom, the LiDAR obstacle band) in lethal fused cells (or within
  one cell of one).
- ``lethal_excess``: fused costmap lethal cells in the front region minus (the LiDAR costmap's
  lethal cells there + the labelled objects' footprint cells, dilated by one cell).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from splatblox_ros.core.costmap import LETHAL, InflationConfig, costs_from_distance
from splatblox_ros.core.fusion import resample
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.traversability.region import FrontRegion
from splatblox_ros.datasets.kitti import ObjectLabel, read_calib, read_labels

#: [m] a cell farther than this from every obstacle is free (the issue's measure).
FREE_M = 0.3


def load_grid(path: Path, key: str = "distance") -> Grid2D:
    z = np.load(path)
    return Grid2D(z[key], tuple(z["origin"]), float(z["resolution"]))


def objects(root: Path, idx: str) -> list[ObjectLabel]:
    return [o for o in read_labels(root / "label_2" / f"{idx}.txt") if o.type != "DontCare"]


def rect_from_velo(root: Path, idx: str) -> np.ndarray:
    """4x4 KITTI rectified camera frame <- Velodyne."""
    raw = read_calib(root / "calib" / f"{idx}.txt")
    R0 = np.eye(4)
    R0[:3, :3] = raw["R0_rect"].reshape(3, 3)
    Tr = np.eye(4)
    Tr[:3] = raw["Tr_velo_to_cam"].reshape(3, 4)
    return R0 @ Tr


def _to_rect(T: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    return (T @ np.column_stack([xyz, np.ones(len(xyz))]).T).T[:, :3]


def footprint(o: ObjectLabel, grid: Grid2D, T_rect_velo: np.ndarray) -> np.ndarray:
    """[rows, cols] bool: cells whose centre lies inside the object's box, at its mid height."""
    X, Y = grid.cell_centres()
    centre_velo = np.linalg.solve(T_rect_velo, np.r_[o.location[0], o.location[1] - o.dims[0] / 2, o.location[2], 1.0])
    xyz = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, centre_velo[2])])
    return o.points_inside(_to_rect(T_rect_velo, xyz)).reshape(grid.shape)


@dataclass
class FrameCheck:
    road_cells: int  # LiDAR-free, camera-seen, outside the boxes, in F
    road_kept: float
    object_lethal: dict[str, float]  # objects inside F only
    fused_lethal: int
    lidar_lethal: int
    object_cells: int
    known_fraction: float

    @property
    def lethal_excess(self) -> int:
        return self.fused_lethal - (self.lidar_lethal + self.object_cells)


def check_frame(out: Path, root: Path, idx: str, region: FrontRegion, inscribed_radius: float) -> FrameCheck:
    fused = load_grid(out / "fused_esdf.npz")
    lidar = Grid2D(resample(load_grid(out / "lidar_esdf.npz"), fused), fused.origin, fused.resolution)
    costmap = load_grid(out / "costmap.npz", "data")
    in_f = region.grid_mask(fused, np.eye(4))
    pc = np.load(out / "point_costs.npy")
    T = rect_from_velo(root, idx)

    seen = np.zeros(fused.shape, bool)
    r, c, ok = fused.index_of(pc[pc[:, 4] == 1, :2])
    seen[r[ok], c[ok]] = True

    boxes = np.zeros(fused.shape, bool)
    lethal_frac = {}
    fused_near = Grid2D(ndimage.minimum_filter(np.nan_to_num(fused.data, nan=np.inf), size=3), fused.origin, fused.resolution)
    rect = _to_rect(T, pc[:, :3].astype(np.float64))
    for o in objects(root, idx):
        fp = footprint(o, fused, T)
        boxes |= ndimage.binary_dilation(fp)
        if not (fp & in_f).any():
            continue
        inside = o.points_inside(rect, ground_margin=0.2)
        height = o.location[1] - rect[inside, 1]
        band = (height >= 0.3) & (height <= 1.1)
        xy = pc[inside][band, :2]
        lethal_frac[o.type] = float(np.mean(fused_near.sample(xy) <= 0.0)) if len(xy) else float("nan")

    with np.errstate(invalid="ignore"):
        road = in_f & seen & ~boxes & (lidar.data > FREE_M)
        kept = road & (fused.data > FREE_M)
    lidar_costs = costs_from_distance(lidar.data, InflationConfig(inscribed_radius=min(inscribed_radius, 0.8)))
    gs = load_grid(out / "gsplat_esdf.npz")
    gs_in_f = region.grid_mask(gs, np.eye(4))
    return FrameCheck(
        road_cells=int(road.sum()),
        road_kept=float(kept.sum() / max(road.sum(), 1)),
        object_lethal=lethal_frac,
        fused_lethal=int(np.sum(in_f & (costmap.data == 100))),
        lidar_lethal=int(np.sum(in_f & (lidar_costs == LETHAL))),
        object_cells=int(np.sum(in_f & boxes)),
        known_fraction=float(np.isfinite(gs.data[gs_in_f]).mean()),
    )
