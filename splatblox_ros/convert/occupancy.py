"""nav_msgs/OccupancyGrid <-> Grid2D.

OccupancyGrid's ``info.origin`` is the corner of cell (0, 0); Grid2D's origin is that cell's centre.
Only axis-aligned grids (origin yaw 0) are supported, which is what every node here publishes.
"""

from __future__ import annotations

import math

import numpy as np
from nav_msgs.msg import OccupancyGrid
from std_msgs.msg import Header

from splatblox_ros.convert import ConversionError
from splatblox_ros.core.costmap import occupancy_from_costs
from splatblox_ros.core.grid import Grid2D


def costmap_to_occupancy(grid: Grid2D, header: Header, map_load_time_ns: int | None = None) -> OccupancyGrid:
    """OccupancyGrid from a grid of Nav2 uint8 costs (translated with Nav2's table)."""
    if grid.data.dtype != np.uint8:
        raise ConversionError(f"costmap grid must hold uint8 Nav2 costs, got {grid.data.dtype}")
    return occupancy_values_to_msg(grid, occupancy_from_costs(grid.data), header)


def occupancy_values_to_msg(grid: Grid2D, values: np.ndarray, header: Header) -> OccupancyGrid:
    """OccupancyGrid from int8 occupancy values [rows, cols] laid out as ``grid``."""
    msg = OccupancyGrid()
    msg.header = header
    msg.info.map_load_time = header.stamp
    msg.info.resolution = float(grid.resolution)
    msg.info.height, msg.info.width = (int(v) for v in grid.shape)
    msg.info.origin.position.x = grid.origin[0] - grid.resolution / 2.0
    msg.info.origin.position.y = grid.origin[1] - grid.resolution / 2.0
    msg.info.origin.position.z = float(grid.z)
    msg.info.origin.orientation.w = 1.0
    msg.data = np.ascontiguousarray(values, dtype=np.int8).tobytes()
    return msg


#: Sanity limits of a received OccupancyGrid (beyond them it is malformed, not a map): cell size [m],
#: side [m] and origin coordinates [m].
MAX_RESOLUTION = 100.0
#: [m] finer than this is not a navigation costmap: the follower's footprint kernel alone would need
#: (0.5 m / resolution)^2 cells (test_fuzz found 1e-19 m: an allocation error escaped the callback)
MIN_RESOLUTION = 1e-3
MAX_EXTENT = 100_000.0
MAX_COORDINATE = 1e7


def occupancy_to_grid(msg: OccupancyGrid) -> Grid2D:
    """Grid2D of the int8 occupancy values (-1 unknown, 0..100) of an OccupancyGrid."""
    info = msg.info
    rows, cols = int(info.height), int(info.width)
    if rows == 0 or cols == 0:
        raise ConversionError(f"OccupancyGrid has zero size ({cols}x{rows})")
    if not MIN_RESOLUTION <= info.resolution <= MAX_RESOLUTION:
        raise ConversionError(f"OccupancyGrid info.resolution must be in [{MIN_RESOLUTION}, {MAX_RESOLUTION}] m, "
                              f"got {info.resolution}")
    if max(rows, cols) * info.resolution > MAX_EXTENT:
        raise ConversionError(f"OccupancyGrid is {cols * info.resolution:.0f} x {rows * info.resolution:.0f} m: "
                              f"more than {MAX_EXTENT:.0f} m is no costmap")
    p = info.origin.position
    if not all(math.isfinite(v) and abs(v) <= MAX_COORDINATE for v in (p.x, p.y, p.z)):
        raise ConversionError(f"OccupancyGrid info.origin.position must be finite within {MAX_COORDINATE:.0e} m, "
                              f"got ({p.x}, {p.y}, {p.z})")
    if len(msg.data) != rows * cols:
        raise ConversionError(f"OccupancyGrid data has {len(msg.data)} cells, expected width*height = {cols}*{rows}")
    q = info.origin.orientation
    if abs(q.x) > 1e-6 or abs(q.y) > 1e-6 or abs(q.z) > 1e-6:
        raise ConversionError("OccupancyGrid info.origin is rotated: only axis-aligned grids are supported")
    data = np.frombuffer(msg.data, dtype=np.int8) if not isinstance(msg.data, list) else np.asarray(msg.data, np.int8)
    res = float(info.resolution)
    origin = (info.origin.position.x + res / 2.0, info.origin.position.y + res / 2.0)
    return Grid2D(data.reshape(rows, cols).copy(), origin, res, float(info.origin.position.z))
