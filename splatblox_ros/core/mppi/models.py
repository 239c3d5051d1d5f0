"""Motion models: velocity/acceleration constraints and integration of control sequences.

Layout: control and state arrays are time-major, ``[T, B]`` per channel (``T`` steps, ``B``
rollouts), stacked as ``v: [3, T, B]`` float32 for (vx, vy, wz) in the robot's body frame
[m/s, m/s, rad/s]. Integrated poses are in the costmap frame (``odom``).
"""

from __future__ import annotations

import numpy as np

from splatblox_ros.core.robot import Limits


def _cumsum_steps(a: np.ndarray) -> np.ndarray:
    """``np.cumsum(a, axis=0, out=a)`` for ``a: [T, B]``, in place: for many rollouts one vectorised
    add per step (the same sequential float sums, ~6x faster than numpy's strided accumulate along
    axis 0 at B = 2000); for a few (the optimal path, B = 1) numpy's own, which has no per-step call."""
    if a.shape[1] < 128:
        return np.cumsum(a, axis=0, out=a)
    for t in range(1, a.shape[0]):
        np.add(a[t - 1], a[t], out=a[t])
    return a


class MotionModel:
    """Base: body-frame velocity commands (vx, vy, wz) with box velocity limits and symmetric
    acceleration limits from the robot preset."""

    name = "base"
    holonomic = True

    def __init__(self, limits: Limits) -> None:
        vy = limits.vy_max if self.holonomic else 0.0
        self.v_min = np.array([limits.vx_min, -vy, -limits.wz_max], dtype=np.float32)  # [3]
        self.v_max = np.array([limits.vx_max, vy, limits.wz_max], dtype=np.float32)  # [3]
        ay = limits.ay_max if self.holonomic else 0.0
        self.a_max = np.array([limits.ax_max, ay, limits.az_max], dtype=np.float32)  # [3] per second

    def clip_velocity(self, v: np.ndarray) -> np.ndarray:
        """Clip velocities ``v: [3, ...]`` to the box limits (in place when float32) and return it."""
        shape = (3,) + (1,) * (v.ndim - 1)
        np.clip(v, self.v_min.reshape(shape), self.v_max.reshape(shape), out=v)
        return v

    def constrain(self, v: np.ndarray, v0: np.ndarray, dt: float) -> np.ndarray:
        """Make control sequences feasible, in place.

        Args:
            v: [3, T, B] float32 sampled velocities; clipped to the velocity box, then each step is
               limited to ``a_max * dt`` from the previous one, starting from ``v0``.
            v0: [3] current body velocity (clipped to the box first).
            dt: [s] step.
        Returns:
            ``v`` (the same array). A convex combination of sequences constrained this way from the
            same ``v0`` satisfies the same constraints, so the MPPI mean stays feasible.
        """
        T, B = v.shape[1], v.shape[2]
        # Worked on a time-major copy [T, 3, B]: each step's [3, B] block is contiguous there, and
        # the ufuncs on it are ~4x faster than on the strided v[:, t] (no broadcasting either).
        self.clip_velocity(v)  # in place on v: clipping into the transposed copy broadcasts ~8x slower
        w = np.empty((T, 3, B), v.dtype)
        np.copyto(w, v.transpose(1, 0, 2))
        prev = np.empty((3, B), np.float32)
        prev[:] = np.clip(np.asarray(v0, np.float32), self.v_min, self.v_max)[:, None]
        step = np.empty((3, B), np.float32)
        step[:] = (self.a_max * dt).astype(np.float32)[:, None]
        lo = np.empty((3, B), np.float32)
        hi = np.empty_like(lo)
        for t in range(T):  # sequential in time, vectorised over rollouts
            np.subtract(prev, step, out=lo)
            np.add(prev, step, out=hi)
            wt = w[t]
            np.maximum(wt, lo, out=wt)  # np.clip's result (lo <= hi), without its per-call Python overhead
            np.minimum(wt, hi, out=wt)
            prev = wt
        np.copyto(v, w.transpose(1, 0, 2))
        return v

    def integrate(self, x0: float, y0: float, yaw0: float, v: np.ndarray, dt: float):
        """Integrate body velocities ``v: [3, T, B]`` from the pose (x0, y0, yaw0).

        Returns (x, y, yaw), each [T, B] float32: the pose after each step (step t moves with the
        heading reached after step t-1).
        """
        vx, vy, wz = v[0], v[1], v[2]
        yaw = _cumsum_steps(wz.astype(np.float32))  # np.cumsum(wz, axis=0, dtype=np.float32)
        yaw *= np.float32(dt)
        yaw += np.float32(yaw0)
        yaw_prev = np.empty_like(yaw)
        yaw_prev[0] = yaw0
        yaw_prev[1:] = yaw[:-1]
        c = np.cos(yaw_prev)
        s = np.sin(yaw_prev)
        dx = vx * c
        dy = vx * s
        if self.holonomic:
            tmp = vy * s
            dx -= tmp
            dy += np.multiply(vy, c, out=tmp)
        x = _cumsum_steps(dx)
        x *= np.float32(dt)
        x += np.float32(x0)
        y = _cumsum_steps(dy)
        y *= np.float32(dt)
        y += np.float32(y0)
        return x, y, yaw

    def step(self, pose: np.ndarray, cmd: np.ndarray, dt: float) -> np.ndarray:
        """One kinematic step of pose (x, y, yaw) under body velocity ``cmd`` (vx, vy, wz) [3]."""
        x, y, yaw = (float(p) for p in pose)
        vx, vy, wz = (float(c) for c in cmd)
        if not self.holonomic:
            vy = 0.0
        c, s = np.cos(yaw), np.sin(yaw)
        return np.array([x + (vx * c - vy * s) * dt, y + (vx * s + vy * c) * dt, yaw + wz * dt])


class DiffDrive(MotionModel):
    """Differential drive (Jackal): vx and wz; vy is always 0."""

    name = "diff_drive"
    holonomic = False


class Omni(MotionModel):
    """Omnidirectional (Ghost quadruped's velocity interface): vx, vy, wz."""

    name = "omni"
    holonomic = True


MODELS = {DiffDrive.name: DiffDrive, Omni.name: Omni}


def make_motion_model(name: str, limits: Limits) -> MotionModel:
    """Motion model by name (``diff_drive`` | ``omni``)."""
    try:
        return MODELS[name](limits)
    except KeyError:
        raise ValueError(f"motion_model must be one of {sorted(MODELS)}, got {name!r}") from None
