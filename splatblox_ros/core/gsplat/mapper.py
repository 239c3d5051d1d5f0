"""GaussianMapper: the one object of the Gaussian splat core (spawn, optimise, sample), ROS-free.

Frames: every pose and point is in ``odom`` (the fixed frame); cameras use the optical frame
(x right, y down, z forward). Time is int nanoseconds.

Typical use (the gsplat mapper node does exactly this)::

    mapper = GaussianMapper(GSplatConfig())
    stats = mapper.integrate(points_odom, stamp_ns, cost_image, camera, T_odom_cam)
    mapper.optimise(budget_s=0.2)
    xyz, cost, opacity = mapper.sample_points(sample_fraction=1.0)
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.transforms import apply, invert

from .config import GSplatConfig
from .gaussians import GaussianMap
from .geometry import quat_to_rotmat
from .keyframes import CostImageResampler, Keyframe, make_keyframe, moved_enough, render_intrinsics
from .loss import cost_loss
from .rasterize import RasterSettings, RenderOutput, rasterize
from .spawn import lookup, pca_gaussians, voxel_stats


@dataclass(frozen=True)
class IntegrateStats:
    """What one ``integrate`` call did (counts, and its wall time in ms)."""

    n_points: int  # finite input points
    n_in_image: int  # points in front of the camera and inside the image
    n_with_cost: int  # of those, points whose pixel has a finite cost
    n_spawned: int  # new Gaussians
    n_updated: int  # existing Gaussians whose cost and count were updated
    n_evicted: int  # Gaussians removed to respect max_gaussians
    n_gaussians: int  # Gaussians in the map afterwards
    keyframe_added: bool
    n_keyframes: int
    time_ms: float


@dataclass(frozen=True)
class OptimiseStats:
    """What one ``optimise`` call did."""

    iterations: int
    loss_first: float  # mean loss of the first iteration's keyframes (NaN if none ran)
    loss_last: float  # mean loss of the last iteration's keyframes (NaN if none ran)
    n_updated: int  # distinct Gaussians that received an Adam step
    time_ms: float

    def __int__(self) -> int:
        """``int(stats)`` is the number of iterations run."""
        return self.iterations


class GaussianMapper:
    """A traversability-cost Gaussian map built online from LiDAR scans and segmentation cost images.

    The map holds at most ``cfg.max_gaussians`` Gaussians (mean, scale, rotation, opacity, cost in
    [0, 1]) in the odom frame. ``integrate`` spawns Gaussians from a scan and updates the ones it
    re-observes, and keeps a bounded set of keyframes; ``optimise`` runs the paper's L1 + (1 - SSIM)
    objective on keyframes within a time budget; ``sample_points`` turns the map into points.
    """

    def __init__(self, cfg: GSplatConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else GSplatConfig()
        if self.cfg.num_threads > 0:
            torch.set_num_threads(self.cfg.num_threads)
        self.device = torch.device(self.cfg.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError(f"device is '{self.cfg.device}' but CUDA is not available")
        self.map = GaussianMap(self.device)
        self.keyframes: list[Keyframe] = []
        self.raster = RasterSettings.from_config(self.cfg)
        self._resampler = CostImageResampler(self.cfg.render_width, self.cfg.render_height)
        self._rng = np.random.default_rng(self.cfg.seed)
        self._gen = torch.Generator(device=self.device)
        self._gen.manual_seed(self.cfg.seed)
        self._iteration_s: float | None = None  # running estimate of one optimisation iteration

    def __len__(self) -> int:
        return len(self.map)

    @property
    def num_gaussians(self) -> int:
        return len(self.map)

    # ================================================================== integrate
    def integrate(
        self,
        points_odom: np.ndarray,  # [N, 3] float, odom frame (m): the LiDAR scan, transformed with the pose at its stamp
        stamp_ns: int,  # camera stamp (ns)
        cost_image: np.ndarray,  # [H, W] float32 cost in [0, 1] at the camera resolution, NaN = unknown
        camera: CameraModel,  # intrinsics of the cost image (with its distortion)
        T_odom_cam: np.ndarray,  # [4, 4] camera optical frame -> odom, at the camera stamp
    ) -> IntegrateStats:
        """Spawn Gaussians from one scan + cost image, update re-observed ones, add a keyframe if the camera moved.

        Points are projected into the camera (with its distortion); those in front, inside the
        image and on a pixel with a finite cost are hashed into voxels of ``spawn_resolution``.
        A voxel without a Gaussian spawns one at the centroid of the voxel's points, with a PCA
        covariance of its 3x3x3 neighbourhood (all finite points of the scan) and an opacity
        weighted by its cost; a voxel with one updates its cost (running mean) and count.

        Raises ``ValueError`` on malformed input (wrong shapes, non-finite pose).
        """
        t0 = time.perf_counter()
        cfg = self.cfg
        pts = np.asarray(points_odom, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points_odom must be [N, 3], got shape {pts.shape}")
        T_odom_cam = np.asarray(T_odom_cam, dtype=np.float64)
        if T_odom_cam.shape != (4, 4) or not np.all(np.isfinite(T_odom_cam)):
            raise ValueError("T_odom_cam must be a finite [4, 4] transform")
        cost_image = np.asarray(cost_image, dtype=np.float32)
        if cost_image.shape != (camera.height, camera.width):
            raise ValueError(f"cost_image shape {cost_image.shape} does not match the camera ({camera.height}, {camera.width})")
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        T_cam_odom = invert(T_odom_cam)
        intr = render_intrinsics(camera, cfg.render_width, cfg.render_height)

        uv, in_image = camera.project(apply(T_cam_odom, pts))
        uv = np.where(in_image[:, None], uv, 0.0)
        ui = np.clip(np.rint(uv[:, 0]), 0, camera.width - 1).astype(np.int64)
        vi = np.clip(np.rint(uv[:, 1]), 0, camera.height - 1).astype(np.int64)
        point_cost = cost_image[vi, ui]
        with_cost = in_image & np.isfinite(point_cost)

        n_spawned = n_updated = n_evicted = 0
        if with_cost.any():
            n_spawned, n_updated, n_evicted = self._spawn(pts, point_cost, with_cost, int(stamp_ns), T_cam_odom, intr)

        keyframe_added = False
        cost_render = self._resampler(cost_image, camera)
        if np.isfinite(cost_render).any() and (
            not self.keyframes
            or moved_enough(self.keyframes[-1].T_odom_cam, T_odom_cam, cfg.keyframe_translation, cfg.keyframe_rotation_deg)
        ):
            self.keyframes.append(make_keyframe(cost_render, T_odom_cam, intr, int(stamp_ns), self.device))
            if len(self.keyframes) > cfg.max_keyframes:
                self.keyframes.pop(0)
            keyframe_added = True

        return IntegrateStats(
            n_points=int(pts.shape[0]),
            n_in_image=int(in_image.sum()),
            n_with_cost=int(with_cost.sum()),
            n_spawned=n_spawned,
            n_updated=n_updated,
            n_evicted=n_evicted,
            n_gaussians=len(self.map),
            keyframe_added=keyframe_added,
            n_keyframes=len(self.keyframes),
            time_ms=1e3 * (time.perf_counter() - t0),
        )

    @torch.no_grad()
    def _spawn(self, pts, point_cost, with_cost, stamp_ns, T_cam_odom, intr) -> tuple[int, int, int]:
        cfg, dev, gmap = self.cfg, self.device, self.map
        p = torch.from_numpy(pts).to(dev)
        vs = voxel_stats(p, cfg.spawn_resolution)
        V = vs.keys.numel()
        wc = torch.from_numpy(with_cost).to(dev)
        inv_c = vs.inverse[wc]
        m = torch.bincount(inv_c, minlength=V)
        c_sum = torch.zeros(V, dtype=torch.float64, device=dev).index_add_(
            0, inv_c, torch.from_numpy(point_cost[with_cost].astype(np.float64)).to(dev)
        )
        cand = torch.nonzero(m > 0).squeeze(1)
        keys_sorted, rows_sorted = gmap.sorted_keys()
        pos, found = lookup(keys_sorted, vs.keys[cand])

        # Re-observed voxels: running mean of the cost (the past weighs at most cost_count_cap).
        old = cand[found]
        rows = rows_sorted[pos[found]]
        if rows.numel():
            n_past = gmap.obs_count[rows].clamp_max(cfg.cost_count_cap).double()
            mean = (gmap.costs[rows].double() * n_past + c_sum[old]) / (n_past + m[old].double())
            gmap.costs[rows] = mean.float().clamp(0.0, 1.0)
            gmap.obs_count[rows] += m[old]
            gmap.last_seen_ns[rows] = stamp_ns

        new = cand[~found]
        if new.numel() > cfg.max_gaussians:  # a single scan larger than the whole budget: keep the nearest
            T = torch.from_numpy(T_cam_odom).to(dev)
            dist = (vs.centroid[new] @ T[:3, :3].T + T[:3, 3]).norm(dim=1)
            new = new[torch.argsort(dist)[: cfg.max_gaussians]]
        n_new = int(new.numel())
        n_evict = max(0, len(gmap) + n_new - cfg.max_gaussians)
        if n_evict:
            self._evict(n_evict, T_cam_odom, intr)
        if n_new:
            nb_count, nb_cov = vs.neighbourhood(new)
            scales, quats = pca_gaussians(nb_cov, nb_count, cfg.min_scale, cfg.max_scale, cfg.pca_min_points, cfg.isotropic_scale)
            cost = (c_sum[new] / m[new].double()).clamp(0.0, 1.0).float()
            w = cfg.opacity_cost_weight
            opacity = cfg.initial_opacity * ((1.0 - w) + w * cost)
            means = vs.centroid[new].float()
            stamp = torch.full((n_new,), stamp_ns, dtype=torch.int64, device=dev)
            gmap.append(
                means=means,
                log_scales=scales.float().log(),
                quats=quats.float(),
                opacity_logits=torch.logit(opacity),
                costs=cost,
                anchors=means.clone(),
                voxel_keys=vs.keys[new],
                created_ns=stamp,
                last_seen_ns=stamp.clone(),
                obs_count=m[new],
            )
        return n_new, int(rows.numel()), n_evict

    def in_view(self, T_cam_odom: np.ndarray, intrinsics) -> Tensor:
        """[N] bool: Gaussian means inside the render view enlarged by ``view_margin``, up to ``view_max_depth``."""
        cfg = self.cfg
        T = torch.from_numpy(np.asarray(T_cam_odom, dtype=np.float32)).to(self.device)
        with torch.no_grad():
            p = self.map.means @ T[:3, :3].T + T[:3, 3]
        fx, fy, cx, cy = intrinsics
        z = p[:, 2]
        zs = z.clamp_min(1e-6)
        u = fx * p[:, 0] / zs + cx
        v = fy * p[:, 1] / zs + cy
        mw, mh = cfg.view_margin * cfg.render_width, cfg.view_margin * cfg.render_height
        return (
            (z > cfg.near_plane) & (z < cfg.view_max_depth)
            & (u >= -0.5 - mw) & (u <= cfg.render_width - 0.5 + mw)
            & (v >= -0.5 - mh) & (v <= cfg.render_height - 0.5 + mh)
        )

    def _evict(self, n_evict: int, T_cam_odom: np.ndarray, intrinsics) -> None:
        """Drop ``n_evict`` Gaussians: out of view (farthest from the camera first), then the least recently seen."""
        gmap = self.map
        view = self.in_view(T_cam_odom, intrinsics)
        centre = torch.from_numpy(invert(T_cam_odom)[:3, 3].astype(np.float32)).to(self.device)
        dist = (gmap.means.detach() - centre).norm(dim=1)
        out_idx = torch.nonzero(~view).squeeze(1)
        in_idx = torch.nonzero(view).squeeze(1)
        out_idx = out_idx[torch.argsort(dist[out_idx], descending=True)]
        in_idx = in_idx[torch.argsort(gmap.last_seen_ns[in_idx], stable=True)]
        order = torch.cat([out_idx, in_idx])
        keep, _ = torch.sort(order[n_evict:])
        gmap.keep(keep)

    # ================================================================== rendering and optimisation
    def _render(self, T_cam_odom: Tensor, intrinsics) -> RenderOutput:
        g = self.map
        return rasterize(g.means, g.quats, g.scales, g.opacities, g.costs, T_cam_odom, intrinsics, self.raster)

    def render(self, camera: CameraModel, T_odom_cam: np.ndarray) -> RenderOutput:
        """Render the map (no gradients) at the render resolution from ``camera``'s pose ``T_odom_cam`` [4, 4]."""
        intr = render_intrinsics(camera, self.cfg.render_width, self.cfg.render_height)
        T = torch.from_numpy(invert(np.asarray(T_odom_cam, dtype=np.float64)).astype(np.float32)).to(self.device)
        with torch.no_grad():
            return self._render(T, intr)

    def render_cost(self, camera: CameraModel, T_odom_cam: np.ndarray) -> np.ndarray:
        """[h, w] float32 rendered cost image (render resolution, undistorted pinhole) of the view ``T_odom_cam``."""
        return self.render(camera, T_odom_cam).cost.float().cpu().numpy()

    def view_loss(self, cost_image: np.ndarray, camera: CameraModel, T_odom_cam: np.ndarray) -> dict[str, float]:
        """Objective on an arbitrary view (e.g. a held-out keyframe): ``{loss, l1, ssim, mae, n_valid}``.

        ``mae`` is the mean absolute error between the rendered and the given cost over valid pixels.
        """
        target = self._resampler(np.asarray(cost_image, dtype=np.float32), camera)
        valid = torch.from_numpy(np.isfinite(target)).to(self.device)
        tgt = torch.from_numpy(np.nan_to_num(target, nan=0.0)).to(self.device)
        out = self.render(camera, T_odom_cam)
        with torch.no_grad():
            loss, l1, ssim = cost_loss(out.cost, tgt, valid)
        return {"loss": float(loss), "l1": float(l1), "ssim": float(ssim), "mae": float(l1), "n_valid": int(valid.sum())}

    def optimise(self, budget_s: float | None = None) -> OptimiseStats:
        """Optimise the map on keyframes for at most ``budget_s`` seconds (default ``cfg.update_budget_s``).

        Each iteration renders the newest keyframe and ``keyframes_per_iteration - 1`` random older
        ones, back-propagates L1 + (1 - SSIM) over their valid pixels and takes one masked Adam step
        on the Gaussians visible in them (positions stay within ``max_mean_shift`` of their spawn
        point, scales within [min_scale, max_scale], costs in [0, 1]). An iteration starts only if
        the time used so far plus the running estimate of one iteration fits in the budget (the
        very first iteration, with no estimate yet, runs whenever the budget is positive; a call
        where not even one iteration fits halves the estimate, so a transient slowdown cannot
        stall the optimisation for good); at most ``max_iterations`` run.
        """
        cfg = self.cfg
        budget = cfg.update_budget_s if budget_s is None else float(budget_s)
        t0 = time.perf_counter()
        losses: list[float] = []
        updated = torch.zeros(len(self.map), dtype=torch.bool, device=self.device)
        if not self.keyframes or len(self.map) == 0 or budget <= 0:
            return OptimiseStats(0, float("nan"), float("nan"), 0, 0.0)
        lrs = {
            "means": cfg.lr_means, "log_scales": cfg.lr_log_scales, "quats": cfg.lr_quats,
            "opacity_logits": cfg.lr_opacity, "costs": cfg.lr_cost,
        }
        while len(losses) < cfg.max_iterations:
            elapsed = time.perf_counter() - t0
            if self._iteration_s is not None and elapsed + self._iteration_s > budget:
                if not losses:
                    # Nothing fits: shrink the estimate, so that one slow iteration (a busy CPU)
                    # does not stop the optimisation for good.
                    self._iteration_s *= 0.5
                break
            ti = time.perf_counter()
            batch = [self.keyframes[-1]]
            older = len(self.keyframes) - 1
            k = min(cfg.keyframes_per_iteration - 1, older)
            if k > 0:
                batch += [self.keyframes[i] for i in self._rng.choice(older, size=k, replace=False)]
            self.map.zero_grad()
            visible = torch.zeros(len(self.map), dtype=torch.bool, device=self.device)
            total = 0.0
            for kf in batch:  # a handful of keyframes per iteration
                out = self._render(kf.T_cam_odom, kf.intrinsics)
                loss, _, _ = cost_loss(out.cost, kf.target, kf.valid)
                (loss / len(batch)).backward()
                visible |= out.visible
                total += float(loss.detach()) / len(batch)
            rows = torch.nonzero(visible).squeeze(1)
            self.map.adam_step_rows(rows, lrs, cfg.adam_beta1, cfg.adam_beta2, cfg.adam_eps)
            self._constrain(rows)
            updated |= visible
            losses.append(total)
            dt = time.perf_counter() - ti
            self._iteration_s = dt if self._iteration_s is None else 0.7 * self._iteration_s + 0.3 * dt
        return OptimiseStats(
            len(losses),
            losses[0] if losses else float("nan"),
            losses[-1] if losses else float("nan"),
            int(updated.sum()),
            1e3 * (time.perf_counter() - t0),
        )

    @torch.no_grad()
    def _constrain(self, rows: Tensor) -> None:
        cfg, g = self.cfg, self.map
        if rows.numel() == 0:
            return
        g.costs[rows] = g.costs[rows].clamp(0.0, 1.0)
        g.log_scales[rows] = g.log_scales[rows].clamp(float(np.log(cfg.min_scale)), float(np.log(cfg.max_scale)))
        a = g.anchors[rows]
        g.means[rows] = torch.maximum(torch.minimum(g.means[rows], a + cfg.max_mean_shift), a - cfg.max_mean_shift)
        q = g.quats[rows]
        g.quats[rows] = q / q.norm(dim=1, keepdim=True).clamp_min(1e-12)

    # ================================================================== Gaussians to points
    @torch.no_grad()
    def sample_points(self, sample_fraction: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points drawn from the Gaussians' 3D distributions, in the odom frame.

        ``k = round(sample_fraction * samples_per_gaussian)`` points are drawn from each Gaussian
        N(mean, R S S^T R^T); ``sample_fraction = 0`` (k = 0) returns exactly the means (the paper's
        "only Gaussian means"). Each point carries its Gaussian's cost and opacity.

        Returns:
            xyz: [M, 3] float32, odom frame (m); M = N * max(k, 1), Gaussian-major.
            cost: [M] float32 in [0, 1].
            opacity: [M] float32 in (0, 1).
        """
        if not (0.0 <= float(sample_fraction) <= 1.0):
            raise ValueError(f"sample_fraction must be in [0, 1], got {sample_fraction!r}")
        g = self.map
        k = int(round(float(sample_fraction) * self.cfg.samples_per_gaussian))
        means = g.means.detach()
        costs = g.costs.detach()
        opac = torch.sigmoid(g.opacity_logits.detach())
        if k == 0:
            xyz = means
        else:
            M = quat_to_rotmat(g.quats.detach()) * g.log_scales.detach().exp()[:, None, :]  # [N, 3, 3]
            eps = torch.randn(len(g), k, 3, generator=self._gen, device=self.device, dtype=means.dtype)
            xyz = means[:, None, :] + (
                eps[:, :, 0:1] * M[:, None, :, 0] + eps[:, :, 1:2] * M[:, None, :, 1] + eps[:, :, 2:3] * M[:, None, :, 2]
            )
            xyz = xyz.reshape(-1, 3)
            costs = costs.repeat_interleave(k)
            opac = opac.repeat_interleave(k)
        return (
            xyz.float().cpu().numpy(),
            costs.float().cpu().numpy(),
            opac.float().cpu().numpy(),
        )
