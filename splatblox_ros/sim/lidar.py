"""Ouster OS1-32 LiDAR model: 32 beams over the vertical field of view, ``columns`` azimuth steps,
range limits and noise, output in the OS1 point layout, organized ``[beams, columns]``.

Frame ``os_sensor`` (= ``lidar_link``): x forward, y left, z up. Ring 0 is the top beam (as on
Ouster sensors); column ``j`` looks at azimuth ``pi - 2*pi*j/columns`` (column 0 at the back,
sweeping clockwise seen from above). A ray without a return has x = y = z = 0, range 0 (the
driver's convention). The simulated scan is instantaneous (captured at the header stamp), so the
per-point time ``t`` is 0 for every point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.sim.raycast import RayBundle

#: The Ouster OS1 point layout, identical to ``convert.pointcloud.OS1_DTYPE`` (kept here because
#: the simulator core must not import the ROS-side conversions; a test checks they agree).
OS1_DTYPE = np.dtype(
    {
        "names": ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "ambient", "range"],
        "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2", "<u2", "<u2", "<u4"],
        "offsets": [0, 4, 8, 16, 20, 24, 26, 28, 32],
        "itemsize": 48,
    }
)


@dataclass(frozen=True)
class LidarConfig:
    """Attributes:
    beams: number of beams (rings), 32 for an OS1-32.
    columns: azimuth steps per revolution (OS1 modes: 512, 1024, 2048).
    vfov_deg: [deg] total vertical field of view, beams spread uniformly, centred on the horizon.
    rate_hz: [Hz] rotation rate.
    min_range: [m] returns nearer than this are dropped.
    max_range: [m] returns farther than this are dropped.
    range_noise: [m] standard deviation of the Gaussian range noise.
    dropout: probability in [0, 1) that a return is lost.
    """

    beams: int = 32
    columns: int = 1024
    vfov_deg: float = 45.0
    rate_hz: float = 10.0
    min_range: float = 0.3
    max_range: float = 60.0
    range_noise: float = 0.02
    dropout: float = 0.002

    def __post_init__(self) -> None:
        if not 2 <= self.beams <= 256 or self.beams % 2:
            raise ValueError(f"beams must be an even number in [2, 256], got {self.beams}")
        if self.columns not in (256, 512, 1024, 2048):
            raise ValueError(f"columns must be one of 256, 512, 1024, 2048, got {self.columns}")
        if not 1.0 <= self.vfov_deg <= 180.0:
            raise ValueError(f"vfov_deg must be in [1, 180] deg, got {self.vfov_deg}")
        if not 0.1 <= self.rate_hz <= 50.0:
            raise ValueError(f"rate_hz must be in [0.1, 50] Hz, got {self.rate_hz}")
        if not 0.0 <= self.min_range < self.max_range:
            raise ValueError(f"min_range must be in [0, max_range={self.max_range}) m, got {self.min_range}")
        if not self.max_range <= 500.0:
            raise ValueError(f"max_range must be in (min_range, 500] m, got {self.max_range}")
        if not 0.0 <= self.range_noise <= 1.0:
            raise ValueError(f"range_noise must be in [0, 1] m, got {self.range_noise}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")

    @classmethod
    def from_robot(cls, lidar: dict, **overrides) -> LidarConfig:
        """From a robot preset's ``lidar`` section (beams, columns, vfov_deg, rate_hz, ranges)."""
        keys = ("beams", "columns", "vfov_deg", "rate_hz", "min_range", "max_range")
        kw = {k: type(getattr(cls, k))(lidar[k]) for k in keys if k in lidar}
        kw.update(overrides)
        return cls(**kw)

    def elevations(self) -> np.ndarray:
        """[beams] beam elevations [rad], ring 0 (top) first."""
        half = np.radians(self.vfov_deg) / 2
        return np.linspace(half, -half, self.beams)

    def azimuths(self) -> np.ndarray:
        """[columns] column azimuths [rad]."""
        return np.pi - 2 * np.pi * np.arange(self.columns) / self.columns

    def ray_grid(self) -> np.ndarray:
        """Unit ray directions [beams, columns, 3] in the sensor frame."""
        el = self.elevations()[:, None]
        az = self.azimuths()[None, :]
        return np.stack(np.broadcast_arrays(np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), -1)

    def bundle(self) -> RayBundle:
        th = 4 if self.beams % 4 == 0 else 2
        return RayBundle.from_grid(self.ray_grid(), (th, 16))


def make_scan(cfg: LidarConfig, ranges: np.ndarray, dirs_sensor: np.ndarray, reflectivity: np.ndarray,
              ambient: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Build an organized OS1 scan [beams, columns] (``OS1_DTYPE``).

    Args:
        ranges: [beams, columns] float [m] true ranges (inf = no return).
        dirs_sensor: [beams, columns, 3] unit directions, sensor frame.
        reflectivity: [beams, columns] surface reflectivity 0..255.
        ambient: [beams, columns] ambient light level 0..~1.
        rng: noise source (range noise, dropouts, photon noise).
    """
    shape = ranges.shape
    r = ranges + rng.normal(0.0, cfg.range_noise, shape) if cfg.range_noise > 0 else ranges.copy()
    valid = np.isfinite(ranges) & (r >= cfg.min_range) & (r <= cfg.max_range)
    if cfg.dropout > 0:
        valid &= rng.random(shape) >= cfg.dropout
    r = np.where(valid, r, 0.0)
    out = np.zeros(shape, OS1_DTYPE)
    xyz = (dirs_sensor * r[..., None]).astype(np.float32)
    out["x"], out["y"], out["z"] = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    refl = np.where(valid, reflectivity, 0.0)
    # signal falls with range (1/r^2 beyond a few metres), with photon noise
    signal = refl * 40.0 / np.maximum(r, 2.0) ** 2 * 25.0
    signal = np.where(valid, signal * (1.0 + 0.05 * rng.standard_normal(shape)), 0.0)
    out["intensity"] = np.clip(signal, 0, 65535).astype(np.float32)
    out["reflectivity"] = np.clip(refl, 0, 255).astype(np.uint16)
    out["ring"] = np.broadcast_to(np.arange(shape[0], dtype=np.uint16)[:, None], shape)
    out["ambient"] = np.clip(ambient * 600.0 + rng.normal(0, 8.0, shape), 0, 65535).astype(np.uint16)
    out["range"] = np.rint(r * 1000.0).astype(np.uint32)
    out["t"] = 0
    return out
