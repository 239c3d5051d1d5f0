"""LIO-SAM-style odometry: the pose of the robot in ``odom`` at the LiDAR rate, with optional
drift (accumulating with the motion) and white noise (per sample, not accumulating).

Drift has two parts: a per-run bias (a scale error of the travelled distance and a heading error
per metre, drawn once from ``seed``: the systematic drift that makes LiDAR odometry's error grow
with the distance, about 0.5-1 % of it outdoors) and a random walk (errors per step with a std that
grows with the square root of the step's length).

``odom`` coincides with the simulator's world frame at start-up; with every noise term at zero the
published pose is the true pose exactly. The true pose is kept separately for evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.transforms import invert, make_transform, rot_z


@dataclass(frozen=True)
class OdometryConfig:
    """Attributes:
    drift_xy: [m/m] std of the translation error accumulated per metre travelled (e.g. 0.01 = 1 %).
    drift_yaw: [rad/m] std of the heading error accumulated per metre travelled.
    noise_xy: [m] std of the white position noise on each published pose.
    noise_yaw: [rad] std of the white heading noise on each published pose.
    scale_std: [1] std of the per-run scale error of the travelled distance (0.005 = 0.5 %).
    yaw_bias_std: [rad/m] std of the per-run heading error accumulated per metre travelled.
    """

    drift_xy: float = 0.0
    drift_yaw: float = 0.0
    noise_xy: float = 0.0
    noise_yaw: float = 0.0
    scale_std: float = 0.0
    yaw_bias_std: float = 0.0

    def __post_init__(self) -> None:
        for name, hi in (("drift_xy", 0.2), ("drift_yaw", 0.2), ("noise_xy", 0.5), ("noise_yaw", 0.2), ("scale_std", 0.2),
                         ("yaw_bias_std", 0.1)):
            v = getattr(self, name)
            if not 0.0 <= v <= hi:
                raise ValueError(f"{name} must be in [0, {hi}], got {v}")

    @property
    def exact(self) -> bool:
        return (self.drift_xy == 0 and self.drift_yaw == 0 and self.noise_xy == 0 and self.noise_yaw == 0
                and self.scale_std == 0 and self.yaw_bias_std == 0)


class OdometryModel:
    """Turns true poses into odometry estimates (deterministic from ``seed``)."""

    def __init__(self, cfg: OdometryConfig | None = None, seed: int = 0) -> None:
        self.cfg = OdometryConfig() if cfg is None else cfg
        self._rng = np.random.default_rng([int(seed), 7])
        bias = np.random.default_rng([int(seed), 8]).standard_normal(2)  # its own stream: the per-run bias
        self.scale_error = float(self.cfg.scale_std * bias[0])  # [1]
        self.yaw_bias = float(self.cfg.yaw_bias_std * bias[1])  # [rad/m]
        self._T_true_prev: np.ndarray | None = None
        self._T_est: np.ndarray | None = None

    def update(self, T_odom_base_true: np.ndarray) -> np.ndarray:
        """The odometry estimate ``T_odom_base`` (4x4) for the next true pose."""
        T = np.asarray(T_odom_base_true, np.float64)
        if self.cfg.exact:
            return T.copy()
        if self._T_est is None:
            self._T_est = T.copy()
        else:
            dT = invert(self._T_true_prev) @ T  # true motion in the previous body frame
            dist = float(np.linalg.norm(dT[:2, 3]))
            sq = np.sqrt(dist)
            biased = dT.copy()
            biased[:2, 3] *= 1.0 + self.scale_error
            err = make_transform(rot_z(self.yaw_bias * dist + self._rng.normal(0, self.cfg.drift_yaw * sq)),
                                 (*self._rng.normal(0, self.cfg.drift_xy * sq, 2), 0.0))
            self._T_est = self._T_est @ biased @ err
        self._T_true_prev = T
        noise = make_transform(rot_z(self._rng.normal(0, self.cfg.noise_yaw)), (*self._rng.normal(0, self.cfg.noise_xy, 2), 0.0))
        return self._T_est @ noise
