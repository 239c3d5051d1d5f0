"""Analytic scene primitives: vertical capped cylinders, yaw-oriented boxes and ellipsoids.

Each object has a semantic class (``sim.classes``); volumetric classes (pliable vegetation) are
hit stochastically by the LiDAR inside the primitive's volume. Objects are stored as one array
per primitive type so the ray caster and the collision checker work on all of them at once.
World frame: x, y horizontal, z up, metres; yaw in radians about +z.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CYLINDER, BOX, ELLIPSOID = 0, 1, 2
PRIMITIVES = ("cylinder", "box", "ellipsoid")


@dataclass(frozen=True)
class Objects:
    """All objects of a world. ``params`` layout per primitive (float64 rows):

    - cylinder: ``[cx, cy, z0, z1, r]`` (vertical axis, z0 < z1)
    - box: ``[cx, cy, cz, hx, hy, hz, yaw]`` (half extents in the box frame)
    - ellipsoid: ``[cx, cy, cz, ax, ay, az, yaw]`` (semi-axes in the ellipsoid frame)

    Attributes:
        kind: [M] int8 primitive type (CYLINDER, BOX, ELLIPSOID).
        class_id: [M] uint8 semantic class.
        params: [M, 7] float64 (unused columns zero).
        names: [M] free-form labels ("tree 3") for reports.
    """

    kind: np.ndarray
    class_id: np.ndarray
    params: np.ndarray
    names: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.kind.size)

    def of_kind(self, kind: int) -> np.ndarray:
        """Indices [k] of objects of one primitive type."""
        return np.nonzero(self.kind == kind)[0]

    def bounding_spheres(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Culling proxies: ``(centres [S, 3], radii [S], object index [S])``. Elongated objects are
        split into several spheres along their long axis so thin, tall or long objects cull tightly."""
        centres, radii, owner = [], [], []
        for k in (CYLINDER, BOX, ELLIPSOID):
            idx = self.of_kind(k)
            if idx.size == 0:
                continue
            p = self.params[idx]
            if k == CYLINDER:
                c, ext, axis = _cyl_extent(p)
            else:
                c = p[:, 0:3]
                ext = p[:, 3:6]
                yaw = p[:, 6]
                axis = np.stack([np.stack([np.cos(yaw), np.sin(yaw), 0 * yaw], 1), np.stack([-np.sin(yaw), np.cos(yaw), 0 * yaw], 1),
                                 np.tile([0.0, 0.0, 1.0], (len(yaw), 1))], 1)  # [k, 3 axes, 3]
            # split along the longest axis into pieces no longer than twice the next-largest extent
            order = np.argsort(-ext, axis=1)
            longest = np.take_along_axis(ext, order[:, :1], 1)[:, 0]
            second = np.maximum(np.take_along_axis(ext, order[:, 1:2], 1)[:, 0], 0.05)
            n = np.maximum(1, np.ceil(longest / (2 * second))).astype(np.int64)
            n = np.minimum(n, 64)
            rep = np.repeat(np.arange(idx.size), n)
            j = np.arange(rep.size) - np.repeat(np.cumsum(n) - n, n)
            frac = (j + 0.5) / n[rep] * 2 - 1  # piece centre in [-1, 1] along the long axis
            la = axis[np.arange(idx.size), order[:, 0]]  # [k, 3] long axis
            piece_c = c[rep] + (frac * longest[rep])[:, None] * la[rep]
            half_long = longest[rep] / n[rep]
            if k == CYLINDER:  # a piece of a cylinder: farthest point on the rim at the piece's end
                others = ext[rep, 0]
            else:  # a piece of a box (or of the ellipsoid's bounding box): half-diagonal of the cross-section
                others = np.sqrt(np.sum(ext[rep] ** 2, 1) - longest[rep] ** 2)
            r = np.sqrt(half_long**2 + others**2)
            if k == ELLIPSOID:  # an unsplit ellipsoid lies inside the sphere of its largest semi-axis
                r = np.where(n[rep] == 1, np.minimum(r, longest[rep]), r)
            centres.append(piece_c)
            radii.append(r)
            owner.append(idx[rep])
        if not centres:
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64)
        return np.concatenate(centres), np.concatenate(radii), np.concatenate(owner)

    def footprints_z(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertical extent ``(zmin [M], zmax [M])`` of every object."""
        p = self.params
        zmin = np.where(self.kind == CYLINDER, p[:, 2], p[:, 2] - p[:, 5])
        zmax = np.where(self.kind == CYLINDER, p[:, 3], p[:, 2] + p[:, 5])
        return zmin, zmax


def _cyl_extent(p: np.ndarray):
    c = np.stack([p[:, 0], p[:, 1], 0.5 * (p[:, 2] + p[:, 3])], 1)
    ext = np.stack([p[:, 4], p[:, 4], 0.5 * (p[:, 3] - p[:, 2])], 1)
    axis = np.broadcast_to(np.eye(3), (len(p), 3, 3))
    return c, ext, axis


@dataclass
class ObjectsBuilder:
    """Collects objects, then ``build()`` freezes them into :class:`Objects`."""

    _kind: list = field(default_factory=list)
    _cls: list = field(default_factory=list)
    _params: list = field(default_factory=list)
    _names: list = field(default_factory=list)

    def _add(self, kind: int, class_id: int, params, name: str) -> int:
        row = np.zeros(7)
        row[: len(params)] = params
        if not np.all(np.isfinite(row)):
            raise ValueError(f"object '{name}': parameters must be finite, got {params}")
        self._kind.append(kind)
        self._cls.append(int(class_id))
        self._params.append(row)
        self._names.append(name)
        return len(self._kind) - 1

    def cylinder(self, class_id: int, x: float, y: float, z0: float, z1: float, radius: float, name: str = "") -> int:
        if not (z1 > z0 and radius > 0):
            raise ValueError(f"cylinder '{name}': need z1 > z0 and radius > 0, got z0={z0}, z1={z1}, r={radius}")
        return self._add(CYLINDER, class_id, (x, y, z0, z1, radius), name)

    def box(self, class_id: int, centre, half_extents, yaw: float = 0.0, name: str = "") -> int:
        if min(half_extents) <= 0:
            raise ValueError(f"box '{name}': half extents must be > 0, got {half_extents}")
        return self._add(BOX, class_id, (*centre, *half_extents, yaw), name)

    def ellipsoid(self, class_id: int, centre, semi_axes, yaw: float = 0.0, name: str = "") -> int:
        if min(semi_axes) <= 0:
            raise ValueError(f"ellipsoid '{name}': semi-axes must be > 0, got {semi_axes}")
        return self._add(ELLIPSOID, class_id, (*centre, *semi_axes, yaw), name)

    def __len__(self) -> int:
        return len(self._kind)

    def build(self) -> Objects:
        if not self._kind:
            return Objects(np.zeros(0, np.int8), np.zeros(0, np.uint8), np.zeros((0, 7)), ())
        return Objects(np.asarray(self._kind, np.int8), np.asarray(self._cls, np.uint8), np.asarray(self._params, np.float64), tuple(self._names))


# ----------------------------------------------------------------------------- ray intersection
def intersect(kind: int, params: np.ndarray, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit ray parameters of rays with primitives (broadcasting).

    Args:
        kind: CYLINDER | BOX | ELLIPSOID.
        params: [..., 7] primitive rows (float32 or float64), e.g. [K, 1, 7].
        o: [..., 3] ray origins, world frame, e.g. [3].
        d: [..., 3] unit ray directions, e.g. [K, P, 3].
    Returns:
        ``(t_in, t_out)`` with the broadcast shape ([K, P]); ``t_in > t_out`` (or inf) where a ray
        misses. ``t_in`` may be negative when the origin is inside.
    """
    if kind == CYLINDER:
        return _cylinder(params, o, d)
    if kind == BOX:
        return _box(params, o, d)
    return _ellipsoid(params, o, d)


def _to_local(params, o, d):
    """Ray into a primitive's frame (centre, yaw), as components (no stacking: cheap broadcasting)."""
    c, s = np.cos(params[..., 6]), np.sin(params[..., 6])
    rx, ry = o[..., 0] - params[..., 0], o[..., 1] - params[..., 1]
    ol = (c * rx + s * ry, -s * rx + c * ry, o[..., 2] - params[..., 2])
    dl = (c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], d[..., 2])
    return ol, dl


def _cylinder(p, o, d):
    rx, ry = o[..., 0] - p[..., 0], o[..., 1] - p[..., 1]
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    a = dx * dx + dy * dy
    b = rx * dx + ry * dy
    cc = rx * rx + ry * ry - p[..., 4] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = b * b - a * cc
        sq = np.sqrt(np.maximum(disc, 0))
        vertical = a < 1e-12
        ts0 = np.where(vertical, np.where(cc <= 0, -np.inf, np.inf), (-b - sq) / a)
        ts1 = np.where(vertical, np.where(cc <= 0, np.inf, -np.inf), (-b + sq) / a)
        miss = (disc < 0) & ~vertical
        ts0 = np.where(miss, np.inf, ts0)
        ts1 = np.where(miss, -np.inf, ts1)
        inv = 1.0 / dz
        tz_a = (p[..., 2] - o[..., 2]) * inv
        tz_b = (p[..., 3] - o[..., 2]) * inv
        flat = np.abs(dz) < 1e-12
        inside_z = (o[..., 2] >= p[..., 2]) & (o[..., 2] <= p[..., 3])
        tz0 = np.where(flat, np.where(inside_z, -np.inf, np.inf), np.minimum(tz_a, tz_b))
        tz1 = np.where(flat, np.where(inside_z, np.inf, -np.inf), np.maximum(tz_a, tz_b))
    return np.maximum(ts0, tz0), np.minimum(ts1, tz1)


def _box(p, o, d):
    ol, dl = _to_local(p, o, d)
    lo = hi = None
    with np.errstate(divide="ignore", invalid="ignore"):
        for i in range(3):  # the three slabs
            h = p[..., 3 + i]
            inv = 1.0 / dl[i]
            t1 = (-h - ol[i]) * inv
            t2 = (h - ol[i]) * inv
            # a ray parallel to the slab: nan/inf from 0 * inf; inside -> unbounded, outside -> empty
            par = np.abs(dl[i]) < 1e-12
            if np.any(par):
                ins = np.abs(ol[i]) <= h
                t1 = np.where(par, np.where(ins, -np.inf, np.inf), t1)
                t2 = np.where(par, np.where(ins, np.inf, -np.inf), t2)
            a, b = np.minimum(t1, t2), np.maximum(t1, t2)
            lo = a if lo is None else np.maximum(lo, a)
            hi = b if hi is None else np.minimum(hi, b)
    return lo, hi


def _ellipsoid(p, o, d):
    ol, dl = _to_local(p, o, d)
    ia, ib, ic = 1.0 / p[..., 3], 1.0 / p[..., 4], 1.0 / p[..., 5]
    ox, oy, oz = ol[0] * ia, ol[1] * ib, ol[2] * ic
    dx, dy, dz = dl[0] * ia, dl[1] * ib, dl[2] * ic
    a = dx * dx + dy * dy + dz * dz
    b = ox * dx + oy * dy + oz * dz
    c = ox * ox + oy * oy + oz * oz - 1.0
    disc = b * b - a * c
    sq = np.sqrt(np.maximum(disc, 0))
    hit = disc >= 0
    t0 = np.where(hit, (-b - sq) / a, np.inf)
    t1 = np.where(hit, (-b + sq) / a, -np.inf)
    return t0, t1


# ----------------------------------------------------------------------------- 2D cross-sections
def inside_xy(objects: Objects, xy: np.ndarray, z_lo: np.ndarray | float, z_hi: np.ndarray | float, idx: np.ndarray | None = None) -> np.ndarray:
    """Which points ``xy`` [N, 2] lie inside the horizontal cross-section of each object, taken
    over the height band [z_lo, z_hi] (per point or scalar, metres): [N, M] bool.

    An ellipsoid's cross-section is its widest one within the band; a cylinder or box counts when its
    vertical extent overlaps the band.
    """
    if idx is None:
        idx = np.arange(len(objects))
    p = objects.params[idx]
    k = objects.kind[idx]
    x = xy[:, 0:1]
    y = xy[:, 1:2]
    zl = np.broadcast_to(np.asarray(z_lo, np.float64).reshape(-1, 1), (xy.shape[0], 1))
    zh = np.broadcast_to(np.asarray(z_hi, np.float64).reshape(-1, 1), (xy.shape[0], 1))
    out = np.zeros((xy.shape[0], idx.size), bool)
    cyl = k == CYLINDER
    if np.any(cyl):
        q = p[cyl]
        r2 = (x - q[:, 0]) ** 2 + (y - q[:, 1]) ** 2
        overlap = (zh >= q[:, 2]) & (zl <= q[:, 3])
        out[:, cyl] = (r2 <= q[:, 4] ** 2) & overlap
    for kk in (BOX, ELLIPSOID):
        m = k == kk
        if not np.any(m):
            continue
        q = p[m]
        c, s = np.cos(q[:, 6]), np.sin(q[:, 6])
        rx, ry = x - q[:, 0], y - q[:, 1]
        lx, ly = c * rx + s * ry, -s * rx + c * ry
        if kk == BOX:
            overlap = (zh >= q[:, 2] - q[:, 5]) & (zl <= q[:, 2] + q[:, 5])
            out[:, m] = (np.abs(lx) <= q[:, 3]) & (np.abs(ly) <= q[:, 4]) & overlap
        else:
            # widest section in the band: at the z closest to the centre
            zc = np.clip(q[:, 2], zl, zh)
            f = 1.0 - ((zc - q[:, 2]) / q[:, 5]) ** 2
            out[:, m] = (f > 0) & ((lx / q[:, 3]) ** 2 + (ly / q[:, 4]) ** 2 <= f)
    return out
