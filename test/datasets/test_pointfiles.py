"""Point file readers: every format round-trips the same points; no-returns dropped; clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.datasets.pointfiles import (
    PointFileError,
    numbered_scans,
    read_points,
    write_pcd,
    write_ply,
)


@pytest.fixture
def cloud():
    rng = np.random.default_rng(3)
    xyz = rng.normal(scale=5.0, size=(500, 3)).astype(np.float32)
    xyz[[7, 99, 300]] = 0.0  # no-returns
    inten = rng.uniform(0, 1, 500).astype(np.float32)
    return xyz, inten


def _expected(xyz, inten):
    keep = np.any(xyz != 0, axis=1)
    return xyz[keep], inten[keep]


def test_bin_roundtrip_drops_zero_points(tmp_path, cloud):
    xyz, inten = cloud
    np.column_stack([xyz, inten]).astype("<f4").tofile(tmp_path / "s.bin")
    p = read_points(tmp_path / "s.bin")
    ex, ei = _expected(xyz, inten)
    assert len(p) == 497 and p.dropped == 3
    np.testing.assert_array_equal(p.xyz, ex)
    np.testing.assert_array_equal(p.fields["intensity"], ei)
    assert len(read_points(tmp_path / "s.bin", drop_zero=False)) == 500


@pytest.mark.parametrize("binary", [True, False])
def test_ply_roundtrip(tmp_path, cloud, binary):
    xyz, inten = cloud
    write_ply(tmp_path / "s.ply", xyz, binary=binary, intensity=inten)
    p = read_points(tmp_path / "s.ply")
    ex, ei = _expected(xyz, inten)
    np.testing.assert_allclose(p.xyz, ex, atol=1e-5)
    np.testing.assert_allclose(p.fields["intensity"], ei, atol=1e-5)


def test_ply_big_endian_doubles_after_another_element(tmp_path):
    """A binary big-endian PLY with float64 fields and a fixed-size element before 'vertex'."""
    xyz = np.array([[1.0, 2.0, 3.0], [-4.5, 0.25, 9.0]])
    head = (
        b"ply\nformat binary_big_endian 1.0\nelement camera 1\nproperty float view_x\n"
        b"element vertex 2\nproperty double x\nproperty double y\nproperty double z\nproperty uchar red\nend_header\n"
    )
    cam = np.array([7.0], dtype=">f4").tobytes()
    rows = np.zeros(2, dtype=[("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("red", "u1")])
    rows["x"], rows["y"], rows["z"], rows["red"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], [10, 200]
    (tmp_path / "b.ply").write_bytes(head + cam + rows.tobytes())
    p = read_points(tmp_path / "b.ply")
    np.testing.assert_array_equal(p.xyz, xyz.astype(np.float32))
    np.testing.assert_array_equal(p.fields["red"], [10, 200])


@pytest.mark.parametrize("binary", [True, False])
def test_pcd_roundtrip(tmp_path, cloud, binary):
    xyz, inten = cloud
    write_pcd(tmp_path / "s.pcd", xyz, binary=binary, intensity=inten)
    p = read_points(tmp_path / "s.pcd")
    ex, ei = _expected(xyz, inten)
    np.testing.assert_allclose(p.xyz, ex, atol=1e-5)
    np.testing.assert_allclose(p.fields["intensity"], ei, atol=1e-5)


def test_pcd_mixed_types_binary(tmp_path):
    """x y z float32, ring uint16, t float64: the binary layout is packed per the SIZE line."""
    arr = np.zeros(3, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("ring", "<u2"), ("t", "<f8")])
    arr["x"], arr["y"], arr["z"], arr["ring"], arr["t"] = [1, 2, 3], [4, 5, 6], [7, 8, 9], [0, 5, 31], [0.1, 0.2, 0.3]
    head = (b"VERSION 0.7\nFIELDS x y z ring t\nSIZE 4 4 4 2 8\nTYPE F F F U F\nCOUNT 1 1 1 1 1\n"
            b"WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA binary\n")
    (tmp_path / "m.pcd").write_bytes(head + arr.tobytes())
    p = read_points(tmp_path / "m.pcd")
    np.testing.assert_array_equal(p.xyz[:, 2], [7, 8, 9])
    np.testing.assert_array_equal(p.fields["ring"], [0, 5, 31])
    np.testing.assert_allclose(p.fields["t"], [0.1, 0.2, 0.3], rtol=1e-6)


def test_npy_plain_and_structured(tmp_path, cloud):
    xyz, inten = cloud
    np.save(tmp_path / "a.npy", np.column_stack([xyz, inten]).astype(np.float64))
    p = read_points(tmp_path / "a.npy")
    ex, ei = _expected(xyz, inten)
    np.testing.assert_allclose(p.xyz, ex)
    np.testing.assert_allclose(p.fields["intensity"], ei)
    s = np.zeros(len(xyz), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("reflectivity", "u2")])
    s["x"], s["y"], s["z"] = xyz.T
    np.save(tmp_path / "s.npy", s)
    np.testing.assert_allclose(read_points(tmp_path / "s.npy").xyz, ex)


def test_nan_points_dropped(tmp_path):
    xyz = np.array([[1, 2, 3], [np.nan, 0, 1], [0, 0, 0], [4, np.inf, 1]], dtype=np.float32)
    np.save(tmp_path / "n.npy", xyz)
    p = read_points(tmp_path / "n.npy")
    np.testing.assert_array_equal(p.xyz, [[1, 2, 3]])
    assert p.dropped == 3


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("x.las", b"whatever", "unknown point cloud format"),
        ("t.bin", b"\x00" * 18, "not a whole number"),
        ("n.ply", b"plx\n", "not a PLY"),
        ("v.ply", b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int v\nend_header\n3 0 1 2\n", "no 'vertex'"),
        ("s.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nproperty float y\n"
                  b"property float z\nend_header\n" + b"\x00" * 12, "too short"),
        ("q.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float a\nproperty float b\nend_header\n1 2\n", "no field"),
        ("c.pcd", b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\n"
                  b"DATA binary_compressed\n\x00\x00", "binary_compressed"),
        ("h.pcd", b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2 3\n", "lacks 'TYPE'"),
    ],
)
def test_malformed_files_name_the_problem(tmp_path, name, content, match):
    (tmp_path / name).write_bytes(content)
    with pytest.raises(PointFileError, match=match) as err:
        read_points(tmp_path / name)
    assert name in str(err.value)


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        read_points(tmp_path / "nope.bin")


def test_numbered_scans_orders_by_number_and_names_what_is_wrong(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"no velodyne/ folder \(expected a KITTI folder\)"):
        numbered_scans(tmp_path / "velodyne", "a KITTI folder")
    (tmp_path / "velodyne").mkdir()
    with pytest.raises(FileNotFoundError, match="no .bin scans"):
        numbered_scans(tmp_path / "velodyne", "a KITTI folder")
    for name in ("10.bin", "2.bin", "000001.bin"):
        (tmp_path / "velodyne" / name).write_bytes(b"")
    files, ids = numbered_scans(tmp_path / "velodyne", "a KITTI folder")
    assert [f.name for f in files] == ["000001.bin", "2.bin", "10.bin"] and ids.tolist() == [1, 2, 10]
    (tmp_path / "velodyne" / "x.bin").write_bytes(b"")
    with pytest.raises(PointFileError, match="scan names must be numbers"):
        numbered_scans(tmp_path / "velodyne", "a KITTI folder")
