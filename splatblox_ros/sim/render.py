"""Camera renderer: ray casting per pixel, per-class albedo with procedural solid textures,
sun shading, sky, sensor noise. Also returns the ground-truth class image and depth.

Textures are evaluated at the 3D hit point (world frame), so they stay put on surfaces as the
camera moves. Dense bushes get dark blue-green blotches, grass light yellow-green fine vertical
streaks, trunks brown bark, rocks grey mottling: a colour threshold alone does not separate rigid
from pliable vegetation, but shade, hue and texture together do.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.sim.classes import CLASS_TABLE, ClassTable
from splatblox_ros.sim.objects import BOX, CYLINDER, ELLIPSOID, surface_normals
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
def _hash(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, salt: int) -> np.ndarray:
    """Deterministic pseudo-random values in [0, 1) from integer lattice coordinates."""
    h = (ix.astype(np.uint32) * np.uint32(73856093)) ^ (iy.astype(np.uint32) * np.uint32(19349663)) ^ (
        iz.astype(np.uint32) * np.uint32(83492791)
    ) ^ np.uint32(salt * 2654435761 & 0xFFFFFFFF)
    h ^= h >> np.uint32(13)
    h *= np.uint32(0x5BD1E995)
    h ^= h >> np.uint32(15)
    return (h & np.uint32(0xFFFF)).astype(np.float32) / np.float32(65536.0)


def _cells(p: np.ndarray, sx: float, sy: float, sz: float, salt: int) -> np.ndarray:
    """Cell noise in [-1, 1): one random value per cell of size (1/sx, 1/sy, 1/sz)."""
    return 2.0 * _hash(np.floor(p[:, 0] * sx), np.floor(p[:, 1] * sy), np.floor(p[:, 2] * sz), salt) - 1.0


def texture(style: str, p: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Brightness modulation ``m`` [K] in about [-1, 1] and a green-yellow hue shift ``h`` [K] for
    points ``p`` [K, 3] (world) of a surface with texture ``style``."""
    s = float(scale)
    zero = np.zeros(len(p), np.float32)
    if style in ("smooth", "sky"):
        return 0.3 * _cells(p, s, s, s, 1), zero
    if style == "bark":  # vertical furrows: fine around, coarse along z
        return 0.6 * _cells(p, s * 2, s * 2, s / 6, 2) + 0.4 * _cells(p, s * 4, s * 4, s / 3, 3), zero
    if style == "blotchy":  # leaf clusters with dark holes (dense bush, canopy)
        a = _cells(p, s, s, s, 4)
        b = _cells(p, s * 2.3, s * 2.3, s * 2.3, 5)
        m = 0.6 * a + 0.4 * b
        m = np.where(b < -0.55, -1.6, m)  # deep shadow gaps between clusters
        return m, 0.3 * _cells(p, s / 3, s / 3, s / 3, 6)
    if style == "mottled":
        return 0.6 * _cells(p, s, s, s, 7) + 0.4 * _cells(p, s * 3, s * 3, s * 3, 8), zero
    if style == "planks":  # vertical boards along the fence
        return 0.7 * _cells(p, s, s, 0.01, 9) + 0.3 * _cells(p, s * 8, s * 8, s / 4, 10), zero
    if style == "streaks":  # tall grass: fine vertical blades
        return 0.7 * _cells(p, s, s, s / 12, 11) + 0.3 * _cells(p, s / 4, s / 4, s / 8, 12), 0.5 * _cells(p, s / 6, s / 6, 1.0, 13)
    if style == "tangles":  # vines: diagonal strands
        q = np.stack([p[:, 0] + p[:, 2], p[:, 1] - p[:, 2], p[:, 0] - p[:, 1]], 1)
        return 0.7 * _cells(q, s, s, s / 6, 14) + 0.3 * _cells(p, s / 3, s / 3, s / 3, 15), 0.4 * _cells(p, s / 5, s / 5, s / 5, 16)
    if style == "leafy":  # low shrub: small leaves, soft
        return 0.6 * _cells(p, s, s, s, 17) + 0.3 * _cells(p, s / 3, s / 3, s / 3, 18), 0.4 * _cells(p, s / 4, s / 4, s / 4, 19)
    if style == "speckle":
        return 0.7 * _cells(p, s, s, 1.0, 20) + 0.3 * _cells(p, s / 5, s / 5, 1.0, 21), zero
    if style == "gravel":
        a = _cells(p, s, s, 1.0, 22)
        return np.where(a > 0.5, 1.3, 0.6 * a) + 0.3 * _cells(p, s / 4, s / 4, 1.0, 23), zero
    if style == "lawn":
        return 0.6 * _cells(p, s, s, 1.0, 24) + 0.4 * _cells(p, s / 8, s / 8, 1.0, 25), 0.4 * _cells(p, s / 15, s / 15, 1.0, 26)
    raise ValueError(f"unknown texture style {style!r}")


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
        # classes lit softly (light scatters inside foliage)
        self._soft = classes.is_pliable.copy()
        for name in ("dense_bush", "tree_canopy"):
            self._soft[classes.id(name)] = True

    def render(self, camera: CameraModel, T_world_cam: np.ndarray, rng: np.random.Generator | None = None) -> Frame:
        """Render ``camera`` at pose ``T_world_cam`` (4x4, optical frame). ``rng`` drives the
        sensor noise (None: no noise)."""
        bundle = self._bundles.get(camera)
        hits = self.caster.cast(bundle, T_world_cam, self.cfg.max_range, min_range=0.05, rng=None, ground_iterations=2)
        N = hits.t.size
        cls = hits.class_id
        hit = np.isfinite(hits.t)
        hi = np.nonzero(hit)[0]  # only pixels that see a surface are shaded and textured
        pts, hcls, hobj = hits.points[hi], cls[hi], hits.obj[hi]
        normals = np.empty((hi.size, 3), np.float32)
        objs = self.caster.objects
        kinds = np.where(hobj >= 0, objs.kind[np.maximum(hobj, 0)], -1)
        for kind in (CYLINDER, BOX, ELLIPSOID):
            m = np.nonzero(kinds == kind)[0]
            if m.size:
                normals[m] = surface_normals(kind, self.caster._params32[hobj[m]], pts[m])
        g = np.nonzero(kinds == -1)[0]
        if g.size:
            normals[g] = self.caster.ground.normal(pts[g, 0], pts[g, 1])
        # light: ambient + sun; vegetation volumes scatter light, so their shading is softer
        sx, sy, sz = (float(v) for v in self._sun)
        lam = np.clip(normals[:, 0] * sx + normals[:, 1] * sy + normals[:, 2] * sz, 0.0, 1.0)  # (matmul with a 3-vector is slow)
        soft = self._soft[hcls]
        amb = np.float32(self.cfg.ambient)
        shade = np.where(soft, 0.75 + 0.35 * lam, amb + (1 - amb) * lam).astype(np.float32)
        mod = np.zeros(hi.size, np.float32)
        hue = np.zeros(hi.size, np.float32)
        for cid in np.nonzero(np.bincount(hcls, minlength=256))[0]:  # per class present (a handful)
            c = self.classes[int(cid)]
            idx = np.nonzero(hcls == cid)[0]
            m, h = texture(c.texture, pts[idx], c.texture_scale)
            mod[idx] = c.texture_contrast * m
            hue[idx] = 0.06 * h
        col = self.classes.albedo[hcls] * (shade * (1.0 + mod))[:, None]
        col[:, 0] += hue * col[:, 1]  # yellow shift: more red with the green
        haze = (1.0 - np.exp(-hits.t[hi] / np.float32(self.cfg.haze_distance)))[:, None]
        out = np.empty((N, 3), np.float32)
        miss = np.nonzero(~hit)[0]
        out[miss] = self._sky(hits.dirs[miss, 2])
        out[hi] = col + (self._sky_lut[0] - col) * haze  # haze towards the horizon colour
        if rng is not None and self.cfg.noise > 0:
            # uniform noise with the configured standard deviation (much cheaper than Gaussian)
            a = np.float32(self.cfg.noise * np.sqrt(3.0) * 2.0)
            out += (rng.random(out.shape, dtype=np.float32) - np.float32(0.5)) * a
        rgb = np.clip(out * 255.0 + 0.5, 0, 255).astype(np.uint8)
        dz = bundle.dirs.reshape(-1, 3)[:, 2]
        depth = np.full(N, np.nan, np.float32)
        depth[hi] = hits.t[hi] * dz[hi]
        return Frame(bundle.to_grid(rgb), bundle.to_grid(cls), bundle.to_grid(depth))

    def _sky(self, dir_z: np.ndarray) -> np.ndarray:
        """Sky colour [N, 3] for ray elevations (world z of unit directions [N]): a lookup table."""
        i = np.clip((dir_z * 255.0).astype(np.int32), 0, 255)
        return self._sky_lut[i]
