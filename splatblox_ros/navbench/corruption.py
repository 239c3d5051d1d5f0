"""Corrupted segmentation for the robustness table: flipped classes, smeared class boundaries, and
persistent blobs of a wrong class that stay on the scene for 0.5-2 s (issue #16).

All act on the class image (ids ``0..K-1``, 255 unknown) and the cost image follows from the
cost table, so a corrupted frame is still a valid segmentation, only a wrong one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.navbench.config import CorruptionConfig

UNKNOWN_CLASS = 255


def corrupt_classes(class_image: np.ndarray, num_classes: int, cfg: CorruptionConfig, rng: np.random.Generator) -> np.ndarray:
    """A corrupted copy of ``class_image``.

    Args:
        class_image: [H, W] uint8 class ids (255 unknown).
        num_classes: K, the number of cost classes (ids 0..K-1).
        cfg: what to corrupt.
        rng: random stream (the caller seeds it per frame for reproducibility).
    Returns:
        [H, W] uint8: boundaries smeared first (``blur_px``), then ``flip_fraction`` of the pixels
        given a uniformly random *other* class (unknown pixels may become known and vice versa is
        not done: a flipped unknown pixel gets a random class).
    """
    out = np.asarray(class_image, dtype=np.uint8).copy()
    h, w = out.shape
    if cfg.blur_px > 0:
        r = int(cfg.blur_px)
        edge = ndimage.maximum_filter(out, size=3) != ndimage.minimum_filter(out, size=3)
        near = ndimage.binary_dilation(edge, iterations=r)
        vv, uu = np.nonzero(near)
        dv = rng.integers(-r, r + 1, vv.size)
        du = rng.integers(-r, r + 1, uu.size)
        out[vv, uu] = class_image[np.clip(vv + dv, 0, h - 1), np.clip(uu + du, 0, w - 1)]
    if cfg.flip_fraction > 0 and num_classes > 1:
        flip = rng.random((h, w)) < cfg.flip_fraction
        cur = out[flip].astype(np.int64)
        known = cur < num_classes
        new = rng.integers(0, num_classes - 1, cur.size)
        new = np.where(known & (new >= cur), new + 1, new)  # a different class for known pixels
        out[flip] = new.astype(np.uint8)
    return out


@dataclass
class Blob:
    """One wrong-class blob: a sphere in the world (odom) painted onto every pixel whose ray passes through it."""

    centre: np.ndarray  # [3] odom (m)
    radius: float  # [m]
    class_id: int
    end_ns: int  # last stamp it is shown at


class PersistentBlobs:
    """Spatially correlated segmentation errors that persist and follow the scene, not the image.

    A real segmenter's mistakes are patches (a bush's shadow read as rock, a trunk read as grass)
    that last several frames and stay on the same part of the world while the camera moves. Each
    blob is a sphere anchored in odom: centred ``U(0, radius)`` above the point where the ray of a
    random pixel meets the ground plane (``ground_z``, the base's height) between
    ``blob_min_range`` and ``blob_max_range``; its radius is ``blob_radius * U(0.5, 1.5)``. Every
    frame each blob is projected: the known pixels whose ray passes within its radius take its
    class (no occlusion test: it also covers what stands in front of it). It is shown for
    ``U(blob_min_life_s, blob_max_life_s)`` and then replaced, so ``blob_count`` blobs live at any
    time. Its class is a random class other than the most common one under it at spawn.
    """

    def __init__(self, cfg: CorruptionConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.blobs: list[Blob] = []
        self._rays: tuple[tuple, np.ndarray] | None = None  # (camera key, unit rays [H, W, 3] optical frame)

    def _unit_rays(self, camera: CameraModel) -> np.ndarray:
        key = (camera.width, camera.height, camera.K.tobytes(), camera.D.tobytes())
        if self._rays is None or self._rays[0] != key:
            r = camera.pixel_rays()
            self._rays = (key, r / np.linalg.norm(r, axis=2, keepdims=True))
        return self._rays[1]

    def _masks(self, rays_odom: np.ndarray, origin: np.ndarray, blobs: list[Blob]) -> list[np.ndarray]:
        out = []
        for b in blobs:
            d = b.centre - origin
            t = rays_odom @ d  # [H, W] distance along each ray to the closest approach
            miss2 = float(d @ d) - t * t
            out.append((t > 0) & (miss2 <= b.radius * b.radius))
        return out

    def _spawn(self, class_image: np.ndarray, num_classes: int, rays_odom: np.ndarray, origin: np.ndarray,
               ground_z: float, stamp_ns: int) -> Blob | None:
        cfg, rng = self.cfg, self.rng
        h, w = class_image.shape
        for _ in range(20):  # a random pixel whose ray meets the ground in range
            v, u = int(rng.integers(h)), int(rng.integers(w))
            ray = rays_odom[v, u]
            if ray[2] >= -1e-6:
                continue
            t = (ground_z - origin[2]) / ray[2]
            hit = origin + t * ray
            rng_xy = float(np.hypot(*(hit[:2] - origin[:2])))
            if not (cfg.blob_min_range <= rng_xy <= cfg.blob_max_range):
                continue
            radius = cfg.blob_radius * float(rng.uniform(0.5, 1.5))
            centre = hit + np.array([0.0, 0.0, float(rng.uniform(0.0, radius))])
            life_ns = int(1e9 * rng.uniform(cfg.blob_min_life_s, cfg.blob_max_life_s))
            blob = Blob(centre, radius, 0, stamp_ns + life_ns)
            under = class_image[self._masks(rays_odom, origin, [blob])[0]]
            under = under[under < num_classes]
            common = int(np.bincount(under, minlength=num_classes).argmax()) if under.size else -1
            choices = [c for c in range(num_classes) if c != common]
            blob.class_id = int(choices[int(rng.integers(len(choices)))])
            return blob
        return None

    def apply(self, class_image: np.ndarray, num_classes: int, camera: CameraModel, T_odom_cam: np.ndarray,
              stamp_ns: int, ground_z: float) -> np.ndarray:
        """A copy of ``class_image`` [H, W] uint8 (camera ``camera``, pose ``T_odom_cam`` [4, 4] at
        ``stamp_ns``) with the live blobs painted on its known pixels; expired blobs are replaced first."""
        out = np.asarray(class_image, dtype=np.uint8).copy()
        if out.shape != (camera.height, camera.width):
            raise ValueError(f"class_image shape {out.shape} does not match the camera ({camera.height}, {camera.width})")
        if self.cfg.blob_count <= 0 or num_classes < 2:
            return out
        T = np.asarray(T_odom_cam, dtype=np.float64)
        rays_odom = self._unit_rays(camera) @ T[:3, :3].T
        origin = T[:3, 3]
        self.blobs = [b for b in self.blobs if b.end_ns >= stamp_ns]
        while len(self.blobs) < self.cfg.blob_count:
            blob = self._spawn(out, num_classes, rays_odom, origin, ground_z, stamp_ns)
            if blob is None:  # the view does not see the ground in range: try again next frame
                break
            self.blobs.append(blob)
        known = out < num_classes
        for b, mask in zip(self.blobs, self._masks(rays_odom, origin, self.blobs)):
            out[mask & known] = b.class_id
        return out
