"""sensor_msgs/PointCloud2 <-> numpy structured arrays, for any field layout.

A cloud's bytes are viewed through a numpy dtype built from its PointFields (offsets, padding,
``point_step`` larger than the fields, ``count`` > 1 as sub-arrays), so conversion is one vectorised
copy. Organized clouds (``height`` > 1) keep their ``row_step`` padding handled; the result is flat
``[height * width]`` in row-major order. Big-endian clouds are byte-swapped to native order.
"""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from splatblox_ros.convert import ConversionError

# PointField datatype -> numpy base type
_DATATYPES = {
    PointField.INT8: np.dtype("i1"),
    PointField.UINT8: np.dtype("u1"),
    PointField.INT16: np.dtype("i2"),
    PointField.UINT16: np.dtype("u2"),
    PointField.INT32: np.dtype("i4"),
    PointField.UINT32: np.dtype("u4"),
    PointField.FLOAT32: np.dtype("f4"),
    PointField.FLOAT64: np.dtype("f8"),
}
_TO_DATATYPE = {(v.kind, v.itemsize): k for k, v in _DATATYPES.items()}

#: The Ouster OS1 driver's point layout (ouster_ros "original" PointOS1), point_step 48.
OS1_DTYPE = np.dtype(
    {
        "names": ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "ambient", "range"],
        "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2", "<u2", "<u2", "<u4"],
        "offsets": [0, 4, 8, 16, 20, 24, 26, 28, 32],
        "itemsize": 48,
    }
)

#: KITTI's Velodyne layout: x, y, z, intensity as float32, point_step 16.
KITTI_DTYPE = np.dtype({"names": ["x", "y", "z", "intensity"], "formats": ["<f4"] * 4, "offsets": [0, 4, 8, 12], "itemsize": 16})


def cloud_dtype(msg: PointCloud2) -> np.dtype:
    """The numpy dtype (byte order of the message) that views one point of ``msg``."""
    names, formats, offsets = [], [], []
    order = ">" if msg.is_bigendian else "<"
    for f in msg.fields:
        if f.datatype not in _DATATYPES:
            raise ConversionError(f"PointCloud2 field '{f.name}': unknown datatype {f.datatype}")
        if f.name in names:
            raise ConversionError(f"PointCloud2 field '{f.name}' appears twice")
        base = _DATATYPES[f.datatype].newbyteorder(order)
        count = int(f.count) if f.count > 0 else 1
        if f.offset + base.itemsize * count > msg.point_step:
            raise ConversionError(
                f"PointCloud2 field '{f.name}' (offset {f.offset}, {count} x {base.itemsize} B) "
                f"overruns point_step {msg.point_step}"
            )
        names.append(f.name)
        formats.append(base if count == 1 else (base, (count,)))
        offsets.append(int(f.offset))
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": int(msg.point_step)})


def cloud_fields(msg: PointCloud2) -> list[str]:
    """Names of the cloud's fields."""
    return [f.name for f in msg.fields]


def _validate(msg: PointCloud2) -> None:
    if msg.point_step <= 0:
        raise ConversionError(f"PointCloud2 point_step must be > 0, got {msg.point_step}")
    if msg.width * msg.point_step > msg.row_step and msg.height > 0 and msg.width > 0:
        raise ConversionError(
            f"PointCloud2 row_step {msg.row_step} is smaller than width*point_step = {msg.width * msg.point_step}"
        )
    need = msg.row_step * msg.height
    if len(msg.data) != need:
        raise ConversionError(
            f"PointCloud2 data has {len(msg.data)} bytes, expected row_step*height = "
            f"{msg.row_step}*{msg.height} = {need}"
        )


def cloud_to_array(msg: PointCloud2, skip_nans: bool = False) -> np.ndarray:
    """Structured array [height * width] (native byte order) of every point of ``msg``.

    ``skip_nans`` drops points whose x, y or z is NaN or infinite (requires those fields).
    """
    _validate(msg)
    dt = cloud_dtype(msg)
    n = msg.width * msg.height
    buf = np.frombuffer(msg.data, dtype=np.uint8)
    if n == 0:
        arr = np.zeros(0, dtype=dt)
    elif msg.row_step == msg.width * msg.point_step:
        arr = buf[: n * msg.point_step].copy().view(dt)  # a byte copy, then a free view
    else:  # padded rows: drop the padding of each row
        rows = buf[: msg.row_step * msg.height].reshape(msg.height, msg.row_step)[:, : msg.width * msg.point_step]
        arr = np.ascontiguousarray(rows).reshape(-1).view(dt)
    if msg.is_bigendian:
        arr = arr.astype(arr.dtype.newbyteorder("="))
    if skip_nans:
        arr = arr[_finite_xyz(arr)]
    return arr


def _finite_xyz(arr: np.ndarray) -> np.ndarray:
    missing = [c for c in "xyz" if c not in (arr.dtype.names or ())]
    if missing:
        raise ConversionError(f"PointCloud2 lacks field(s) {missing}: cannot read x/y/z")
    ok = np.ones(arr.shape[0], dtype=bool)
    if arr.shape[0] == 0:  # reshape(0, -1) is ambiguous
        return ok
    for c in "xyz":
        ok &= np.isfinite(arr[c].reshape(arr.shape[0], -1)).all(axis=1)
    return ok


def xyz_from_cloud(msg: PointCloud2, skip_nans: bool = True) -> np.ndarray:
    """Points [N, 3] float32 (the cloud's frame). Raises when x, y or z is missing."""
    fields = {f.name: f for f in msg.fields}
    missing = [c for c in "xyz" if c not in fields]
    if missing:
        raise ConversionError(f"PointCloud2 lacks field(s) {missing}: cannot read x/y/z")
    _validate(msg)
    fx, fy, fz = fields["x"], fields["y"], fields["z"]
    fast = (
        not msg.is_bigendian
        and all(f.datatype == PointField.FLOAT32 for f in (fx, fy, fz))
        and (fy.offset, fz.offset) == (fx.offset + 4, fx.offset + 8)
        and fx.offset % 4 == 0
        and msg.point_step % 4 == 0
        and msg.row_step == msg.width * msg.point_step
    )
    n = msg.width * msg.height
    if fast:  # one strided copy out of the message buffer
        words = np.frombuffer(msg.data, dtype="<f4", count=n * msg.point_step // 4).reshape(n, msg.point_step // 4)
        i = fx.offset // 4
        xyz = words[:, i : i + 3].astype(np.float32)
    else:
        arr = cloud_to_array(msg)
        xyz = np.empty((arr.shape[0], 3), dtype=np.float32)
        xyz[:, 0], xyz[:, 1], xyz[:, 2] = arr["x"], arr["y"], arr["z"]
    if skip_nans:
        xyz = xyz[np.isfinite(xyz).all(axis=1)]
    return xyz


def array_to_cloud(arr: np.ndarray, header: Header, height: int = 1, is_dense: bool | None = None) -> PointCloud2:
    """PointCloud2 from a structured array [N] (any layout; its itemsize is the point_step).

    ``height`` > 1 makes an organized cloud of ``N / height`` columns. Only little-endian output.
    """
    if arr.dtype.names is None:
        raise ConversionError("array_to_cloud needs a structured array (named fields)")
    arr = np.ascontiguousarray(arr)
    if arr.size % max(height, 1):
        raise ConversionError(f"{arr.size} points do not fill {height} rows")
    if any(f[0].byteorder == ">" for f in arr.dtype.fields.values()):
        arr = arr.astype(arr.dtype.newbyteorder("<"))
    fields = []
    for name in arr.dtype.names:
        ftype, offset = arr.dtype.fields[name][:2]
        base, shape = (ftype.subdtype if ftype.subdtype else (ftype, ()))
        key = (base.kind, base.itemsize)
        if key not in _TO_DATATYPE:
            raise ConversionError(f"field '{name}': dtype {base} has no PointField datatype")
        count = int(np.prod(shape)) if shape else 1
        fields.append(PointField(name=name, offset=int(offset), datatype=_TO_DATATYPE[key], count=count))
    msg = PointCloud2()
    msg.header = header
    msg.height = int(height) if arr.size else 1
    msg.width = int(arr.size // max(height, 1))
    msg.fields = fields
    msg.is_bigendian = False
    msg.point_step = int(arr.dtype.itemsize)
    msg.row_step = msg.point_step * msg.width
    msg.data = arr.tobytes()
    if is_dense is None:
        is_dense = bool(all(c in arr.dtype.names for c in "xyz") and _finite_xyz(arr).all()) if arr.size else True
    msg.is_dense = is_dense
    return msg


def xyz_to_cloud(points: np.ndarray, header: Header, **extra: np.ndarray) -> PointCloud2:
    """PointCloud2 with float32 x, y, z from [N, 3] plus extra per-point float32 fields."""
    names = ["x", "y", "z", *extra]
    arr = np.zeros(len(points), dtype=np.dtype({"names": names, "formats": ["<f4"] * len(names)}))
    arr["x"], arr["y"], arr["z"] = points[:, 0], points[:, 1], points[:, 2]
    for k, v in extra.items():
        arr[k] = v
    return array_to_cloud(arr, header)
