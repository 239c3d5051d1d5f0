"""Vectorised ray casting against the analytic scene (objects + heightfield ground).

Rays come in *bundles*: a sensor's fixed ray grid (LiDAR beams x columns, camera pixels) cut into
tiles of neighbouring rays. Each tile has a bounding cone (axis, half-angle), so culling tests
tiles against the objects' bounding spheres ([tiles, spheres] work), and only surviving
(tile, object) pairs are intersected ray by ray. The nearest hit per ray is a ``minimum.at``
over integer keys that pack (distance, object). No Python loop runs over rays or pixels; the loop
over the three primitive types is the only one.
"""

from __future__ import annotations

from dataclasses import dataclass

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
    """

    dirs: np.ndarray
    axis: np.ndarray
    half_angle: np.ndarray
    shape: tuple[int, int]
    tile: tuple[int, int]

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

    def candidate_pairs(self, bundle: RayBundle, R: np.ndarray, origin: np.ndarray, max_range: float) -> tuple[np.ndarray, np.ndarray]:
        """(tile index [K], object index [K]): tiles whose cone meets an object's bounding sphere."""
        if self.sph_r.size == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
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
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        axes_w = bundle.axis @ R.T  # [T, 3]
        cu = c[si] / np.maximum(dist[si], 1e-9)[:, None]
        ang = np.arccos(np.clip(axes_w @ cu.T, -1, 1))  # [T, s]
        ok = (ang <= bundle.half_angle[:, None] + ang_r[si][None, :]) | inside[si][None, :]
        ti, sj = np.nonzero(ok)
        obj = self.sph_obj[si[sj]]
        # several spheres of one object may select the same tile: dedupe (tile, object)
        key = np.unique(ti.astype(np.int64) * (len(self.objects) + 1) + obj)
        return key // (len(self.objects) + 1), key % (len(self.objects) + 1)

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
