"""Keyframes: cost images resampled to the undistorted render pinhole, and a bounded store."""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from splatblox_ros.core.camera import CameraModel


def render_intrinsics(camera: CameraModel, width: int, height: int) -> tuple[float, float, float, float]:
    """``(fx, fy, cx, cy)`` [px] of the undistorted pinhole at the render resolution (the camera's K rescaled)."""
    s = camera.scaled(width, height)
    return s.fx, s.fy, s.cx, s.cy


def _block_sums(valid: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(valid.sum(axis=(1, 3)), values.sum(axis=(1, 3)))`` of [h, f, w, f] blocks (int64, float32).

    For f < 8 the sums run as numpy runs that reduction (along the last axis, then along axis 1,
    one addition after another), as whole-plane additions: the same values, without numpy's
    per-block inner loops of f elements. From f = 8 numpy sums the last axis pairwise, so the
    reduction itself runs.
    """
    f = values.shape[3]
    if f >= 8:
        return valid.sum(axis=(1, 3)), values.sum(axis=(1, 3))
    v = valid.view(np.uint8)
    s3, n3 = values[..., 0].copy(), v[..., 0].astype(np.int64)
    for c in range(1, f):
        s3 += values[..., c]
        n3 += v[..., c]
    s, n = s3[:, 0].copy(), n3[:, 0].copy()
    for r in range(1, f):
        s += s3[:, r]
        n += n3[:, r]
    return n, s


class CostImageResampler:
    """Maps a cost image [H, W] (camera resolution, distorted, NaN = unknown) to the render pinhole [h, w].

    The image is first box-averaged over its valid pixels by the largest integer factor that
    keeps it at least the render size, then each render pixel takes the nearest pixel of that
    image at the distorted position of its ray (NaN where it falls outside). The lookup table is
    cached per camera.
    """

    def __init__(self, width: int, height: int, cache_size: int = 8) -> None:
        self.width, self.height = width, height
        self._cache: OrderedDict[tuple, tuple[int, np.ndarray, np.ndarray]] = OrderedDict()
        self._cache_size = cache_size

    def _table(self, camera: CameraModel) -> tuple[int, np.ndarray, np.ndarray]:
        key = (camera.width, camera.height, camera.K.tobytes(), camera.D.tobytes(), camera.distortion_model)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        f = max(1, min(camera.width // self.width, camera.height // self.height))
        fx, fy, cx, cy = render_intrinsics(camera, self.width, self.height)
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        xn, yn = (u - cx) / fx, (v - cy) / fy
        xd, yd = camera.distort(xn, yn)
        us = camera.K[0, 0] * xd + camera.K[0, 1] * yd + camera.K[0, 2]  # source pixel (full resolution)
        vs = camera.K[1, 1] * yd + camera.K[1, 2]
        hd, wd = camera.height // f, camera.width // f
        ud = np.rint((us + 0.5) / f - 0.5)
        vd = np.rint((vs + 0.5) / f - 0.5)
        inside = (ud >= 0) & (ud < wd) & (vd >= 0) & (vd < hd) & np.isfinite(ud) & np.isfinite(vd)
        flat = np.where(inside, vd * wd + ud, 0).astype(np.int64).ravel()
        table = (f, flat, inside.ravel())
        self._cache[key] = table
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return table

    def __call__(self, cost_image: np.ndarray, camera: CameraModel) -> np.ndarray:
        """[h, w] float32 cost image of the render pinhole (NaN unknown) from ``cost_image`` [H, W]."""
        img = np.asarray(cost_image, dtype=np.float32)
        if img.shape != (camera.height, camera.width):
            raise ValueError(f"cost_image shape {img.shape} does not match the camera ({camera.height}, {camera.width})")
        f, flat, inside = self._table(camera)
        hd, wd = camera.height // f, camera.width // f
        if f > 1:
            blocks = img[: hd * f, : wd * f].reshape(hd, f, wd, f)
            valid = np.isfinite(blocks)
            n, s = _block_sums(valid, np.where(valid, blocks, np.float32(0.0)))
            with np.errstate(invalid="ignore", divide="ignore"):
                img = np.where(n > 0, s / np.maximum(n, 1), np.nan).astype(np.float32)
        out = img.reshape(-1)[flat]
        out[~inside] = np.nan
        return out.reshape(self.height, self.width)


@dataclass
class Keyframe:
    """One optimisation view.

    Attributes:
        target: [h, w] float32 cost at the render resolution (0 where invalid).
        valid: [h, w] bool, pixels with a known cost.
        support: [h, w] bool, pixels a LiDAR point of the keyframe's scan (on a pixel with a known
            cost) projects to: the map must cover them (``loss.coverage_loss``).
        T_cam_odom: [4, 4] odom -> camera optical frame.
        T_odom_cam: [4, 4] camera pose in odom (float64 numpy, for keyframe selection).
        intrinsics: (fx, fy, cx, cy) of the render pinhole [px].
        stamp_ns: camera stamp.
    """

    target: Tensor
    valid: Tensor
    support: Tensor
    T_cam_odom: Tensor
    T_odom_cam: np.ndarray
    intrinsics: tuple[float, float, float, float]
    stamp_ns: int


def make_keyframe(
    cost_render: np.ndarray, T_odom_cam: np.ndarray, intrinsics, stamp_ns: int, device: torch.device,
    support: np.ndarray | None = None,
) -> Keyframe:
    """A keyframe from a render-resolution cost image [h, w] (NaN unknown), the camera pose and the
    LiDAR support mask [h, w] bool (None: no pixel supported)."""
    valid = np.isfinite(cost_render)
    support = np.zeros_like(valid) if support is None else np.asarray(support, dtype=bool)
    if support.shape != valid.shape:
        raise ValueError(f"support shape {support.shape} does not match the cost image {valid.shape}")
    target = np.where(valid, np.clip(cost_render, 0.0, 1.0), 0.0).astype(np.float32)
    T_cam_odom = np.linalg.inv(np.asarray(T_odom_cam, dtype=np.float64))
    return Keyframe(
        torch.from_numpy(target).to(device),
        torch.from_numpy(valid).to(device),
        torch.from_numpy(support.copy()).to(device),
        torch.from_numpy(T_cam_odom.astype(np.float32)).to(device),
        np.asarray(T_odom_cam, dtype=np.float64).copy(),
        tuple(float(v) for v in intrinsics),
        int(stamp_ns),
    )


def moved_enough(T_a: np.ndarray, T_b: np.ndarray, translation: float, rotation_deg: float) -> bool:
    """Whether two camera poses [4, 4] differ by more than ``translation`` (m) or ``rotation_deg``."""
    dt = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    R = T_a[:3, :3].T @ T_b[:3, :3]
    angle = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))
    return dt > translation or angle > rotation_deg


def lidar_support(points_cam: np.ndarray, intrinsics, width: int, height: int, near: float) -> np.ndarray:
    """[height, width] bool: render pixels (undistorted pinhole ``intrinsics``) hit by a point of
    ``points_cam`` [N, 3] (camera optical frame) at least ``near`` in front of the camera."""
    fx, fy, cx, cy = intrinsics
    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    p = p[p[:, 2] > near]
    u = np.rint(fx * p[:, 0] / p[:, 2] + cx)
    v = np.rint(fy * p[:, 1] / p[:, 2] + cy)
    ok = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    out = np.zeros((height, width), dtype=bool)
    out[v[ok].astype(np.int64), u[ok].astype(np.int64)] = True
    return out
