"""Vectorised ray casting against the analytic scene (objects + heightfield ground).

Rays come in *bundles*: a sensor's fixed ray grid (LiDAR beams x columns, camera pixels) cut into
tiles of neighbouring rays. Each tile has a bounding cone (axis, half-angle), so culling tests
tiles against the objects' bounding spheres ([tiles, spheres] work), and only surviving
(tile, object) pairs are intersected ray by ray. The nearest hit per ray is a ``minimum.at``
over integer keys that pack (distance, object). No Python loop runs over rays or pixels; the loop
over the three primitive types is the only one.

The camera has its own path (:meth:`RayCaster.cast_surfaces`): every surface is opaque, so each
tile first intersects only its candidate with the nearest bounding sphere, then the ground for the
rays still open, and a further candidate only where its bounding sphere is nearer than the farthest
surface the tile already sees. Directions are component planes ([3, N] float32) and the primitive
tests are written for them, without per-ray temporaries beyond the few they need.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from splatblox_ros.sim.objects import BOX, CYLINDER, ELLIPSOID, Objects, intersect

_T_QUANT = 1e-4  # [m] distance quantum of the packed keys
_OBJ_BITS = 22
_NO_HIT = np.int64(np.iinfo(np.int64).max)


@dataclass(frozen=True)
class RayBundle:
    """A sensor's rays in its own frame, grouped in tiles.

    Attributes:
        dirs: [T, P, 3] float32 unit directions, sensor frame (T tiles of P rays).
        axis: [T, 3] float64 unit tile axes.
        half_angle: [T] float64 [rad] largest angle between a tile's rays and its axis.
        shape: (rows, cols) of the sensor's ray grid.
        tile: (th, tw) tile size in rows and columns.
        soa: [3, T, P] float32 the same directions as component planes (x, y, z), for the camera
            path, whose per-ray arithmetic runs on contiguous component arrays.
    """

    dirs: np.ndarray
    axis: np.ndarray
    half_angle: np.ndarray
    shape: tuple[int, int]
    tile: tuple[int, int]
    soa: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "soa", np.ascontiguousarray(np.moveaxis(self.dirs, -1, 0), np.float32))

    @classmethod
    def from_grid(cls, dirs_grid: np.ndarray, tile: tuple[int, int]) -> RayBundle:
        """From ray directions [rows, cols, 3] (any length; normalised here). ``rows`` and ``cols``
        must be multiples of the tile size."""
        rows, cols, _ = dirs_grid.shape
        th, tw = tile
        if rows % th or cols % tw:
            raise ValueError(f"tile {tile} must divide the ray grid {rows}x{cols}")
        d = dirs_grid / np.linalg.norm(dirs_grid, axis=-1, keepdims=True)
        t = d.reshape(rows // th, th, cols // tw, tw, 3).transpose(0, 2, 1, 3, 4).reshape(-1, th * tw, 3)
        axis = t.mean(1)
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        cosang = np.clip(np.einsum("tpk,tk->tp", t, axis), -1, 1)
        half = np.arccos(cosang.min(1)) + 1e-4
        return cls(t.astype(np.float32), axis, half, (rows, cols), tile)

    @property
    def n_rays(self) -> int:
        return self.dirs.shape[0] * self.dirs.shape[1]

    def to_grid(self, values: np.ndarray) -> np.ndarray:
        """Per-ray values in bundle order [T*P, ...] -> sensor grid [rows, cols, ...]."""
        rows, cols = self.shape
        th, tw = self.tile
        v = values.reshape(rows // th, cols // tw, th, tw, *values.shape[1:])
        return v.swapaxes(1, 2).reshape(rows, cols, *values.shape[1:])

    def from_grid_values(self, values: np.ndarray) -> np.ndarray:
        """Sensor grid [rows, cols, ...] -> bundle order [T*P, ...]."""
        rows, cols = self.shape
        th, tw = self.tile
        v = values.reshape(rows // th, th, cols // tw, tw, *values.shape[2:])
        return v.swapaxes(1, 2).reshape(rows * cols, *values.shape[2:])


@dataclass
class Surfaces:
    """Nearest opaque surface of each ray (bundle order): what a camera sees.

    Attributes:
        t: [N] float32 [m] distance along the ray (inf: nothing within range).
        obj: [N] int32 object index, -1 ground, -2 nothing.
        class_id: [N] uint8 semantic class (0 = sky / nothing).
        dirs: [3, N] float32 world-frame unit ray directions (component planes).
        origin: [3] float32 world-frame ray origin.
        ground_grad: [2, N] float32 ground slope (dz/dx, dz/dy) at the hit; only valid where
            ``obj == -1``.
    """

    t: np.ndarray
    obj: np.ndarray
    class_id: np.ndarray
    dirs: np.ndarray
    origin: np.ndarray
    ground_grad: np.ndarray


@dataclass
class Hits:
    """Nearest hit of each ray (bundle order).

    Attributes:
        t: [N] float32 [m] distance along the ray (inf = no hit).
        obj: [N] int32 object index, -1 ground, -2 no hit.
        class_id: [N] uint8 semantic class (0 = sky/none).
        points: [N, 3] float32 world-frame hit points (NaN for no hit).
        dirs: [N, 3] float32 world-frame ray directions.
    """

    t: np.ndarray
    obj: np.ndarray
    class_id: np.ndarray
    points: np.ndarray
    dirs: np.ndarray


class RayCaster:
    """Casts ray bundles into a scene: objects with per-class LiDAR hit rates and a ground."""

    def __init__(self, objects: Objects, ground, ground_map, hit_rate: np.ndarray) -> None:
        """``ground``: a heightfield with ``intersect``; ``ground_map``: ground class lookup;
        ``hit_rate``: [256] per-class LiDAR return rate [1/m] (inf = solid)."""
        self.objects = objects
        self.ground = ground
        self.ground_map = ground_map
        self.sph_c, self.sph_r, self.sph_obj = objects.bounding_spheres()
        self.obj_rate = hit_rate[objects.class_id].astype(np.float64) if len(objects) else np.zeros(0)
        self._params32 = objects.params.astype(np.float32)
        self._vol = np.isfinite(self.obj_rate)  # [M] volumetric objects
        self._cls_by_obj = np.concatenate([[0, 0], objects.class_id]).astype(np.uint8)  # class of obj + 2
        # ground class raster padded by one cell of the default class: clipped indices land there
        g = np.asarray(ground_map.class_id, np.uint8)
        self._gmap = np.pad(g, 1, constant_values=np.uint8(ground_map.default_id))

    def candidate_pairs(self, bundle: RayBundle, R: np.ndarray, origin: np.ndarray, max_range: float,
                        with_bounds: bool = False):
        """(tile index [K], object index [K]): tiles whose cone meets an object's bounding sphere,
        sorted by (tile, object). With ``with_bounds``, also ``near`` [K] float64 [m]: a lower
        bound on the distance along any ray of the tile to the object (the nearest of the object's
        bounding spheres that selected the tile; negative when the origin is inside one)."""
        empty = (np.zeros(0, np.int64), np.zeros(0, np.int64)) + ((np.zeros(0),) if with_bounds else ())
        if self.sph_r.size == 0:
            return empty
        c = self.sph_c - origin  # [S, 3]
        dist = np.linalg.norm(c, axis=1)
        near = dist - self.sph_r < max_range
        # sensor-wide cone pre-cull
        sensor_axis = R @ _unit(bundle.axis.mean(0))
        sensor_half = float(np.max(np.arccos(np.clip(bundle.axis @ _unit(bundle.axis.mean(0)), -1, 1)) + bundle.half_angle))
        inside = dist <= self.sph_r
        with np.errstate(invalid="ignore", divide="ignore"):
            ang_r = np.arcsin(np.clip(self.sph_r / np.maximum(dist, 1e-9), 0, 1))
            cos_s = (c @ sensor_axis) / np.maximum(dist, 1e-9)
        keep = near & (inside | (np.arccos(np.clip(cos_s, -1, 1)) <= sensor_half + ang_r))
        si = np.nonzero(keep)[0]
        if si.size == 0:
            return empty
        axes_w = bundle.axis @ R.T  # [T, 3]
        cu = c[si] / np.maximum(dist[si], 1e-9)[:, None]
        ang = np.arccos(np.clip(axes_w @ cu.T, -1, 1))  # [T, s]
        ok = (ang <= bundle.half_angle[:, None] + ang_r[si][None, :]) | inside[si][None, :]
        ti, sj = np.nonzero(ok)
        obj = self.sph_obj[si[sj]]
        # several spheres of one object may select the same tile: dedupe (tile, object)
        m1 = len(self.objects) + 1
        if not with_bounds:
            key = np.unique(ti.astype(np.int64) * m1 + obj)
            return key // m1, key % m1
        key, inv = np.unique(ti.astype(np.int64) * m1 + obj, return_inverse=True)
        bound = np.full(key.size, np.inf)
        np.minimum.at(bound, inv, (dist - self.sph_r)[si[sj]])
        return key // m1, key % m1, bound

    def cast(self, bundle: RayBundle, T_world_sensor: np.ndarray, max_range: float, min_range: float = 0.0,
             rng: np.random.Generator | None = None, volume_rate_scale: float = 1.0, ground_iterations: int = 3) -> Hits:
        """Nearest hits of all rays of ``bundle`` from the sensor pose ``T_world_sensor`` (4x4).

        With ``rng`` given, volumetric objects are hit stochastically (LiDAR): a ray that enters one
        returns at ``t_in + s``, ``s ~ Exp(rate * volume_rate_scale)``, or passes if ``s`` exceeds
        the chord. Without ``rng`` every object is an opaque surface (camera), except that a ray
        starting inside a volume sees it at its exit or 0.3 m, whichever is nearer.
        """
        R = np.asarray(T_world_sensor[:3, :3], np.float64)
        origin = np.asarray(T_world_sensor[:3, 3], np.float64)
        T, P, _ = bundle.dirs.shape
        dirs_t = bundle.dirs @ R.T.astype(np.float32)  # [T, P, 3] world
        dirs = dirs_t.reshape(-1, 3)  # [N, 3]
        N = dirs.shape[0]
        best = np.full(N, _NO_HIT, np.int64)
        salt = int(rng.integers(0, 2**32)) if rng is not None else 0
        ti, oi = self.candidate_pairs(bundle, R, origin, max_range)
        o32 = origin.astype(np.float32)
        for kind in (CYLINDER, BOX, ELLIPSOID):
            m = self.objects.kind[oi] == kind
            if not np.any(m):
                continue
            tk, ok = ti[m], oi[m]
            ray = tk[:, None] * P + np.arange(P)[None, :]  # [K, P]
            d = dirs_t[tk]  # [K, P, 3]
            t_in, t_out = intersect(kind, self._params32[ok][:, None, :], o32, d)
            rate = self.obj_rate[ok][:, None]  # [K, 1]
            vol = np.isfinite(rate)
            t_in = np.maximum(t_in, np.float32(min_range))
            if rng is not None:
                # the free path inside a volume: Exp(rate), drawn from a hash of (ray, object, scan
                # salt), so it does not depend on which pairs the culling kept or their order
                u = _uniform_hash(ray, np.broadcast_to(ok[:, None], ray.shape), salt)
                s = -np.log(u) / np.where(vol, rate * volume_rate_scale, 1.0).astype(np.float32)
                t_hit = np.where(vol, t_in + s, t_in)
                valid = (t_out > t_in) & (~vol | (t_hit < t_out))
            else:
                inside_vol = vol & (t_in <= min_range) & (t_out > min_range)
                t_hit = np.where(inside_vol, np.minimum(t_out, np.float32(0.3) + min_range), t_in)
                valid = t_out > t_in
            valid &= (t_hit >= min_range) & (t_hit <= max_range)
            if not np.any(valid):
                continue
            objk = np.broadcast_to(ok[:, None], valid.shape)[valid]
            tq = np.minimum(t_hit[valid] / _T_QUANT, 2.0**40).astype(np.int64)
            np.minimum.at(best, ray[valid], (tq << _OBJ_BITS) | objk.astype(np.int64))
        has = best != _NO_HIT
        t = np.full(N, np.inf, np.float32)
        obj = np.full(N, -2, np.int32)
        t[has] = (best[has] >> _OBJ_BITS).astype(np.float32) * np.float32(_T_QUANT)
        obj[has] = (best[has] & ((1 << _OBJ_BITS) - 1)).astype(np.int32)
        # ground
        tg = self.ground.intersect(o32, dirs, max_range, iterations=ground_iterations)
        tg = np.where(tg >= min_range, tg, np.inf)
        ground_wins = tg < t
        t = np.where(ground_wins, tg, t).astype(np.float32)
        obj[ground_wins] = -1
        hit = np.isfinite(t)
        points = o32 + np.where(hit, t, np.nan)[:, None] * dirs  # NaN rows for rays without a hit
        cls = np.zeros(N, np.uint8)
        on_obj = obj >= 0
        cls[on_obj] = self.objects.class_id[obj[on_obj]]
        g = obj == -1
        cls[g] = self.ground_map.lookup(points[g, 0], points[g, 1])
        return Hits(t, obj, cls, points, dirs)

    # ------------------------------------------------------------------ camera path
    def cast_surfaces(self, bundle: RayBundle, T_world_sensor: np.ndarray, max_range: float, min_range: float = 0.05,
                      ground_iterations: int = 2) -> Surfaces:
        """Nearest opaque surfaces (camera) of all rays of ``bundle`` from ``T_world_sensor`` (4x4).

        Every object is an opaque surface, except that a ray starting inside a volume sees it at its
        exit or 0.3 m ahead, whichever is nearer (as :meth:`cast` without ``rng``). Work is bounded
        per tile: each tile first intersects only the candidate whose bounding sphere is nearest,
        then the ground for the rays that candidate leaves open; a further candidate is intersected
        only if its bounding-sphere distance is below the tile's farthest surface so far (others
        cannot be seen). The nearest hit of each ray is the smallest ``(distance, object index)``,
        so the result does not depend on which candidates were pruned, or in what order.
        """
        R = np.asarray(T_world_sensor[:3, :3], np.float64)
        origin = np.asarray(T_world_sensor[:3, 3], np.float64)
        T, P, _ = bundle.dirs.shape
        N = T * P
        # world directions and their rate of climb over the mean ground plane, in one product
        sx, sy = (float(v) for v in self.ground.slope)
        M = np.vstack([R, np.array([-sx, -sy, 1.0]) @ R]).astype(np.float32)
        dirs4 = M @ bundle.soa.reshape(3, N)  # [4, N]
        dirs, den = dirs4[:3], dirs4[3]
        D = dirs.reshape(3, T, P)
        o = origin.astype(np.float32)
        best_t = np.full((T, P), np.inf, np.float32)
        best_o = np.full((T, P), -2, np.int32)
        ti, oi, near = self.candidate_pairs(bundle, R, origin, max_range, with_bounds=True)
        later = np.zeros(0, np.int64)
        if ti.size:
            order = np.lexsort((oi, near, ti))  # per tile: nearest bounding sphere first
            ti, oi, near = ti[order], oi[order], near[order]
            first = np.ones(ti.size, bool)
            first[1:] = ti[1:] != ti[:-1]
            a = np.nonzero(first)[0]  # one pair per tile: tiles are unique, no reduction needed
            tA = self._pair_hits(ti[a], oi[a], o, D, min_range, max_range)
            best_t[ti[a]] = tA
            best_o[ti[a]] = np.where(tA < np.inf, oi[a, None].astype(np.int32), np.int32(-2))
            later = np.nonzero(~first)[0]
        tg, grad = self._ground_hits(o, dirs, den, best_t.reshape(N), max_range, min_range, ground_iterations)
        if later.size:
            # the farthest thing each tile sees so far bounds what a further candidate could show
            far = np.minimum(best_t, tg.reshape(T, P)).max(axis=1)  # [T]
            later = later[near[later] - 1e-3 < far[ti[later]]]
        if later.size:
            tk, ok = ti[later], oi[later]
            tB = self._pair_hits(tk, ok, o, D, min_range, max_range)  # [Kb, P]
            rows = np.unique(tk)  # tiles touched (tk is sorted)
            slot = np.searchsorted(rows, tk)
            # (distance bits, object) keys: float32 bits of positive numbers order as integers
            key = (best_t[rows].view(np.int32).astype(np.int64) << 32) | best_o[rows].view(np.uint32).astype(np.int64)
            hit = np.nonzero(tB < np.inf)
            kb = (tB[hit].view(np.int32).astype(np.int64) << 32) | ok[hit[0]]
            np.minimum.at(key.reshape(-1), slot[hit[0]] * P + hit[1], kb)
            t_new = (key >> 32).astype(np.int32).view(np.float32)
            best_t[rows] = t_new
            best_o[rows] = np.where(t_new < np.inf, (key & 0xFFFFFFFF).astype(np.int32), np.int32(-2))
        t = best_t.reshape(N)
        obj = best_o.reshape(N)
        on_ground = tg < t
        np.copyto(t, tg, where=on_ground)
        np.copyto(obj, np.int32(-1), where=on_ground)
        cls = np.take(self._cls_by_obj, obj + 2)  # [N] uint8: 0 for nothing, object classes
        ground = np.flatnonzero(on_ground)
        if ground.size:
            tg_ = np.take(tg, ground)
            gx = np.take(dirs[0], ground)
            gx *= tg_
            gx += o[0]
            gy = np.take(dirs[1], ground)
            gy *= tg_
            gy += o[1]
            cls[ground] = self._ground_class(gx, gy)
        return Surfaces(t, obj, cls, dirs, o, grad)

    def _pair_hits(self, tk: np.ndarray, ok: np.ndarray, o: np.ndarray, D: np.ndarray, min_range: float, max_range: float) -> np.ndarray:
        """Opaque hit distances [K, P] float32 (inf: none) of the rays of tiles ``tk`` [K] with
        objects ``ok`` [K]; ``D`` [3, T, P] world directions, ``o`` [3] origin."""
        out = np.empty((tk.size, D.shape[2]), np.float32)
        kinds = self.objects.kind[ok]
        for kind in (CYLINDER, BOX, ELLIPSOID):
            m = np.nonzero(kinds == kind)[0]
            if m.size == 0:
                continue
            rows, objs = tk[m], ok[m]
            t_in, t_out = _SOA[kind](self._params32[objs], o, D[0][rows], D[1][rows], D[2][rows])
            t_hit = _opaque_hits(t_in, t_out, self._vol[objs], min_range, max_range)
            if m.size == tk.size:
                return t_hit
            out[m] = t_hit
        return out

    def _ground_hits(self, o: np.ndarray, dirs: np.ndarray, den: np.ndarray, occluded_at: np.ndarray, max_range: float,
                     min_range: float, iterations: int) -> tuple[np.ndarray, np.ndarray]:
        """Ground hits of rays from ``o`` [3] along ``dirs`` [3, N] (world): ``(t [N] float32, inf
        where none, gradient [2, N] float32 valid where t is finite)``. ``den`` [N]: the rate of
        change of the rays' height above the mean ground plane, ``dirs . (-slope_x, -slope_y, 1)``.

        The surface lies within ``max_bump`` of its mean plane, so a descending ray meets it between
        the parameters where it crosses the plane raised and lowered by that much: rays whose upper
        crossing is beyond ``occluded_at`` [N] (an object is nearer) or the range are skipped. The
        rest start at the mean plane and take ``iterations`` Newton steps on ``ray z - height``,
        kept inside that bracket (the derivative is bounded away from zero, so a grazing ray over a
        bump cannot jump far). The gradient for shading is the one at the last step's start point.
        """
        hf = self.ground
        N = dirs.shape[1]
        tg = np.full(N, np.inf, np.float32)
        grad = np.empty((2, N), np.float32)
        sx, sy = (float(v) for v in hf.slope)
        ox, oy, oz = (float(v) for v in o)
        dx, dy = dirs[0], dirs[1]
        g0 = oz - (hf.z0 + sx * ox + sy * oy)  # [m] height of the origin above the mean plane
        bump = hf.max_bump()
        top = max(g0 - bump, 0.0)  # [m] height above the top of the bumps
        # a descending ray (den < 0) reaches the top of the bumps at t_top = top / -den: keep those
        # with t_top < min(occluded_at, max_range), i.e. min(...) * den < -top (no division over N)
        q = np.minimum(occluded_at, np.float32(max_range))
        q *= den
        live = q < np.float32(-top)
        live &= den < np.float32(-1e-4)
        idx = np.flatnonzero(live)
        if idx.size == 0:
            return tg, grad
        dxl, dyl, dnl = np.take(dx, idx), np.take(dy, idx), np.take(den, idx)
        invl = np.float32(-1.0) / dnl
        t_lo = invl * np.float32(top)
        t_hi = invl * np.float32(g0 + bump)
        t = invl * np.float32(g0)  # the mean plane
        waves = [(np.float32(a), np.float32(kx), np.float32(ky), np.float32(kx * ox + ky * oy + p))
                 for a, (kx, ky), p in zip(hf.amplitudes, hf.wavevectors, hf.phases)]
        rates, arates = [], []  # per wave: phase change per metre along each ray, and amplitude x that
        for a, kx, ky, _ in waves:
            r = dxl * kx
            r += dyl * ky
            rates.append(r)
            arates.append(r * a)
        cos_k = [np.empty_like(t) for _ in waves]
        ph = np.empty_like(t)
        tmp = np.empty_like(t)
        f = np.empty_like(t)
        fp = np.empty_like(t)
        for _ in range(max(iterations, 1)):
            np.multiply(t, dnl, out=f)
            f += np.float32(g0)  # ray height above the plane
            fp[:] = dnl
            for (a, _, _, ph0), r, ar, c in zip(waves, rates, arates, cos_k):
                np.multiply(r, t, out=ph)
                ph += ph0
                np.cos(ph, out=c)
                np.sin(ph, out=ph)
                ph *= a
                f -= ph
                np.multiply(ar, c, out=tmp)
                fp -= tmp
            np.multiply(dnl, np.float32(0.5), out=tmp)
            np.minimum(fp, tmp, out=fp)
            f /= fp
            t -= f
            np.clip(t, t_lo, t_hi, out=t)
        gx = np.full(idx.size, np.float32(sx))
        gy = np.full(idx.size, np.float32(sy))
        for (a, kx, ky, _), c in zip(waves, cos_k):
            np.multiply(c, a * kx, out=tmp)
            gx += tmp
            np.multiply(c, a * ky, out=tmp)
            gy += tmp
        bad = t < np.float32(min_range)
        bad |= t > np.float32(max_range)
        np.copyto(t, np.float32(np.inf), where=bad)
        tg[idx] = t
        grad[0][idx] = gx
        grad[1][idx] = gy
        return tg, grad

    def _ground_class(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground class ids (uint8) at world points (x, y) [K] (the default class outside the map)."""
        gm = self.ground_map
        rows, cols = self._gmap.shape
        inv = np.float32(1.0 / gm.resolution)
        c = np.floor((x - np.float32(gm.origin[0])) * inv + np.float32(1.5)).astype(np.int32)
        r = np.floor((y - np.float32(gm.origin[1])) * inv + np.float32(1.5)).astype(np.int32)
        np.clip(c, 0, cols - 1, out=c)
        np.clip(r, 0, rows - 1, out=r)
        r *= cols
        r += c
        return np.take(self._gmap.reshape(-1), r)


def _opaque_hits(t_in: np.ndarray, t_out: np.ndarray, vol: np.ndarray, min_range: float, max_range: float) -> np.ndarray:
    """Camera distance [K, P] float32 from entry/exit parameters (inf where nothing is seen).

    A ray sees a surface at ``t_in`` if it lies in [min_range, max_range] and before ``t_out``.
    A ray starting inside an object (``t_in < min_range < t_out``) sees it at ``min_range``, or,
    inside a volume (``vol`` [K] bool), at its exit or 0.3 m ahead, whichever is nearer. NaN
    parameters (rays that miss) give inf."""
    lo = np.float32(min_range)
    t_hit = np.maximum(t_in, lo)
    inside = t_in < lo  # rare: the origin is inside the object (volumes: pushing through foliage)
    if vol.any() and inside.any():
        fix = inside & vol[:, None]
        np.copyto(t_hit, np.minimum(t_out, np.float32(0.3) + lo), where=fix)
    ok = t_out > t_hit
    ok &= t_hit <= np.float32(max_range)
    np.copyto(t_hit, np.float32(np.inf), where=~ok)
    return t_hit


def _cylinder_soa(p: np.ndarray, o: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray):
    """Vertical capped cylinders ``p`` [K, 7] float32, one origin ``o`` [3], directions [K, P] per
    component: ``(t_in, t_out)`` [K, P] (NaN or t_in >= t_out where a ray misses)."""
    rx = (o[0] - p[:, 0])[:, None]
    ry = (o[1] - p[:, 1])[:, None]
    cc = rx * rx + ry * ry - (p[:, 4] * p[:, 4])[:, None]
    a = dx * dx
    a += dy * dy
    b = dx * rx
    b += dy * ry
    disc = b * b
    disc -= a * cc
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.sqrt(disc, out=disc)
        ia = np.divide(1.0, a, out=a)
        np.negative(b, out=b)
        ts0 = (b - q) * ia
        ts1 = np.add(b, q, out=b)
        ts1 *= ia
        iz = 1.0 / dz
        tza = (p[:, 2:3] - o[2]) * iz
        tzb = np.multiply(p[:, 3:4] - o[2], iz, out=iz)
    t_in = np.maximum(ts0, np.minimum(tza, tzb), out=ts0)
    t_out = np.minimum(ts1, np.maximum(tza, tzb, out=tza), out=ts1)
    return t_in, t_out


def _yaw_frame(p: np.ndarray, o: np.ndarray):
    """Per-primitive yaw cosine/sine and the origin in its frame, each [K, 1] float32."""
    c = np.cos(p[:, 6])[:, None]
    s = np.sin(p[:, 6])[:, None]
    rx = (o[0] - p[:, 0])[:, None]
    ry = (o[1] - p[:, 1])[:, None]
    rz = (o[2] - p[:, 2])[:, None]
    return c, s, c * rx + s * ry, c * ry - s * rx, rz


def _box_soa(p: np.ndarray, o: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray):
    """Yaw-oriented boxes ``p`` [K, 7]: ``(t_in, t_out)`` [K, P], as :func:`_cylinder_soa`.
    A ray parallel to a slab gets +-inf there from the IEEE division (inside: unbounded)."""
    c, s, olx, oly, olz = _yaw_frame(p, o)
    dlx = dx * c
    dlx += dy * s
    dly = dy * c
    dly -= dx * s
    lo = hi = None
    with np.errstate(invalid="ignore", divide="ignore"):
        for ol, dl, h in ((olx, dlx, p[:, 3:4]), (oly, dly, p[:, 4:5]), (olz, dz, p[:, 5:6])):
            inv = 1.0 / dl
            t1 = (-h - ol) * inv
            t2 = np.multiply(h - ol, inv, out=inv)
            near = np.minimum(t1, t2)
            far = np.maximum(t1, t2, out=t1)
            if lo is None:
                lo, hi = near, far
            else:
                np.maximum(lo, near, out=lo)
                np.minimum(hi, far, out=hi)
    return lo, hi


def _ellipsoid_soa(p: np.ndarray, o: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray):
    """Yaw-oriented ellipsoids ``p`` [K, 7]: ``(t_in, t_out)`` [K, P], as :func:`_cylinder_soa`.
    The ray is mapped into the unit-sphere frame of each ellipsoid (rotation and axis scaling)."""
    c, s, olx, oly, olz = _yaw_frame(p, o)
    ia, ib, ic = 1.0 / p[:, 3:4], 1.0 / p[:, 4:5], 1.0 / p[:, 5:6]
    ox, oy, oz = olx * ia, oly * ib, olz * ic
    cc = ox * ox + oy * oy + oz * oz - 1.0
    ex = dx * (c * ia)
    ex += dy * (s * ia)
    ey = dy * (c * ib)
    ey -= dx * (s * ib)
    ez = dz * ic
    b = ex * ox
    b += ey * oy
    b += ez * oz
    a = np.multiply(ex, ex, out=ex)
    a += np.multiply(ey, ey, out=ey)
    a += np.multiply(ez, ez, out=ez)
    disc = b * b
    disc -= a * cc
    with np.errstate(invalid="ignore"):
        q = np.sqrt(disc, out=disc)
    ia_ = np.divide(1.0, a, out=a)
    np.negative(b, out=b)
    t_in = b - q
    t_in *= ia_
    t_out = np.add(b, q, out=b)
    t_out *= ia_
    return t_in, t_out


_SOA = {CYLINDER: _cylinder_soa, BOX: _box_soa, ELLIPSOID: _ellipsoid_soa}


def _uniform_hash(a: np.ndarray, b: np.ndarray, salt: int) -> np.ndarray:
    """Deterministic uniform values in (0, 1) (float32) from integer arrays ``a``, ``b`` and a salt."""
    h = (a.astype(np.uint32) * np.uint32(0x9E3779B1)) ^ (b.astype(np.uint32) * np.uint32(0x85EBCA77)) ^ np.uint32(salt)
    h ^= h >> np.uint32(16)
    h *= np.uint32(0x7FEB352D)
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x846CA68B)
    h ^= h >> np.uint32(16)
    return ((h >> np.uint32(8)).astype(np.float32) + np.float32(0.5)) * np.float32(1.0 / (1 << 24))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)
