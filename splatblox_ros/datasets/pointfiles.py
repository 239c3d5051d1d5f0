"""Point cloud files: KITTI ``.bin``, ``.ply`` (ASCII / binary), ``.pcd`` (ASCII / binary), ``.npy``.

Every reader returns a :class:`PointFile`: ``xyz`` [N, 3] float32 in the file's (sensor) frame,
metres, plus every other per-point scalar field as float32 arrays (``intensity``, ``t``, ...).
:func:`read_points` picks the reader by suffix and drops no-returns: points at exactly
(0, 0, 0) (what KITTI-style and Ouster exports write for a beam without an echo) and points with
a non-finite coordinate.

Errors are :class:`PointFileError` (a ``ValueError``) naming the file and what is wrong with it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SUFFIXES = (".bin", ".ply", ".pcd", ".npy")


class PointFileError(ValueError):
    """A point file that is missing, of an unknown format, or malformed."""


@dataclass
class PointFile:
    """Points of one scan.

    Attributes:
        xyz: [N, 3] float32, sensor frame [m].
        fields: name -> [N] float32 for every other scalar field of the file (e.g. ``intensity``).
        dropped: points removed as no-returns (exactly (0, 0, 0)) or non-finite.
    """

    xyz: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    dropped: int = 0

    def __len__(self) -> int:
        return len(self.xyz)

    def select(self, mask: np.ndarray) -> PointFile:
        """The points where ``mask`` ([N] bool) holds."""
        return PointFile(self.xyz[mask], {k: v[mask] for k, v in self.fields.items()}, self.dropped + int((~mask).sum()))


def _from_columns(path: Path, cols: dict[str, np.ndarray]) -> PointFile:
    missing = [c for c in "xyz" if c not in cols]
    if missing:
        raise PointFileError(f"{path}: no field(s) {missing} (fields: {sorted(cols)})")
    xyz = np.stack([np.asarray(cols[c], dtype=np.float32) for c in "xyz"], axis=1)
    extra = {k: np.asarray(v, dtype=np.float32) for k, v in cols.items() if k not in ("x", "y", "z")}
    return PointFile(xyz, extra)


def drop_no_returns(points: PointFile) -> PointFile:
    """Drop points at exactly (0, 0, 0) and points with a NaN or infinite coordinate."""
    xyz = points.xyz
    keep = np.isfinite(xyz).all(axis=1) & np.any(xyz != 0.0, axis=1)
    return points if keep.all() else points.select(keep)


# ---------------------------------------------------------------------------------------- bin / npy
def read_bin(path: str | Path) -> PointFile:
    """KITTI Velodyne ``.bin``: float32 (x, y, z, intensity) per point, little-endian."""
    path = Path(path)
    size = path.stat().st_size
    if size % 16:
        raise PointFileError(f"{path}: {size} bytes is not a whole number of 16-byte (x, y, z, intensity) points")
    raw = np.fromfile(path, dtype="<f4")
    pts = raw.reshape(-1, 4)
    return PointFile(np.ascontiguousarray(pts[:, :3]), {"intensity": pts[:, 3].copy()})


def read_npy(path: str | Path) -> PointFile:
    """``.npy``: a [N, 3+] numeric array (x, y, z[, intensity, ...]) or a structured array with x, y, z."""
    path = Path(path)
    try:
        arr = np.load(path, allow_pickle=False)
    except ValueError as exc:
        raise PointFileError(f"{path}: not a plain numpy array file ({exc})") from exc
    if arr.dtype.names:
        return _from_columns(path, {n: arr[n].reshape(-1) for n in arr.dtype.names if arr[n].ndim == 1})
    if arr.ndim != 2 or arr.shape[1] < 3 or arr.dtype.kind not in "fiu":
        raise PointFileError(f"{path}: expected a numeric N x 3+ array, got shape {arr.shape} dtype {arr.dtype}")
    out = PointFile(np.ascontiguousarray(arr[:, :3], dtype=np.float32))
    if arr.shape[1] >= 4:
        out.fields["intensity"] = arr[:, 3].astype(np.float32)
    for k in range(4, arr.shape[1]):
        out.fields[f"field{k}"] = arr[:, k].astype(np.float32)
    return out


# ---------------------------------------------------------------------------------------- ply
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _read_header(path: Path, data: bytes, end_marker: bytes, limit: int = 65536) -> tuple[list[str], int]:
    """Header lines (decoded) and the byte offset of the body."""
    head = data[:limit]
    pos = head.find(end_marker)
    if pos < 0:
        raise PointFileError(f"{path}: no '{end_marker.decode().strip()}' line within the first {limit} bytes")
    nl = head.find(b"\n", pos)
    body = nl + 1 if nl >= 0 else len(head)
    try:
        text = head[:body].decode("ascii")
    except UnicodeDecodeError as exc:
        raise PointFileError(f"{path}: header is not ASCII text ({exc})") from exc
    return [ln.strip() for ln in text.splitlines() if ln.strip()], body


def read_ply(path: str | Path) -> PointFile:
    """``.ply``: the ``vertex`` element's scalar properties (ASCII, binary little or big endian).

    Elements before ``vertex`` may exist if they have no list properties (their size is fixed);
    list properties inside ``vertex`` are not supported.
    """
    path = Path(path)
    data = path.read_bytes()
    if not data.startswith(b"ply"):
        raise PointFileError(f"{path}: not a PLY file (no 'ply' magic)")
    lines, body = _read_header(path, data, b"end_header")
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []  # name, count, [(prop, dtype or 'list')]
    for ln in lines[1:]:
        tok = ln.split()
        if tok[0] == "format":
            fmt = tok[1] if len(tok) > 1 else None
        elif tok[0] == "element" and len(tok) == 3:
            elements.append((tok[1], int(tok[2]), []))
        elif tok[0] == "property" and elements:
            if tok[1] == "list":
                elements[-1][2].append((tok[-1], "list"))
            elif tok[1] in _PLY_TYPES and len(tok) == 3:
                elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]]))
            else:
                raise PointFileError(f"{path}: cannot parse PLY header line '{ln}'")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise PointFileError(f"{path}: PLY format '{fmt}' not supported (ascii, binary_little_endian, binary_big_endian)")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise PointFileError(f"{path}: PLY file has no 'vertex' element (elements: {names})")
    vi = names.index("vertex")
    _, count, props = elements[vi]
    if any(t == "list" for _, t in props):
        raise PointFileError(f"{path}: list properties in the PLY 'vertex' element are not supported")
    for name, _, pp in elements[:vi]:
        if any(t == "list" for _, t in pp):
            raise PointFileError(f"{path}: PLY element '{name}' with list properties precedes 'vertex'; not supported")
    if fmt == "ascii":
        text = data[body:].decode("ascii", errors="replace").split("\n")
        skip = sum(e[1] for e in elements[:vi])
        rows = text[skip : skip + count]
        if len(rows) < count:
            raise PointFileError(f"{path}: PLY declares {count} vertices, the file holds {len(rows)}")
        try:
            table = np.array(" ".join(rows).split(), dtype=np.float64)
        except ValueError as exc:
            raise PointFileError(f"{path}: non-numeric PLY vertex data ({exc})") from exc
        if table.size != count * len(props):
            raise PointFileError(f"{path}: PLY vertex rows must hold {len(props)} numbers each")
        table = table.reshape(count, len(props))
        return _from_columns(path, {p: table[:, i] for i, (p, _) in enumerate(props)})
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = body + sum(e[1] * np.dtype([(p, order + t) for p, t in e[2]]).itemsize for e in elements[:vi])
    dt = np.dtype([(p, order + t) for p, t in props])
    if len(data) < offset + count * dt.itemsize:
        raise PointFileError(
            f"{path}: PLY declares {count} vertices of {dt.itemsize} bytes; the file is too short ({len(data)} bytes)"
        )
    arr = np.frombuffer(data, dtype=dt, count=count, offset=offset)
    return _from_columns(path, {p: arr[p] for p, _ in props})


# ---------------------------------------------------------------------------------------- pcd
_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8",
              ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


def read_pcd(path: str | Path) -> PointFile:
    """``.pcd`` (PCL) with ``DATA ascii`` or ``DATA binary``; fields with COUNT > 1 are skipped
    (``binary_compressed`` is refused with a clear error: re-save it uncompressed)."""
    path = Path(path)
    data = path.read_bytes()
    lines, body = _read_header(path, data, b"DATA")
    hdr: dict[str, list[str]] = {}
    for ln in lines:
        if ln.startswith("#"):
            continue
        tok = ln.split()
        hdr[tok[0].upper()] = tok[1:]
    for key in ("FIELDS", "SIZE", "TYPE", "DATA"):
        if key not in hdr:
            raise PointFileError(f"{path}: PCD header lacks '{key}'")
    names = hdr["FIELDS"]
    sizes = [int(s) for s in hdr["SIZE"]]
    types = [t.upper() for t in hdr["TYPE"]]
    counts = [int(c) for c in hdr.get("COUNT", ["1"] * len(names))]
    if not (len(names) == len(sizes) == len(types) == len(counts)):
        raise PointFileError(f"{path}: PCD FIELDS, SIZE, TYPE and COUNT have different lengths")
    if "POINTS" in hdr:
        n = int(hdr["POINTS"][0])
    else:
        n = int(hdr.get("WIDTH", ["0"])[0]) * int(hdr.get("HEIGHT", ["1"])[0])
    mode = hdr["DATA"][0].lower()
    spec = []
    for name, size, typ, cnt in zip(names, sizes, types, counts, strict=True):
        if (typ, size) not in _PCD_TYPES:
            raise PointFileError(f"{path}: PCD field '{name}' has unsupported TYPE {typ} SIZE {size}")
        spec.append((name, _PCD_TYPES[(typ, size)], cnt))
    if mode == "ascii":
        text = data[body:].decode("ascii", errors="replace")
        width = sum(c for _, _, c in spec)
        try:
            table = np.array(text.split(), dtype=np.float64)
        except ValueError as exc:
            raise PointFileError(f"{path}: non-numeric PCD data ({exc})") from exc
        if table.size < n * width:
            raise PointFileError(f"{path}: PCD declares {n} points of {width} values, the file holds {table.size} values")
        table = table[: n * width].reshape(n, width)
        cols, k = {}, 0
        for name, _, cnt in spec:
            if cnt == 1 and name != "_":
                cols[name] = table[:, k]
            k += cnt
        return _from_columns(path, cols)
    if mode == "binary":
        fmt = [(name if name != "_" else f"_pad{i}", "<" + t, (cnt,)) if cnt > 1 else (name if name != "_" else f"_pad{i}", "<" + t)
               for i, (name, t, cnt) in enumerate(spec)]
        dt = np.dtype(fmt)
        if len(data) < body + n * dt.itemsize:
            raise PointFileError(f"{path}: PCD declares {n} points of {dt.itemsize} bytes; the file is too short")
        arr = np.frombuffer(data, dtype=dt, count=n, offset=body)
        return _from_columns(path, {nm: arr[nm] for nm, _, cnt in spec if cnt == 1 and nm != "_"})
    if mode == "binary_compressed":
        raise PointFileError(f"{path}: PCD 'DATA binary_compressed' is not supported; re-save it as binary or ascii "
                             "(e.g. pcl_convert_pcd_ascii_binary IN OUT 1)")
    raise PointFileError(f"{path}: unknown PCD DATA mode '{mode}'")


_READERS = {".bin": read_bin, ".ply": read_ply, ".pcd": read_pcd, ".npy": read_npy}


def read_points(path: str | Path, drop_zero: bool = True) -> PointFile:
    """Read a scan by suffix (``SUFFIXES``); no-returns at (0, 0, 0) and non-finite points dropped.

    Raises:
        FileNotFoundError: no such file.
        PointFileError: unknown suffix or malformed content.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"point cloud file not found: {path}")
    suffix = path.suffix.lower()
    if suffix not in _READERS:
        raise PointFileError(f"{path}: unknown point cloud format '{suffix}' (supported: {', '.join(SUFFIXES)})")
    try:
        points = _READERS[suffix](path)
    except (OSError, ValueError, TypeError) as exc:
        if isinstance(exc, PointFileError):
            raise
        raise PointFileError(f"{path}: cannot read as {suffix}: {exc}") from exc
    return drop_no_returns(points) if drop_zero else points


def write_ply(path: str | Path, xyz: np.ndarray, binary: bool = True, **fields: np.ndarray) -> Path:
    """Write points [N, 3] (+ extra [N] float32 fields) as a PLY file (binary little endian or ASCII)."""
    path = Path(path)
    names = ["x", "y", "z", *fields]
    cols = [xyz[:, 0], xyz[:, 1], xyz[:, 2], *fields.values()]
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0", f"element vertex {len(xyz)}"]
    header += [f"property float {n}" for n in names] + ["end_header", ""]
    return _write_table(path, header, cols, binary)


def write_pcd(path: str | Path, xyz: np.ndarray, binary: bool = True, **fields: np.ndarray) -> Path:
    """Write points [N, 3] (+ extra [N] float32 fields) as a PCD v0.7 file (binary or ASCII)."""
    path = Path(path)
    names = ["x", "y", "z", *fields]
    k = len(names)
    header = [
        "# .PCD v0.7 - Point Cloud Data file format", "VERSION 0.7", f"FIELDS {' '.join(names)}",
        f"SIZE {' '.join(['4'] * k)}", f"TYPE {' '.join(['F'] * k)}", f"COUNT {' '.join(['1'] * k)}",
        f"WIDTH {len(xyz)}", "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {len(xyz)}",
        f"DATA {'binary' if binary else 'ascii'}", "",
    ]
    return _write_table(path, header, [xyz[:, 0], xyz[:, 1], xyz[:, 2], *fields.values()], binary)


def _write_table(path: Path, header: list[str], cols: list, binary: bool) -> Path:
    """The ASCII header lines, then the float32 columns as little-endian binary or ``%.6f`` text."""
    table = np.stack([np.asarray(c, dtype=np.float32) for c in cols], axis=1)
    with path.open("wb") as f:
        f.write("\n".join(header).encode("ascii"))
        if binary:
            f.write(table.astype("<f4").tobytes())
        else:
            np.savetxt(f, table, fmt="%.6f")
    return path


def natural_key(p: Path) -> tuple:
    """Sort key that orders ``2.bin`` before ``10.bin``."""
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name))


def numbered_scans(folder: Path, expected: str) -> tuple[list[Path], np.ndarray]:
    """The ``NNNNNN.bin`` scans of a dataset's scan folder in scan order, and their numbers.

    ``expected`` names the layout for the error (e.g. "a SemanticKITTI sequence folder"): a missing
    folder is FileNotFoundError naming the sequence, an empty one names the folder, a file stem
    that is not a number is PointFileError."""
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder.parent}: no {folder.name}/ folder (expected {expected})")
    files = sorted(folder.glob("*.bin"), key=natural_key)
    if not files:
        raise FileNotFoundError(f"{folder}: no .bin scans")
    try:
        ids = np.array([int(f.stem) for f in files])
    except ValueError as exc:
        raise PointFileError(f"{folder}: scan names must be numbers (000000.bin), {exc}") from exc
    return files, ids
