"""The MPPI optimizer (Williams et al.; structured as Nav2's ``mppi::Optimizer``).

Each iteration: sample ``batch_size`` noised control sequences around the previous solution,
make them feasible with the motion model, roll them out, score them with the critics plus the
control-cost term, and replace the solution by their softmax-weighted mean. Between control
cycles the solution is shifted by the elapsed time. Everything is vectorised over rollouts; the
only Python loops are over critics and (inside the motion model) over time steps.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.mppi.config import MppiConfig
from splatblox_ros.core.mppi.costmap_view import CostmapView
from splatblox_ros.core.mppi.critics import Critic, CriticData
from splatblox_ros.core.mppi.models import MotionModel
from splatblox_ros.core.mppi.path import PathView


@dataclass
class OptimizerResult:
    """Outcome of one control cycle.

    Attributes:
        cmd: [3] (vx, vy, wz) to send now [m/s, m/s, rad/s].
        sequence: [3, T] the optimal control sequence.
        x, y, yaw: [T, B] the last iteration's rollouts (costmap frame).
        costs: [B] their total costs; weights: [B] their softmax weights.
        all_collide: every rollout of the last iteration collides.
        critic_ms: [ms] time per critic, last iteration.
        total_ms: [ms] whole cycle.
    """

    cmd: np.ndarray
    sequence: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    costs: np.ndarray
    weights: np.ndarray
    all_collide: bool
    critic_ms: dict
    total_ms: float

    def rollout_sample(self, k: int) -> np.ndarray | None:
        """[k, T, 2] (x, y) of ``k`` candidate rollouts spread evenly over the batch (all of them
        when ``k`` exceeds it), or None for ``k`` = 0."""
        k = min(k, self.x.shape[1])
        if not k:
            return None
        idx = np.linspace(0, self.x.shape[1] - 1, k).astype(int)
        return np.stack([self.x[:, idx].T, self.y[:, idx].T], axis=2)

    def optimal_path(self, model: MotionModel, pose, dt: float) -> np.ndarray:
        """[T, 3] (x, y, yaw) of the optimal sequence rolled out from ``pose``."""
        x, y, yaw = model.integrate(pose[0], pose[1], pose[2], self.sequence[:, :, None].astype(np.float32), dt)
        return np.stack([x[:, 0], y[:, 0], yaw[:, 0]], axis=1)


class Optimizer:
    """Holds the control sequence between cycles; ``optimize`` runs one control cycle."""

    def __init__(self, cfg: MppiConfig, model: MotionModel, critics: list[Critic]) -> None:
        self.cfg = cfg
        self.model = model
        self.critics = critics
        self.T, self.B = cfg.time_steps, cfg.batch_size
        self.dt = cfg.model_dt
        std = np.array([cfg.vx_std, cfg.vy_std if model.holonomic else 0.0, cfg.wz_std], np.float32)
        self.std = std
        inv_var = np.where(std > 0, 1.0 / np.maximum(std, 1e-9) ** 2, 0.0).astype(np.float32)
        self._inv_var = inv_var
        self.rng = np.random.default_rng(cfg.seed)
        self.sequence = np.zeros((3, self.T), np.float32)
        self._noise = None if cfg.regenerate_noises else self._draw_noise()

    def _draw_noise(self) -> np.ndarray:
        """[3, T, B] float32 N(0, std^2); rollout 0 is noise-free (the previous solution kept as a
        candidate) and rollout 1 is replaced by a full stop in ``optimize``."""
        n = self.rng.standard_normal((3, self.T, self.B), dtype=np.float32)
        n *= self.std[:, None, None]
        n[:, :, 0] = 0.0
        return n

    def reset(self) -> None:
        """Forget the solution (new goal, after a recovery)."""
        self.sequence[:] = 0.0

    def shift(self, steps: int) -> None:
        """Advance the solution by ``steps`` model steps (the last control is repeated)."""
        steps = int(np.clip(steps, 0, self.T - 1))
        if steps:
            self.sequence[:, :-steps] = self.sequence[:, steps:].copy()
            self.sequence[:, -steps:] = self.sequence[:, -steps - 1 : -steps]

    def optimize(
        self,
        pose: np.ndarray,
        velocity: np.ndarray,
        costmap: CostmapView,
        path: PathView | None,
        goal: tuple[float, float, float],
        goal_is_final: bool,
        dist_to_goal: float,
        goal_tolerance: float = 0.25,
    ) -> OptimizerResult:
        """One control cycle (``iteration_count`` iterations) from ``pose`` (x, y, yaw) and body
        ``velocity`` (vx, vy, wz); returns the command and the last rollouts."""
        t0 = time.perf_counter()
        T, B = self.T, self.B
        for _ in range(self.cfg.iteration_count):
            noise = self._draw_noise() if self._noise is None else self._noise
            v = noise + self.sequence[:, :, None]  # [3, T, B]
            if B > 1:
                v[:, :, 1] = 0.0  # a stopping candidate
            self.model.constrain(v, velocity, self.dt)
            x, y, yaw = self.model.integrate(pose[0], pose[1], pose[2], v, self.dt)
            data = CriticData(x, y, yaw, v, self.dt, (float(pose[0]), float(pose[1]), float(pose[2])), goal,
                              goal_is_final, dist_to_goal, costmap, path, self.model, goal_tolerance)
            costs = np.zeros(B, np.float32)
            critic_ms = {}
            for critic in self.critics:  # a handful of critics, each vectorised
                tc = time.perf_counter()
                c = critic.score(data)
                if c is not None:
                    costs += c
                critic_ms[critic.name] = (time.perf_counter() - tc) * 1e3
            # Control cost gamma * sum_t u_t^T Sigma^-1 eps_t; the part that does not depend on the
            # rollout cancels in the softmax, so only u^T Sigma^-1 v is needed (one mat-vec).
            if self.cfg.gamma > 0:
                u = (self.sequence * self._inv_var[:, None]).reshape(-1)  # [3T]
                costs += np.float32(self.cfg.gamma) * (u @ v.reshape(3 * T, B))
            shifted = costs - costs.min()
            w = np.exp(-shifted / np.float32(self.cfg.temperature))
            w /= w.sum()
            self.sequence = (v.reshape(3 * T, B) @ w).reshape(3, T).astype(np.float32)
        collided = data._cache.get("collided")
        all_collide = bool(collided.all()) if collided is not None else False
        return OptimizerResult(self.sequence[:, 0].copy(), self.sequence.copy(), x, y, yaw, costs, w, all_collide,
                               critic_ms, (time.perf_counter() - t0) * 1e3)
