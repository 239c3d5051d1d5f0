"""Camera renderer: ray casting per pixel, per-class albedo with procedural solid textures,
sun shading, sky, sensor noise. Also returns the ground-truth class image and depth.

Textures are evaluated at the 3D hit point (world frame), so they stay put on surfaces as the
camera moves. Dense bushes get dark blue-green blotches, grass light yellow-green fine vertical
streaks, trunks brown bark, rocks grey mottling: a colour threshold alone does not separate rigid
from pliable vegetation, but shade, hue and texture together do.

Cost per frame is what the simulator's real-time budget is about (10 Hz camera on one core): cell
noise is a table lookup at a hash of the cell's integer coordinates, pixels are shaded in groups of
one class (its albedo, softness and texture are constants there), and the sensor noise is a window
of a fixed table of iid uniform values at a random offset per frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.sim.classes import CLASS_TABLE, ClassTable
from splatblox_ros.sim.objects import BOX, CYLINDER
from splatblox_ros.sim.raycast import RayBundle, RayCaster


@dataclass(frozen=True)
class RenderConfig:
    """Attributes:
    max_range: [m] rays that hit nothing nearer show the sky.
    sun_elevation_deg: [deg] sun elevation above the horizon.
    sun_azimuth_deg: [deg] sun azimuth (world frame, from +x towards +y).
    ambient: ambient light fraction in [0, 1] (the rest is direct sun, Lambertian).
    noise: standard deviation of the per-pixel sensor noise, in [0, 1] of full scale.
    haze_distance: [m] distance at which the colour is half-way to the horizon haze.
    """

    max_range: float = 120.0
    sun_elevation_deg: float = 50.0
    sun_azimuth_deg: float = 30.0
    ambient: float = 0.55
    noise: float = 0.012
    haze_distance: float = 150.0

    def __post_init__(self) -> None:
        if not 1.0 <= self.max_range <= 1000.0:
            raise ValueError(f"max_range must be in [1, 1000] m, got {self.max_range}")
        if not 0.0 < self.sun_elevation_deg <= 90.0:
            raise ValueError(f"sun_elevation_deg must be in (0, 90] deg, got {self.sun_elevation_deg}")
        if not 0.0 <= self.ambient <= 1.0:
            raise ValueError(f"ambient must be in [0, 1], got {self.ambient}")
        if not 0.0 <= self.noise <= 0.2:
            raise ValueError(f"noise must be in [0, 0.2], got {self.noise}")
        if not self.haze_distance > 0:
            raise ValueError(f"haze_distance must be > 0 m, got {self.haze_distance}")

    def sun(self) -> np.ndarray:
        el, az = np.radians(self.sun_elevation_deg), np.radians(self.sun_azimuth_deg)
        return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], np.float32)


class Frame(NamedTuple):
    """One rendered camera frame (unpacks as ``rgb, class_id, depth``).

    rgb: [H, W, 3] uint8 RGB. class_id: [H, W] uint8 ground-truth class (0 sky).
    depth: [H, W] float32 [m] z-depth in the optical frame, NaN for sky.
    """

    rgb: np.ndarray
    class_id: np.ndarray
    depth: np.ndarray


def _tile_for(n: int, pref: int = 16) -> int:
    for t in range(pref, 0, -1):
        if n % t == 0:
            return t
    return 1


class CameraBundleCache:
    """Ray bundles per camera model (pixel rays are undistorted once per model)."""

    def __init__(self) -> None:
        self._cache: dict[tuple, RayBundle] = {}

    def get(self, camera: CameraModel) -> RayBundle:
        key = (camera.width, camera.height, camera.K.tobytes(), camera.D.tobytes(), camera.distortion_model)
        if key not in self._cache:
            rays = camera.pixel_rays()  # [H, W, 3] optical frame, z = 1
            self._cache[key] = RayBundle.from_grid(rays, (_tile_for(camera.height), _tile_for(camera.width)))
        return self._cache[key]


# ----------------------------------------------------------------------------- procedural noise
_TABLE_BITS = 16
_TABLE_MASK = np.uint32((1 << _TABLE_BITS) - 1)


def _mix(h: np.ndarray) -> np.ndarray:
    """Integer hash (uint32, in place) used to fill the noise table."""
    h ^= h >> np.uint32(16)
    h *= np.uint32(0x7FEB352D)
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x846CA68B)
    h ^= h >> np.uint32(16)
    return h


#: [65536] float32 noise table, uniform in [-1, 1): the value of lattice cells whose hashed
#: coordinates land on an entry (pure integer arithmetic, so the same on every machine).
_NOISE = (_mix(np.arange(1 << _TABLE_BITS, dtype=np.uint32)) >> np.uint32(8)).astype(np.float32) * np.float32(2.0 / (1 << 24)) - np.float32(1.0)
#: smallest camera noise table, in pixels (a power of two above 640 x 480; 8 MB)
_NOISE_PIXELS = 1 << 19
_NOISE_TABLES: dict[tuple[float, int], np.ndarray] = {}  # by (noise, size), see Renderer._noise_table
_P1, _P2, _P3 = np.uint32(73856093), np.uint32(19349663), np.uint32(83492791)


def _salt(salt: int) -> np.uint32:
    return np.uint32((salt * 2654435761) & 0xFFFFFFFF)


def _lattice(v: np.ndarray, scale: float, prime: np.uint32) -> np.ndarray:
    """``floor(v * scale) * prime`` as wrapping uint32 (one lattice coordinate, hashed)."""
    f = v * np.float32(scale)
    np.floor(f, out=f)
    h = f.astype(np.int32).view(np.uint32)
    h *= prime
    return h


def _cells(x: np.ndarray, y: np.ndarray, z: np.ndarray | None, sx: float, sy: float, sz: float, salt: int) -> np.ndarray:
    """Cell noise in [-1, 1): one random value per cell of size (1/sx, 1/sy, 1/sz) [m] at the
    points (x, y, z) [K] (world); ``z`` None: 2D cells (ground surfaces). A table lookup at a hash
    of the cell's integer coordinates."""
    h = _lattice(x, sx, _P1)
    h ^= _lattice(y, sy, _P2)
    if z is not None:
        h ^= _lattice(z, sz, _P3)
    h ^= _salt(salt)
    h ^= h >> np.uint32(16)
    h &= _TABLE_MASK
    return np.take(_NOISE, h)


def texture(style: str, x: np.ndarray, y: np.ndarray, z: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray | None]:
    """Brightness modulation ``m`` [K] in about [-1.6, 1.3] and a green-yellow hue shift ``h`` [K]
    (None: no shift) for world points (x, y, z) [K] float32 of a surface with texture ``style``.
    Ground styles (speckle, gravel, lawn) are 2D: they vary over x, y only."""
    s = float(scale)
    if style in ("smooth", "sky"):
        return 0.3 * _cells(x, y, z, s, s, s, 1), None
    if style == "bark":  # vertical furrows: fine around, coarse along z
        m = 0.6 * _cells(x, y, z, s * 2, s * 2, s / 6, 2)
        m += 0.4 * _cells(x, y, z, s * 4, s * 4, s / 3, 3)
        return m, None
    if style == "blotchy":  # leaf clusters with dark holes (dense bush, canopy)
        b = _cells(x, y, z, s * 2.3, s * 2.3, s * 2.3, 5)
        m = 0.6 * _cells(x, y, z, s, s, s, 4)
        m += 0.4 * b
        np.copyto(m, np.float32(-1.6), where=b < -0.55)  # deep shadow gaps between clusters
        return m, 0.3 * _cells(x, y, z, s / 3, s / 3, s / 3, 6)
    if style == "mottled":
        m = 0.6 * _cells(x, y, z, s, s, s, 7)
        m += 0.4 * _cells(x, y, z, s * 3, s * 3, s * 3, 8)
        return m, None
    if style == "planks":  # vertical boards along the fence
        m = 0.7 * _cells(x, y, z, s, s, 0.01, 9)
        m += 0.3 * _cells(x, y, z, s * 8, s * 8, s / 4, 10)
        return m, None
    if style == "streaks":  # tall grass: fine vertical blades
        m = 0.7 * _cells(x, y, z, s, s, s / 12, 11)
        m += 0.3 * _cells(x, y, z, s / 4, s / 4, s / 8, 12)
        return m, 0.5 * _cells(x, y, z, s / 6, s / 6, 1.0, 13)
    if style == "tangles":  # vines: diagonal strands
        m = 0.7 * _cells(x + z, y - z, x - y, s, s, s / 6, 14)
        m += 0.3 * _cells(x, y, z, s / 3, s / 3, s / 3, 15)
        return m, 0.4 * _cells(x, y, z, s / 5, s / 5, s / 5, 16)
    if style == "leafy":  # low shrub: small leaves, soft
        m = 0.6 * _cells(x, y, z, s, s, s, 17)
        m += 0.3 * _cells(x, y, z, s / 3, s / 3, s / 3, 18)
        return m, 0.4 * _cells(x, y, z, s / 4, s / 4, s / 4, 19)
    if style == "speckle":
        m = 0.7 * _cells(x, y, None, s, s, 0, 20)
        m += 0.3 * _cells(x, y, None, s / 5, s / 5, 0, 21)
        return m, None
    if style == "gravel":
        a = _cells(x, y, None, s, s, 0, 22)
        m = np.where(a > 0.5, np.float32(1.3), np.float32(0.6) * a)
        m += 0.3 * _cells(x, y, None, s / 4, s / 4, 0, 23)
        return m, None
    if style == "lawn":
        m = 0.6 * _cells(x, y, None, s, s, 0, 24)
        m += 0.4 * _cells(x, y, None, s / 8, s / 8, 0, 25)
        return m, 0.4 * _cells(x, y, None, s / 15, s / 15, 0, 26)
    raise ValueError(f"unknown texture style {style!r}")


# ----------------------------------------------------------------------------- shading
def _lambert(kind: int, prm: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray, sun: np.ndarray) -> np.ndarray:
    """``max(0, n . sun)`` [K] float32 for points (x, y, z) [K] on primitives ``prm`` [K, 7]
    (float32 rows, one per point) of one type; ``sun`` [3] unit, world."""
    sx, sy, sz = (np.float32(v) for v in sun)
    rx = x - prm[:, 0]
    ry = y - prm[:, 1]
    if kind == CYLINDER:
        rr = np.sqrt(rx * rx + ry * ry)
        lam = (rx * sx + ry * sy) / np.maximum(rr, np.float32(1e-9))
        top = z > np.float32(0.5) * (prm[:, 2] + prm[:, 3])
        cap = (rr < prm[:, 4] * np.float32(0.98)) | (z > prm[:, 3] - np.float32(1e-3))
        np.copyto(lam, np.where(top, sz, -sz), where=cap)
        return np.maximum(lam, np.float32(0.0), out=lam)
    c, s = np.cos(prm[:, 6]), np.sin(prm[:, 6])
    rz = z - prm[:, 2]
    lx = c * rx + s * ry
    ly = c * ry - s * rx
    if kind == BOX:
        ax = np.abs(lx) / prm[:, 3]
        ay = np.abs(ly) / prm[:, 4]
        az = np.abs(rz) / prm[:, 5]
        onx = (ax >= ay) & (ax >= az)
        ony = ~onx & (ay >= az)
        onz = ~onx & ~ony
        nlx = np.where(onx, np.sign(lx), np.float32(0.0))
        nly = np.where(ony, np.sign(ly), np.float32(0.0))
        nz = np.where(onz, np.sign(rz), np.float32(0.0))
    else:  # ellipsoid: gradient of the implicit function
        nlx = lx / (prm[:, 3] * prm[:, 3])
        nly = ly / (prm[:, 4] * prm[:, 4])
        nz = rz / (prm[:, 5] * prm[:, 5])
    nx = c * nlx - s * nly
    ny = s * nlx + c * nly
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    lam = nx * sx + ny * sy + nz * sz
    lam /= np.maximum(norm, np.float32(1e-12))
    return np.maximum(lam, np.float32(0.0), out=lam)


# ----------------------------------------------------------------------------- renderer
class Renderer:
    """Renders frames of a scene (a :class:`RayCaster` plus the class table)."""

    def __init__(self, caster: RayCaster, cfg: RenderConfig | None = None, classes: ClassTable = CLASS_TABLE) -> None:
        cfg = RenderConfig() if cfg is None else cfg
        self.caster = caster
        self.cfg = cfg
        self.classes = classes
        self._bundles = CameraBundleCache()
        self._sun = cfg.sun()
        up = np.sqrt(np.linspace(0.0, 1.0, 256, dtype=np.float32))[:, None]
        zenith = np.array([0.38, 0.55, 0.85], np.float32)
        horizon = np.array([0.78, 0.84, 0.90], np.float32)
        self._sky_lut = horizon + (zenith - horizon) * up  # [256, 3] by elevation
        self._sky255 = np.zeros((256, 4), np.float32)  # [256, 4] on the 0..255 scale (4th: padding)
        self._sky255[:, :3] = self._sky_lut * np.float32(255.0)
        # primitive types each object class is drawn on (objects of one class normally share one)
        objs = caster.objects
        self._class_kinds = {int(c): tuple(int(k) for k in np.unique(objs.kind[objs.class_id == c])) for c in np.unique(objs.class_id)}
        # classes lit softly (light scatters inside foliage)
        self._soft = classes.is_pliable.copy()
        for name in ("dense_bush", "tree_canopy"):
            self._soft[classes.id(name)] = True

    def render(self, camera: CameraModel, T_world_cam: np.ndarray, rng: np.random.Generator | None = None) -> Frame:
        """Render ``camera`` at pose ``T_world_cam`` (4x4, optical frame). ``rng`` drives the
        sensor noise (None: no noise).

        Pixels are shaded in groups of one class and one primitive type (a stable sort of the
        pixels by that key), so each group's albedo, softness and texture are constants and its
        rows are contiguous; the noise is drawn per pixel in pixel order, so it does not depend
        on the grouping."""
        cfg = self.cfg
        bundle = self._bundles.get(camera)
        srf = self.caster.cast_surfaces(bundle, T_world_cam, cfg.max_range, min_range=0.05, ground_iterations=2)
        N = srf.t.size
        t, obj, cls = srf.t, srf.obj, srf.class_id
        # pixels grouped by class (a stable radix sort of uint8), then by primitive type within it
        order = np.argsort(cls, kind="stable")
        bounds = np.searchsorted(np.take(cls, order), np.arange(257))
        kind_of = None
        # sensor noise: a window of the renderer's noise table at a random offset (the table holds
        # iid uniform values, so each frame gets fresh iid noise per pixel and channel)
        table = self._noise_table(N) if rng is not None and cfg.noise > 0 else None
        off = int(rng.integers(0, table.shape[0])) if table is not None else None
        rgbx = np.empty(N, np.uint32)  # packed R, G, B, pad bytes: one 4-byte store per pixel
        haze_inv = np.float32(-1.0 / cfg.haze_distance)
        amb = np.float32(cfg.ambient)
        for cid in np.nonzero(np.diff(bounds))[0]:  # classes present (a handful)
            idx_c = order[bounds[cid]:bounds[cid + 1]]
            kinds = self._class_kinds.get(int(cid), (3,))  # 3: ground or sky
            if len(kinds) == 1:
                parts = [(kinds[0], idx_c)]
            else:  # a class on several primitive types (not in the stock scenarios)
                if kind_of is None:
                    kind_of = np.concatenate([[3, 3], self.caster.objects.kind]).astype(np.int8)  # by obj + 2
                k = np.take(kind_of, np.take(obj, idx_c) + 2)
                parts = [(q, idx_c[k == q]) for q in kinds]
            for kind, idx in parts:
                if off is None:
                    out = np.full((idx.size, 4), 0.5, np.float32)  # + 0.5: truncation below rounds
                else:
                    nidx = idx + off
                    nidx &= table.shape[0] - 1
                    out = np.take(table, nidx, axis=0)  # [K, 4]: noise + 0.5, pad 0
                if cid == 0:  # sky: gradient by elevation
                    el = np.clip(np.take(srf.dirs[2], idx) * np.float32(255.0), 0, 255).astype(np.int32)
                    out += np.take(self._sky255, el, axis=0)
                else:
                    self._shade(int(cid), kind, idx, srf, amb, haze_inv, out)
                np.clip(out, 0.0, 255.0, out=out)
                rgbx[idx] = out.astype(np.uint8).view(np.uint32).reshape(-1)  # truncating v + 0.5: rounding
        rgbx = bundle.to_grid(rgbx).view(np.uint8).reshape(*bundle.shape, 4)
        rgb = np.empty((*bundle.shape, 3), np.uint8)
        for ch in range(3):  # one channel at a time: much faster than a 3-of-4-bytes strided copy
            rgb[..., ch] = rgbx[..., ch]
        depth = t * bundle.soa[2].reshape(N)
        depth[obj == -2] = np.nan
        return Frame(rgb, bundle.to_grid(cls), bundle.to_grid(depth))

    def _noise_table(self, n_pixels: int) -> np.ndarray:
        """[S, 4] float32 with S a power of two >= ``n_pixels`` (at least 2^19): uniform noise with
        the configured standard deviation on the 0..255 scale plus 0.5 (for rounding) in the three
        colour columns, 0 in the fourth. Built once per (noise, size) from an integer hash (the
        same on every machine) and shared by all renderers."""
        size = max(_NOISE_PIXELS, 1 << int(np.ceil(np.log2(max(n_pixels, 1)))))
        key = (float(self.cfg.noise), size)
        if key not in _NOISE_TABLES:
            width = self.cfg.noise * np.sqrt(12.0) * 255.0
            u = _mix(np.arange(size * 4, dtype=np.uint32) ^ np.uint32(0x2545F491)) >> np.uint32(8)
            v = (u.astype(np.float64) + 0.5) * (width / (1 << 24)) + (0.5 - 0.5 * width)
            v = v.reshape(size, 4).astype(np.float32)
            v[:, 3] = 0.0
            v.flags.writeable = False
            _NOISE_TABLES[key] = v
        return _NOISE_TABLES[key]

    def _shade(self, cid: int, kind: int, idx: np.ndarray, srf, amb: np.float32, haze_inv: np.float32, out: np.ndarray) -> None:
        """Colour of the pixels ``idx`` [K] that all see class ``cid`` on primitives of type
        ``kind`` (3: ground), on the 0..255 scale, added to ``out`` [K, >= 3] float32 (which holds
        the noise): albedo x shading x texture, hazed."""
        c = self.classes[cid]
        t = np.take(srf.t, idx)
        x = np.take(srf.dirs[0], idx)
        x *= t
        x += srf.origin[0]
        y = np.take(srf.dirs[1], idx)
        y *= t
        y += srf.origin[1]
        z = np.take(srf.dirs[2], idx)
        z *= t
        z += srf.origin[2]
        if kind == 3:
            gx, gy = np.take(srf.ground_grad[0], idx), np.take(srf.ground_grad[1], idx)
            sx, sy, sz = (np.float32(v) for v in self._sun)
            lam = sz - gx * sx - gy * sy
            lam /= np.sqrt(gx * gx + gy * gy + np.float32(1.0))
            np.maximum(lam, np.float32(0.0), out=lam)
        else:
            lam = _lambert(kind, np.take(self.caster._params32, np.take(srf.obj, idx), axis=0), x, y, z, self._sun)
        # light: ambient + sun; vegetation volumes scatter light, so their shading is softer
        if self._soft[cid]:
            shade = np.float32(0.35) * lam + np.float32(0.75)
        else:
            shade = (np.float32(1.0) - amb) * lam + amb
        m, h = texture(c.texture, x, y, z, c.texture_scale)
        m *= np.float32(c.texture_contrast)
        m += np.float32(1.0)
        shade *= m
        # haze towards the horizon colour: col * (1 - hz) + horizon * hz, hz = 1 - exp(-t / d)
        keep = np.exp(t * haze_inv)  # 1 - hz
        shade *= keep
        shade *= np.float32(255.0)
        hz = np.float32(1.0) - keep
        alb = self.classes.albedo[cid]
        h255 = self._sky255[0]
        for ch in range(3):
            col = shade * alb[ch]
            if ch == 0 and h is not None:  # yellow shift: more red with the green
                h *= np.float32(0.06) * alb[1]
                h *= shade
                col += h
            col += h255[ch] * hz
            out[:, ch] += col
