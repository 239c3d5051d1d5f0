"""PointCloud2 <-> numpy: random layouts (hypothesis), OS1 layout, malformed clouds, real KITTI scan."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import PointCloud2, PointField

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.pointcloud import (
    KITTI_DTYPE,
    OS1_DTYPE,
    array_to_cloud,
    cloud_to_array,
    xyz_from_cloud,
)
from splatblox_ros.convert.time import make_header
from test.conftest import shared_data

TYPES = {
    PointField.INT8: "i1", PointField.UINT8: "u1", PointField.INT16: "i2", PointField.UINT16: "u2",
    PointField.INT32: "i4", PointField.UINT32: "u4", PointField.FLOAT32: "f4", PointField.FLOAT64: "f8",
}


@st.composite
def layouts(draw):
    """Random field list with gaps, counts, a point_step with slack, organized size, row padding, endianness."""
    nfields = draw(st.integers(1, 6))
    names = ["x", "y", "z", "intensity", "ring", "t"][:nfields]
    fields, offset = [], 0
    for name in names:
        dt = draw(st.sampled_from(sorted(TYPES)))
        size = np.dtype(TYPES[dt]).itemsize
        offset += draw(st.integers(0, 3))  # padding between fields, unaligned on purpose
        count = draw(st.sampled_from([1, 1, 1, 2, 3]))
        fields.append((name, offset, dt, count))
        offset += size * count
    point_step = offset + draw(st.integers(0, 9))
    height = draw(st.integers(1, 4))
    width = draw(st.integers(0, 17))
    row_pad = draw(st.integers(0, 7))
    big = draw(st.booleans())
    return fields, point_step, height, width, row_pad, big


def _build(fields, point_step, height, width, row_pad, big, rng):
    order = ">" if big else "<"
    dt = np.dtype({
        "names": [f[0] for f in fields],
        "formats": [(np.dtype(TYPES[f[2]]).newbyteorder(order), (f[3],)) if f[3] > 1 else np.dtype(TYPES[f[2]]).newbyteorder(order) for f in fields],
        "offsets": [f[1] for f in fields],
        "itemsize": point_step,
    })
    raw = rng.integers(0, 256, size=height * width * point_step, dtype=np.uint8)
    arr = raw.view(dt)
    row_step = width * point_step + row_pad
    rows = np.zeros((height, row_step), np.uint8)
    rows[:, : width * point_step] = raw.reshape(height, width * point_step)
    rows[:, width * point_step:] = 0xAB  # garbage in the padding must not leak into points
    msg = PointCloud2()
    msg.header = make_header("lidar_link", 7)
    msg.height, msg.width = height, width
    msg.fields = [PointField(name=n, offset=o, datatype=d, count=c) for n, o, d, c in fields]
    msg.is_bigendian = big
    msg.point_step, msg.row_step = point_step, row_step
    msg.data = rows.tobytes()
    return msg, arr


def _equal(a, b) -> bool:
    for name in a.dtype.names:
        x, y = np.asarray(a[name]), np.asarray(b[name])
        if x.dtype.kind == "f":
            if not np.array_equal(x.astype(x.dtype.newbyteorder("=")), y, equal_nan=True):
                return False
        elif not np.array_equal(x, y):
            return False
    return True


@settings(max_examples=150, deadline=None)
@given(layouts(), st.integers(0, 2**31))
def test_any_layout_reads_back_exactly(layout, seed):
    msg, expected = _build(*layout, np.random.default_rng(seed))
    arr = cloud_to_array(msg)
    assert arr.shape == (msg.height * msg.width,)
    assert _equal(expected, arr)
    assert all(arr.dtype[n].byteorder in ("=", "|", "<") for n in arr.dtype.names)  # native after reading
    # and back out: a little-endian cloud with the same values
    out = array_to_cloud(arr, msg.header, height=msg.height if arr.size else 1)
    again = cloud_to_array(out)
    assert _equal(arr, again)
    assert out.point_step == msg.point_step and not out.is_bigendian


def test_os1_layout_round_trip_and_xyz():
    rng = np.random.default_rng(1)
    a = np.zeros(32 * 1024, OS1_DTYPE)
    for name in OS1_DTYPE.names:
        a[name] = rng.integers(0, 1000, a.size)
    a["x"] = rng.normal(size=a.size)
    a["x"][5] = np.nan
    msg = array_to_cloud(a, make_header("os_sensor", 1), height=32)
    assert (msg.height, msg.width, msg.point_step) == (32, 1024, 48)
    assert [f.name for f in msg.fields] == ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "ambient", "range"]
    assert not msg.is_dense
    b = cloud_to_array(msg)
    assert _equal(a, b)
    assert len(cloud_to_array(msg, skip_nans=True)) == a.size - 1
    xyz = xyz_from_cloud(msg)
    assert xyz.shape == (a.size - 1, 3) and xyz.dtype == np.float32
    np.testing.assert_array_equal(xyz_from_cloud(msg, skip_nans=False)[:, 0], a["x"])


def _cloud(**kw):
    a = np.zeros(4, KITTI_DTYPE)
    msg = array_to_cloud(a, make_header("l", 0))
    for k, v in kw.items():
        setattr(msg, k, v)
    return msg


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"data": bytes(63)}, "data has 63 bytes"),
        ({"point_step": 0}, "point_step"),
        ({"row_step": 10}, "row_step"),
        ({"fields": [PointField(name="x", offset=0, datatype=99, count=1)]}, "unknown datatype"),
        ({"fields": [PointField(name="x", offset=14, datatype=PointField.FLOAT32, count=1)]}, "overruns point_step"),
    ],
)
def test_malformed_clouds_raise_naming_the_problem(kw, words):
    with pytest.raises(ConversionError, match=words):
        cloud_to_array(_cloud(**kw))


def test_missing_xyz_is_a_clear_error():
    a = np.zeros(3, np.dtype([("intensity", "<f4")]))
    msg = array_to_cloud(a, make_header("l", 0))
    with pytest.raises(ConversionError, match=r"lacks field\(s\) \['x', 'y', 'z'\]"):
        xyz_from_cloud(msg)
    with pytest.raises(ConversionError, match="lacks field"):
        cloud_to_array(msg, skip_nans=True)


def test_real_kitti_scan_round_trip():
    path = shared_data("kitti_object", "velodyne", "000000.bin")
    raw = np.fromfile(path, dtype="<f4").reshape(-1, 4)
    assert raw.shape[0] == 115384
    arr = raw.copy().view(KITTI_DTYPE).ravel()
    msg = array_to_cloud(arr, make_header("velodyne", 0))
    back = cloud_to_array(msg)
    assert back.tobytes() == arr.tobytes()
    np.testing.assert_array_equal(xyz_from_cloud(msg, skip_nans=False), raw[:, :3])
