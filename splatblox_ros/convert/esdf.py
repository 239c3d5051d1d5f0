"""The ESDF slice wire format (DESIGN.md): an organized PointCloud2 that is also a dense 2D grid.

``height`` = rows (y), ``width`` = columns (x), row-major; fields ``x, y, z, distance``, float32
little-endian, point_step 16. ``x, y`` are cell centres in ``header.frame_id`` (``odom``), ``z`` the
slice height, ``distance`` the signed Euclidean distance in metres to the nearest obstacle (negative
inside), NaN where unobserved. The grid is axis-aligned in the frame; resolution and origin follow
from the first points. :func:`esdf_to_cloud` writes it and :func:`esdf_from_cloud` is the one reader
that every consumer (fusion, follower, tests, demo) uses.
"""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from splatblox_ros.convert import ConversionError
from splatblox_ros.core.grid import Grid2D

_FIELDS = ("x", "y", "z", "distance")


def esdf_to_cloud(grid: Grid2D, header: Header) -> PointCloud2:
    """ESDF slice message of a grid of distances (``grid.data`` [rows, cols], metres, NaN unknown)."""
    rows, cols = grid.shape
    if rows == 0 or cols == 0:
        raise ConversionError("ESDF grid is empty")
    buf = np.empty((rows, cols, 4), dtype="<f4")
    buf[:, :, 0] = grid.xs()[None, :]
    buf[:, :, 1] = grid.ys()[:, None]
    buf[:, :, 2] = grid.z
    buf[:, :, 3] = grid.data
    msg = PointCloud2()
    msg.header = header
    msg.height, msg.width = rows, cols
    msg.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, n in enumerate(_FIELDS)]
    msg.is_bigendian = False
    msg.point_step = 16
    msg.row_step = 16 * cols
    msg.is_dense = False
    msg.data = buf.tobytes()
    return msg


def esdf_from_cloud(msg: PointCloud2) -> Grid2D:
    """Grid2D of distances from an ESDF slice message (see the module docstring)."""
    names = [f.name for f in msg.fields]
    if names[:4] != list(_FIELDS) or msg.point_step != 16 or msg.is_bigendian:
        raise ConversionError(
            f"ESDF slice must have fields x, y, z, distance (float32 LE, point_step 16); got {names}, "
            f"point_step {msg.point_step}"
        )
    if any(f.datatype != PointField.FLOAT32 or f.offset != 4 * i for i, f in enumerate(msg.fields[:4])):
        raise ConversionError("ESDF slice fields must be float32 at offsets 0, 4, 8, 12")
    rows, cols = int(msg.height), int(msg.width)
    if rows == 0 or cols == 0:
        raise ConversionError(f"ESDF slice has zero size ({cols}x{rows})")
    if len(msg.data) != rows * cols * 16 or msg.row_step != cols * 16:
        raise ConversionError(f"ESDF slice data has {len(msg.data)} bytes, expected {rows}*{cols}*16")
    buf = np.frombuffer(msg.data, dtype="<f4").reshape(rows, cols, 4)
    x0, y0 = float(buf[0, 0, 0]), float(buf[0, 0, 1])
    if cols > 1:
        res = float(buf[0, 1, 0]) - x0
    elif rows > 1:
        res = float(buf[1, 0, 1]) - y0
    else:
        raise ConversionError("ESDF slice of one cell has no resolution")
    if not res > 0:
        raise ConversionError(f"ESDF slice x/y do not increase along columns/rows (resolution {res})")
    # The grid must be regular: check the last row/column against origin + index * resolution.
    tol = max(1e-3, 1e-5 * max(abs(x0), abs(y0)))
    if abs(buf[-1, -1, 0] - (x0 + (cols - 1) * res)) > tol * cols or abs(buf[-1, -1, 1] - (y0 + (rows - 1) * res)) > tol * rows:
        raise ConversionError("ESDF slice x/y are not a regular axis-aligned grid")
    return Grid2D(buf[:, :, 3].copy(), (x0, y0), round(res, 6), float(buf[0, 0, 2]))
