"""Synthetic costmaps for the MPPI tests (Nav2 costs from exact distances, as the fusion node makes them)."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from splatblox_ros.core.costmap import LETHAL, InflationConfig, costs_from_distance
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi.costmap_view import points_in_convex_polygon
from splatblox_ros.sim import CLASS_TABLE, RIGID, GroundMap, Heightfield, ObjectsBuilder, World


def costmap_from_lethal(lethal: np.ndarray, grid: Grid2D, inscribed: float, unknown: np.ndarray | None = None) -> Grid2D:
    """uint8 Nav2 costs for a lethal mask [rows, cols] laid out as ``grid``."""
    if lethal.any():
        d = distance_transform_edt(~lethal) * grid.resolution
    else:
        d = np.full(lethal.shape, 1e3)
    d = np.where(lethal, 0.0, d).astype(np.float32)
    if unknown is not None:
        d = np.where(unknown, np.nan, d)
    costs = costs_from_distance(d, InflationConfig(0.8, inscribed, 3.0))
    return Grid2D(costs, grid.origin, grid.resolution)


def empty(size=(20.0, 8.0), res=0.05, centre=(0.0, 0.0)) -> Grid2D:
    g = Grid2D.centred(centre, size[0], size[1], res, fill=0, dtype=np.uint8)
    return g


def corridor(width: float, inscribed: float, length: float = 4.0, res: float = 0.05) -> Grid2D:
    """Walls of lethal cells for |x| <= length/2, |y| > width/2 (the only way through is the corridor)."""
    g = Grid2D.centred((0.0, 0.0), 12.0, 8.0, res, fill=0, dtype=np.uint8)
    X, Y = g.cell_centres()
    lethal = (np.abs(X) <= length / 2) & (np.abs(Y) > width / 2)
    return costmap_from_lethal(lethal, g, inscribed)


def boxed_goal(goal=(3.0, 0.0), half=0.8, wall=0.15, inscribed=0.25) -> Grid2D:
    """A closed square wall around ``goal``: the goal cell is free but unreachable."""
    g = Grid2D.centred((0.0, 0.0), 12.0, 8.0, 0.05, fill=0, dtype=np.uint8)
    X, Y = g.cell_centres()
    m = np.maximum(np.abs(X - goal[0]), np.abs(Y - goal[1]))
    lethal = (m >= half) & (m <= half + wall)
    return costmap_from_lethal(lethal, g, inscribed)


def footprint_cells(grid: Grid2D, polygon: np.ndarray, pose) -> np.ndarray:
    """Values of the cells whose centre lies inside the footprint polygon [M, 2] at pose (x, y, yaw)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    poly = polygon @ np.array([[c, s], [-s, c]]) + np.asarray(pose[:2])[None]
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    X, Y = grid.cell_centres()
    box = (X >= lo[0] - grid.resolution) & (X <= hi[0] + grid.resolution) & (Y >= lo[1] - grid.resolution) & (Y <= hi[1] + grid.resolution)
    pts = np.stack([X[box], Y[box]], axis=1)
    inside = points_in_convex_polygon(pts, poly)
    return grid.data[box][inside]


def touches_lethal(grid: Grid2D, polygon: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """[N] bool: a footprint cell is lethal at each pose."""
    return np.array([bool((footprint_cells(grid, polygon, p) == LETHAL).any()) for p in poses])


# ------------------------------------------------------------------------------ simulator scenes


def box_world(boxes, bounds, robot, start):
    """A flat simulator world (``splatblox_ros.sim.World``) of rigid boxes ``[(class, (cx, cy),
    (hx, hy)), ...]`` [m] 1.5 m tall, a fence round ``bounds`` = (xmin, xmax, ymin, ymax) [m], the
    robot placed at ``start`` = (x, y, yaw)."""

    b = ObjectsBuilder()
    xmin, xmax, ymin, ymax = bounds
    cx, cy, hx, hy, t = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax), 0.5 * (xmax - xmin), 0.5 * (ymax - ymin), 0.06
    fence = [((cx, ymin), (hx + t, t)), ((cx, ymax), (hx + t, t)), ((xmin, cy), (t, hy + t)), ((xmax, cy), (t, hy + t))]
    for name, (x, y), (ex, ey) in [("fence", c, h) for c, h in fence] + list(boxes):
        b.box(CLASS_TABLE.id(name), (x, y, 0.75), (ex, ey, 0.75), 0.0, name)
    world = World(b.build(), Heightfield(), GroundMap.filled(bounds, 0.5, CLASS_TABLE.id("pavement")), bounds)
    world.place_robot(robot, *start)
    return world


def world_costmap(world, robot, resolution=0.05) -> Grid2D:
    """Nav2 costs of the world's rigid objects (0.8 m inflation): what perfect perception gives."""

    trav = world.traversability_grid(resolution)
    return costmap_from_lethal(trav.data == RIGID, trav, robot.inscribed_radius)


def observed_window(world_costs: Grid2D, xy, size=20.0, bins=1440, occlude=True) -> Grid2D:
    """A geometric sensor: the ``size`` m window of ``world_costs`` centred on ``xy`` with every
    cell hidden behind a lethal cell (seen from ``xy``, in ``bins`` polar bins; ``occlude``) or off
    the world unknown (255), as a LiDAR ESDF leaves unobserved space."""
    out = Grid2D.centred(xy, size, size, world_costs.resolution, fill=255, dtype=np.uint8)
    X, Y = out.cell_centres()
    out.data[:] = world_costs.sample(np.stack([X.ravel(), Y.ravel()], 1), fill=255).reshape(out.shape)
    if not occlude:
        return out
    dx, dy = X - xy[0], Y - xy[1]
    rng = np.hypot(dx, dy)
    b = ((np.arctan2(dy, dx) + np.pi) * (bins / (2 * np.pi))).astype(np.int64) % bins
    lethal = out.data == LETHAL
    first = np.full(bins, np.inf)
    np.minimum.at(first, b[lethal], rng[lethal])  # range of the first lethal cell per bearing
    out.data[rng > first[b] + 2.0 * out.resolution] = 255
    return out
