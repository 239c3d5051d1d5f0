"""Pinhole camera model with plumb_bob / rational_polynomial distortion (OpenCV/ROS convention).

Points are in the camera optical frame (x right, y down, z forward, metres); pixels are
``(u, v)`` with ``u`` along columns, the centre of the top-left pixel at (0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from splatblox_ros.core.checks import check_choice, check_range

DISTORTION_MODELS = ("none", "plumb_bob", "rational_polynomial", "equidistant")


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of one camera.

    Attributes:
        width, height: image size [px].
        K: [3, 3] intrinsic matrix.
        D: distortion coefficients: plumb_bob ``[k1, k2, p1, p2, k3]``, rational_polynomial
            ``[k1, k2, p1, p2, k3, k4, k5, k6]``, equidistant ``[k1, k2, k3, k4]``.
        distortion_model: one of ``DISTORTION_MODELS``.
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))
    distortion_model: str = "plumb_bob"

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        D = np.asarray(self.D, dtype=np.float64).ravel()
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "D", D)
        check_range("width", self.width, 0, lo_open=True, unit="px", hint="camera size")
        check_range("height", self.height, 0, lo_open=True, unit="px", hint="camera size")
        check_range("fx", K[0, 0], 0, lo_open=True, unit="px", hint="focal length, K[0, 0]")
        check_range("fy", K[1, 1], 0, lo_open=True, unit="px", hint="focal length, K[1, 1]")
        check_choice("distortion_model", self.distortion_model, DISTORTION_MODELS)
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(D))):
            raise ValueError(f"camera K and D must be finite, got K {K.ravel().tolist()}, D {D.tolist()}")

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, D=(0.0, 0.0, 0.0, 0.0, 0.0)) -> CameraModel:
        """A camera with square pixels, principal point at the centre, horizontal FOV in degrees."""
        fx = (width / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
        K = np.array([[fx, 0, (width - 1) / 2.0], [0, fx, (height - 1) / 2.0], [0, 0, 1]])
        return cls(width, height, K, np.asarray(D, dtype=np.float64), "plumb_bob")

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def has_distortion(self) -> bool:
        return self.distortion_model != "none" and bool(np.any(self.D != 0))

    def scaled(self, width: int, height: int) -> CameraModel:
        """The same camera at another resolution (e.g. the render resolution)."""
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0, 0] *= sx
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 1] *= sy
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return CameraModel(width, height, K, self.D.copy(), self.distortion_model)

    # ------------------------------------------------------------ distortion
    def distort(self, xn: np.ndarray, yn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply the distortion to normalised coordinates (x/z, y/z)."""
        if not self.has_distortion:
            return xn, yn
        d = np.zeros(8)
        d[: min(8, self.D.size)] = self.D[:8]
        if self.distortion_model == "equidistant":
            r = np.sqrt(xn * xn + yn * yn)
            th = np.arctan(r)
            th2 = th * th
            thd = th * (1 + d[0] * th2 + d[1] * th2**2 + d[2] * th2**3 + d[3] * th2**4)
            s = np.where(r > 1e-12, thd / np.maximum(r, 1e-12), 1.0)
            return xn * s, yn * s
        k1, k2, p1, p2, k3, k4, k5, k6 = d
        r2 = xn * xn + yn * yn
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
        yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
        return xd, yd

    def undistort_normalized(self, xd: np.ndarray, yd: np.ndarray, iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
        """Invert ``distort`` iteratively (OpenCV's scheme: divide out the radial factor)."""
        if not self.has_distortion:
            return xd, yd
        if self.distortion_model == "equidistant":
            x, y = xd.copy(), yd.copy()
            return self._newton(xd, yd, x, y, steps=12)
        d = np.zeros(8)
        d[: min(8, self.D.size)] = self.D[:8]
        k1, k2, p1, p2, k3, k4, k5, k6 = d
        x, y = xd.copy(), yd.copy()
        for _ in range(iterations):
            r2 = x * x + y * y
            icdist = (1 + r2 * (k4 + r2 * (k5 + r2 * k6))) / (1 + r2 * (k1 + r2 * (k2 + r2 * k3)))
            dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
            dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
            x = (xd - dx) * icdist
            y = (yd - dy) * icdist
        return self._newton(xd, yd, x, y)

    def _newton(self, xd, yd, x, y, steps: int = 6, eps: float = 1e-7):
        """Polish an inverse of ``distort`` with Newton steps (numerical 2x2 Jacobian), where the
        fixed-point scheme converges slowly (strong barrel distortion near the corners)."""
        for _ in range(steps):
            fx, fy = self.distort(x, y)
            ex, ey = fx - xd, fy - yd
            ax, ay = self.distort(x + eps, y)
            bx, by = self.distort(x, y + eps)
            j11, j21 = (ax - fx) / eps, (ay - fy) / eps
            j12, j22 = (bx - fx) / eps, (by - fy) / eps
            det = j11 * j22 - j12 * j21
            ok = np.abs(det) > 1e-12
            det = np.where(ok, det, 1.0)
            x = x - np.where(ok, (j22 * ex - j12 * ey) / det, 0.0)
            y = y - np.where(ok, (-j21 * ex + j11 * ey) / det, 0.0)
        return x, y

    # ------------------------------------------------------------ projection
    def project(self, points_cam: np.ndarray, min_depth: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
        """Project points [N, 3] (optical frame) to pixels.

        Returns ``uv`` [N, 2] float64 and ``valid`` [N] bool: in front (z > min_depth) and inside
        the image. Points behind the camera get NaN pixels.
        """
        p = np.asarray(points_cam, dtype=np.float64)
        z = p[:, 2]
        front = z > min_depth
        zs = np.where(front, z, np.nan)
        xn, yn = p[:, 0] / zs, p[:, 1] / zs
        if self.has_distortion:
            # Far outside the FOV the polynomial folds back into the image: reject those points.
            r2 = xn * xn + yn * yn
            front &= r2 < self.max_normalized_radius2()
            xn, yn = self.distort(xn, yn)
        u = self.K[0, 0] * xn + self.K[0, 1] * yn + self.K[0, 2]
        v = self.K[1, 1] * yn + self.K[1, 2]
        uv = np.stack([u, v], axis=1)
        valid = front & self.in_image(uv)
        return uv, valid

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Pixels [N, 2] whose nearest pixel centre lies inside the image."""
        u, v = uv[:, 0], uv[:, 1]
        with np.errstate(invalid="ignore"):
            return (u >= -0.5) & (u < self.width - 0.5) & (v >= -0.5) & (v < self.height - 0.5)

    def max_normalized_radius2(self) -> float:
        """Squared normalised radius beyond which the distortion stops being monotonic."""
        r2 = np.linspace(1e-6, 16.0, 4000)
        r = np.sqrt(r2)
        rd, _ = self.distort(r, np.zeros_like(r))
        bad = np.nonzero(np.diff(rd) <= 0)[0]
        return float(r2[bad[0]]) if bad.size else float(r2[-1])

    def unproject(self, uv: np.ndarray) -> np.ndarray:
        """Unit-depth rays [N, 3] (z = 1) of pixels [N, 2], undistorted."""
        uv = np.asarray(uv, dtype=np.float64)
        yd = (uv[:, 1] - self.K[1, 2]) / self.K[1, 1]
        xd = (uv[:, 0] - self.K[0, 2] - self.K[0, 1] * yd) / self.K[0, 0]
        x, y = self.undistort_normalized(xd, yd)
        return np.stack([x, y, np.ones_like(x)], axis=1)

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Pixels [N, 2] of a distorted image mapped to the ideal pinhole with the same K."""
        rays = self.unproject(uv)
        return np.stack(
            [self.K[0, 0] * rays[:, 0] + self.K[0, 1] * rays[:, 1] + self.K[0, 2], self.K[1, 1] * rays[:, 1] + self.K[1, 2]],
            axis=1,
        )

    def pixel_rays(self) -> np.ndarray:
        """Unit-depth rays [H, W, 3] of every pixel centre, undistorted."""
        v, u = np.mgrid[0 : self.height, 0 : self.width]
        uv = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
        return self.unproject(uv).reshape(self.height, self.width, 3)


def camera_from_projection(P: np.ndarray, width: int, height: int) -> tuple[CameraModel, np.ndarray]:
    """A rectified camera from a 3x4 projection matrix (KITTI's P2, ROS's P).

    Returns the camera and ``T_cam_rect``: the translation that P folds in (stereo baseline), so
    a point ``X`` in the rectified reference frame projects as ``camera.project(T_cam_rect @ X)``.
    """
    P = np.asarray(P, dtype=np.float64).reshape(3, 4)
    K = P[:, :3]
    t = np.linalg.solve(K, P[:, 3])
    T = np.eye(4)
    T[:3, 3] = t
    return CameraModel(width, height, K, np.zeros(5), "none"), T
