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
from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import Tensor

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.transforms import apply, invert

from .adam_cpu import warm_up as warm_up_adam
from .config import GSplatConfig
from .evidence import accumulate, estimate, view_votes
from .gaussians import GaussianMap
from .geometry import rotmat_entries
from .keyframes import CostImageResampler, Keyframe, lidar_support, make_keyframe, moved_enough, render_intrinsics
from .loss import cost_loss, coverage_loss
from .rasterize import RasterSettings, RenderOutput, footprint_density, rasterize
from .spawn import lookup, pca_gaussians, voxel_stats
from .spawn_cpu import in_view_cpu, sample_affine_cpu, use_numba

MIN_WINDOW = 16  # [px] smallest side of an optimisation window (at least the 11 px SSIM window)
RATE_RISE, RATE_FALL = 0.5, 0.2  # update weights of a slower / faster measurement (quick to grow, slow to trust speed-ups)
RATE_DECAY = 0.7  # a call in which not even the smallest iteration fits scales the cost model by this
#: one measurement raises a rate at most this many times: a one-off stall (a kernel compiled or loaded
#: from numba's cache on first use, a preempted process) must not teach the model that nothing fits
#: for the next dozen updates (RATE_DECAY per call is all that brings it back), while a real slowdown
#: is still followed within a few updates
MAX_RISE = 2.0
PAIRS_GROWTH = 2.0  # a render may enumerate at most this times the most pairs of any render timed so far
SAMPLE_BLOCK = 16384  # [Gaussians] sample_points works through the map in blocks of this many (cache-sized planes)


class IterationCost:
    """Running model of the time of optimisation work, in seconds (see ``GaussianMapper.optimise``).

    ``t = s_proj * N`` for a footprint pass (one projection of the N Gaussians, timed directly on
    every pass) and ``t = renders * kappa * s_proj * N + s_pair * pairs`` for an iteration, where
    ``pairs`` are the (Gaussian, pixel) pairs its renders enumerate and ``kappa`` the fixed cost of
    a render (projection, loss, backward, Adam) in projections. After each iteration, ``kappa`` and
    ``s_pair`` are scaled towards the measured time, each by its share of the prediction (in log
    space: a component that predicted little of the time hardly moves, and no rate can reach 0);
    slower measurements are followed quickly, faster ones slowly. The model is trusted only near
    the work it was timed on: a render may plan at most ``PAIRS_GROWTH`` times the most pairs of
    any render timed so far (``max_pairs``), since the time per pair varies with what a view holds.
    """

    def __init__(self) -> None:
        self.s_proj: float | None = None  # [s per Gaussian] one projection of the map
        self.kappa = 1.0  # [projections] fixed cost of one render
        self.s_pair: float | None = None  # [s per pair]; None until the first iteration is timed
        self.max_pairs = 0.0  # most pairs one timed render enumerated (predicted)

    def pass_s(self, n_map: int) -> float:
        """Predicted time [s] of a footprint pass over ``n_map`` Gaussians."""
        return (self.s_proj or 0.0) * n_map

    def render_s(self, n_map: int) -> float:
        """Predicted fixed time [s] of one render (and its share of loss, backward and Adam)."""
        return self.kappa * self.pass_s(n_map)

    def pass_timed(self, dt: float, n_map: int) -> None:
        r = dt / max(n_map, 1)
        if self.s_proj is not None:
            r = min(r, MAX_RISE * self.s_proj)
        self.s_proj = r if self.s_proj is None else self.s_proj + (RATE_RISE if r > self.s_proj else RATE_FALL) * (r - self.s_proj)

    def iteration_timed(self, dt: float, renders: int, pairs: float, n_map: int, max_render_pairs: float) -> None:
        self.max_pairs = max(self.max_pairs, max_render_pairs)
        fixed = renders * self.render_s(n_map)
        if self.s_pair is None:  # the probe: the pairs take what the fixed part leaves, at least half
            if dt > 0.0:  # (else the next iteration probes again)
                self.s_pair = max(dt - fixed, 0.5 * dt) / max(pairs, 1.0)
            return
        paired = self.s_pair * pairs
        total = fixed + paired
        if total <= 0.0 or dt <= 0.0:
            return
        ratio = min(dt / total, MAX_RISE)
        a = RATE_RISE if ratio > 1.0 else RATE_FALL
        if fixed > 0.0:
            self.kappa *= ratio ** (a * fixed / total)
        self.s_pair *= ratio ** (a * paired / total)

    def decay(self) -> None:
        """Scale every rate by ``RATE_DECAY`` (a call in which nothing fitted)."""
        self.kappa *= RATE_DECAY
        if self.s_pair is not None:
            self.s_pair *= RATE_DECAY
        if self.s_proj is not None:
            self.s_proj *= RATE_DECAY


_WARM_RASTERIZERS: set[tuple[str, str]] = set()  # (rasterizer, device) whose kernels this process has run


def warm_up_rasterizer(settings: RasterSettings, device: torch.device) -> None:
    """Run one tiny render, its backward, a footprint pass (two Gaussians, 8 x 8 pixels), the
    eviction's view test and the Adam step's kernels once per process and rasterizer, so the numba
    projection, compositing, view and Adam kernels are loaded from numba's cache (or compiled)
    before ``optimise`` times anything: the first call takes about a second with the cache (some
    40 s of compilation without, on a loaded 2-core machine; ``make setup`` fills the cache),
    and an iteration timed with it would teach ``IterationCost`` that no iteration fits the budget
    for many updates (the node's bag test saw 16 of 60 updates without an iteration so)."""
    key = (settings.rasterizer, str(device))
    if device.type != "cpu" or key in _WARM_RASTERIZERS:
        return
    _WARM_RASTERIZERS.add(key)
    g = dict(dtype=torch.float32, device=device)
    params = [torch.tensor([[0.0, 0.0, 2.0], [0.1, 0.0, 3.0]], **g), torch.tensor([[0.0, 0.0, 0.0, 1.0]] * 2, **g),
              torch.full((2, 3), 0.2, **g), torch.full((2,), 0.5, **g), torch.full((2,), 0.5, **g)]
    for p in params:
        p.requires_grad_(True)
    tiny = replace(settings, width=8, height=8)
    out = rasterize(*params, torch.eye(4, **g), (8.0, 8.0, 3.5, 3.5), tiny)
    (out.cost.sum() + out.alpha.sum() + out.depth.sum()).backward()
    with torch.no_grad():  # and the footprint pass's kernel, and the eviction's view test (spawn_cpu)
        footprint_density(*(p.detach() for p in params[:4]), torch.eye(4, **g), (8.0, 8.0, 3.5, 3.5), tiny)
        if use_numba(params[0]):
            in_view_cpu(params[0].detach(), torch.eye(4, **g), [0.1, 30.0, 8.0, 8.0, 3.5, 3.5, -2.0, 9.5, -2.0, 9.5, 1e-6])
            warm_up_adam()  # and the masked Adam step's kernels (adam_cpu), which every timed iteration runs


def _point_pixels(pts: np.ndarray, camera: CameraModel, T_cam_odom: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(pixel [N] int64, in_image [N] bool)``: the flat index ``v * width + u`` of the nearest pixel under
    each point [N, 3] (odom) seen by ``camera`` (with its distortion); pixels of points outside the image
    are meaningless. One projection serves every image of the camera (``image.reshape(-1)[pixel]``)."""
    uv, in_image = camera.project(apply(T_cam_odom, pts))
    uv = np.where(in_image[:, None], uv, 0.0)
    ui = np.clip(np.rint(uv[:, 0]), 0, camera.width - 1).astype(np.int64)
    vi = np.clip(np.rint(uv[:, 1]), 0, camera.height - 1).astype(np.int64)
    return vi * camera.width + ui, in_image


def _first_of_stable_sort(values: Tensor, k: int, descending: bool = False) -> Tensor:
    """``torch.argsort(values, descending=descending, stable=True)[:k]`` [min(k, M)] without sorting
    all M ``values`` [M] when k is small: the values beyond the k-th first are dropped first.

    The same indices as the full sort: a stable sort of the kept values (all those up to the k-th,
    ties with it included, in their order) starts as the stable sort of all of them does. NaN
    (last ascending, first descending) among the k first: the full sort.
    """
    M = values.numel()
    if 4 * k >= M:
        return torch.argsort(values, descending=descending, stable=True)[:k]
    if k <= 0:
        return torch.zeros(0, dtype=torch.int64, device=values.device)
    first = torch.topk(values, k, largest=descending, sorted=False).values
    keep = torch.nonzero(values >= first.min() if descending else values <= first.max()).squeeze(1)
    if keep.numel() < k:  # NaN among the k first (the comparisons with a NaN k-th are all false)
        return torch.argsort(values, descending=descending, stable=True)[:k]
    return keep[torch.argsort(values[keep], descending=descending, stable=True)[:k]]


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
    """What one ``optimise`` call did.

    ``stop`` says why the loop ended: ``"max_iterations"``; ``"budget"`` (the next iteration, even
    the smallest window, was predicted not to fit the time left); ``"no_budget"`` (budget <= 0);
    ``"no_keyframes"``; ``"empty_map"``; ``"nothing_in_view"`` (no Gaussian covers a valid
    pixel of the keyframes drawn). With ``"budget"`` and no iteration run, ``next_ms`` is the
    predicted time of the smallest iteration, i.e. what the budget would need.
    """

    iterations: int
    loss_first: float  # mean loss of the first iteration's keyframe windows (NaN if none ran)
    loss_last: float  # mean loss of the last iteration's keyframe windows (NaN if none ran)
    n_updated: int  # distinct Gaussians that received an Adam step
    time_ms: float
    predicted_ms: float = 0.0  # the cost model's prediction for the iterations that ran
    pixels: int = 0  # pixels rendered over all iterations (a full view is render_width * render_height)
    full_views: int = 0  # keyframe renders that covered the whole view (the others rendered a window)
    stop: str = ""
    next_ms: float = float("nan")

    def __int__(self) -> int:
        """``int(stats)`` is the number of iterations run."""
        return self.iterations


class GaussianMapper:
    """A traversability-cost Gaussian map built online from LiDAR scans and segmentation cost images.

    The map holds at most ``cfg.max_gaussians`` Gaussians (mean, scale, rotation, opacity, cost in
    [0, 1]) in the odom frame. ``integrate`` spawns Gaussians from a scan and updates the ones it
    re-observes, and keeps a bounded set of keyframes; ``optimise`` runs the paper's L1 + (1 - SSIM)
    objective (on the alpha-normalised cost, plus LiDAR coverage) on keyframes within a time budget; ``sample_points`` turns the map into points.
    """

    def __init__(self, cfg: GSplatConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else GSplatConfig()
        if self.cfg.num_threads > 0:
            torch.set_num_threads(self.cfg.num_threads)
        self.device = torch.device(self.cfg.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError(f"device is '{self.cfg.device}' but CUDA is not available")
        self.map = GaussianMap(self.device, self.cfg.cost_bins)
        self.keyframes: list[Keyframe] = []
        self.raster = RasterSettings.from_config(self.cfg)
        warm_up_rasterizer(self.raster, self.device)
        self._resampler = CostImageResampler(self.cfg.render_width, self.cfg.render_height)
        self._rng = np.random.default_rng(self.cfg.seed)
        self._gen = torch.Generator(device=self.device)
        self._gen.manual_seed(self.cfg.seed)
        self._sample_eps: torch.Tensor | None = None  # sample_points' normal draws on CPU, kept between calls
        self.cost_model = IterationCost()  # time of optimisation work, learnt as it runs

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
        weight_image: np.ndarray | None = None,  # [H, W] float weight of each pixel's cost in [0, 1] (e.g. segmentation confidence); None = 1
    ) -> IntegrateStats:
        """Spawn Gaussians from one scan + cost image, update re-observed ones, add a keyframe if the camera moved.

        Points are projected into the camera (with its distortion); those in front, inside the
        image and on a pixel with a finite cost are hashed into voxels of ``spawn_resolution``.
        A voxel without a Gaussian spawns one at the centroid of the voxel's points, with a PCA
        covariance of its 3x3x3 neighbourhood (all finite points of the scan) and an opacity
        weighted by its cost; a voxel with one adds this view's vote to its cost evidence (or, with
        ``cost_estimator="mean"``, to its running mean) and its count. ``weight_image`` weighs each
        point's cost by its pixel's weight (``evidence.view_votes``); points on pixels of weight 0
        (or NaN) count as without cost.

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

        pixel, in_image = _point_pixels(pts, camera, T_cam_odom)
        point_cost = cost_image.reshape(-1)[pixel]
        with_cost = in_image & np.isfinite(point_cost)
        point_weight = None
        if weight_image is not None:
            weight_image = np.asarray(weight_image, dtype=np.float32)
            if weight_image.shape != cost_image.shape:
                raise ValueError(f"weight_image shape {weight_image.shape} does not match the cost image {cost_image.shape}")
            point_weight = np.clip(np.nan_to_num(weight_image.reshape(-1)[pixel], nan=0.0), 0.0, 1.0)
            with_cost &= point_weight > 0.0

        n_spawned = n_updated = n_evicted = 0
        if with_cost.any():  # a view without any cost says nothing of what the camera can name: not counted
            n_spawned, n_updated, n_evicted = self._spawn(pts, point_cost, with_cost, int(stamp_ns), T_cam_odom, intr,
                                                          point_weight, unnamed=in_image & ~with_cost)

        keyframe_added = False
        cost_render = self._resampler(cost_image, camera)
        if np.isfinite(cost_render).any() and (
            not self.keyframes
            or moved_enough(self.keyframes[-1].T_odom_cam, T_odom_cam, cfg.keyframe_translation, cfg.keyframe_rotation_deg)
        ):
            support = lidar_support(apply(T_cam_odom, pts[with_cost]), intr, cfg.render_width, cfg.render_height, cfg.near_plane)
            self.keyframes.append(make_keyframe(cost_render, T_odom_cam, intr, int(stamp_ns), self.device, support))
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
    def _spawn(self, pts, point_cost, with_cost, stamp_ns, T_cam_odom, intr, point_weight=None,
               unnamed=None) -> tuple[int, int, int]:
        """``unnamed`` [N] bool: the points in the image on pixels without a cost (None: none); with the
        points that have one (``with_cost``) they split each voxel's view between ``views_named`` and
        ``views_unnamed`` of its Gaussian."""
        cfg, dev, gmap = self.cfg, self.device, self.map
        p = torch.from_numpy(pts).to(dev)
        vs = voxel_stats(p, cfg.spawn_resolution)
        V = vs.keys.numel()
        wc = torch.from_numpy(with_cost).to(dev)
        inv_c = vs.inverse[wc]
        cost_c = torch.from_numpy(point_cost[with_cost].astype(np.float64)).to(dev)
        w_c = None if point_weight is None else torch.from_numpy(point_weight[with_cost].astype(np.float64)).to(dev)
        m = torch.bincount(inv_c, minlength=V)
        w_sum = m.double() if w_c is None else torch.zeros(V, dtype=torch.float64, device=dev).index_add_(0, inv_c, w_c)
        c_sum = torch.zeros(V, dtype=torch.float64, device=dev).index_add_(0, inv_c, cost_c if w_c is None else cost_c * w_c)
        cand = torch.nonzero(m > 0).squeeze(1)
        slot = torch.full((V,), -1, dtype=torch.int64, device=dev)
        slot[cand] = torch.arange(cand.numel(), device=dev)
        votes, vote_sums = view_votes(slot[inv_c], cost_c, int(cand.numel()), cfg.cost_bins, w_c)  # [len(cand), B] this view's
        keys_sorted, rows_sorted = gmap.sorted_keys()
        pos, found = lookup(keys_sorted, vs.keys[cand])

        old = cand[found]
        rows = rows_sorted[pos[found]]
        # This view's share of unnamed points per voxel; the Gaussians of voxels seen only on unknown
        # pixels count an unnamed view too (they spawn nothing: no cost to spawn with).
        m_unnamed = torch.zeros(V, dtype=torch.int64, device=dev) if unnamed is None else \
            torch.bincount(vs.inverse[torch.from_numpy(unnamed).to(dev)], minlength=V)
        f_unnamed = m_unnamed.double() / (m_unnamed + m).clamp_min(1).double()  # [V]
        only = torch.nonzero((m == 0) & (m_unnamed > 0)).squeeze(1)
        pos_u, found_u = lookup(keys_sorted, vs.keys[only])
        rows_u = rows_sorted[pos_u[found_u]]
        self._count_views(torch.cat([rows, rows_u]), torch.cat([f_unnamed[old], torch.ones(rows_u.numel(),
                                                                                        dtype=torch.float64, device=dev)]))
        if rows.numel():
            gmap.votes[rows], gmap.vote_sums[rows] = accumulate(gmap.votes[rows], gmap.vote_sums[rows], votes[found],
                                                                vote_sums[found], float(cfg.cost_count_cap))
            if cfg.cost_estimator == "votes":
                # The measured cost is the votes' median; the optimised cost keeps its offset from it.
                est, gmap.cost_lo[rows], gmap.cost_hi[rows] = estimate(gmap.votes[rows], gmap.vote_sums[rows])
                gmap.costs[rows] = (gmap.costs[rows] + est - gmap.cost_anchors[rows]).clamp(0.0, 1.0)
                gmap.cost_anchors[rows] = est
            else:
                # Running (weighted) mean of the optimised cost and of the measured one it stays near;
                # the past weighs at most cost_count_cap points.
                n_past = gmap.obs_count[rows].clamp_max(cfg.cost_count_cap).double()
                n_all = n_past + w_sum[old]
                for name in ("costs", "cost_anchors"):
                    mean = (getattr(gmap, name)[rows].double() * n_past + c_sum[old]) / n_all
                    getattr(gmap, name)[rows] = mean.float().clamp(0.0, 1.0)
            self._clamp_costs(rows)
            gmap.obs_count[rows] += m[old]
            gmap.last_seen_ns[rows] = stamp_ns

        new_slot = torch.nonzero(~found).squeeze(1)  # index into cand (and this view's votes)
        new = cand[new_slot]
        if new.numel() > cfg.max_gaussians:  # a single scan larger than the whole budget: keep the nearest
            T = torch.from_numpy(T_cam_odom).to(dev)
            dist = (vs.centroid[new] @ T[:3, :3].T + T[:3, 3]).norm(dim=1)
            keep = torch.argsort(dist)[: cfg.max_gaussians]
            new, new_slot = new[keep], new_slot[keep]
        n_new = int(new.numel())
        n_evict = max(0, len(gmap) + n_new - cfg.max_gaussians)
        slots = self._evict(n_evict, T_cam_odom, intr) if n_evict else None  # [n_evict] rows to reuse, <= n_new
        if n_new:
            nb_count, nb_cov = vs.neighbourhood(new)
            scales, quats = pca_gaussians(nb_cov, nb_count, cfg.min_scale, cfg.max_scale, cfg.pca_min_points, cfg.isotropic_scale)
            if cfg.cost_estimator == "votes":
                cost, lo, hi = estimate(votes[new_slot], vote_sums[new_slot])
            else:
                cost = (c_sum[new] / w_sum[new]).clamp(0.0, 1.0).float()
                lo, hi = torch.zeros_like(cost), torch.ones_like(cost)
            w = cfg.opacity_cost_weight
            opacity = cfg.initial_opacity * ((1.0 - w) + w * cost)
            means = vs.centroid[new].float()
            stamp = torch.full((n_new,), stamp_ns, dtype=torch.int64, device=dev)
            spawned = dict(
                means=means,
                log_scales=scales.float().log(),
                quats=quats.float(),
                opacity_logits=torch.logit(opacity),
                costs=cost,
                anchors=means.clone(),
                cost_anchors=cost.clone(),
                voxel_keys=vs.keys[new],
                created_ns=stamp,
                last_seen_ns=stamp.clone(),
                obs_count=m[new],
                votes=votes[new_slot].float(),
                vote_sums=vote_sums[new_slot].float(),
                cost_lo=lo,
                cost_hi=hi,
                views_named=(1.0 - f_unnamed[new]).float(),
                views_unnamed=f_unnamed[new].float(),
            )
            k = 0 if slots is None else int(slots.numel())
            if k:  # the evicted rows take the first new Gaussians in place (no compaction of 100k rows)
                gmap.replace(slots, **{name: v[:k] for name, v in spawned.items()})
            if n_new > k:
                gmap.append(**{name: v[k:] for name, v in spawned.items()})
        return n_new, int(rows.numel()), n_evict

    def _count_views(self, rows: Tensor, f_unnamed: Tensor) -> None:
        """Add one view to the Gaussians ``rows`` [K], ``f_unnamed`` [K] of it unnamed; the past is scaled
        to total at most ``cost_count_cap`` views first (as the votes are)."""
        if rows.numel() == 0:
            return
        gmap, cap = self.map, float(self.cfg.cost_count_cap)
        named, unnamed = gmap.views_named.index_select(0, rows).double(), gmap.views_unnamed.index_select(0, rows).double()
        total = named + unnamed
        scale = torch.where(total > cap, cap / total.clamp_min(1e-12), torch.ones_like(total))
        gmap.views_named.index_copy_(0, rows, (named * scale + (1.0 - f_unnamed)).float())
        gmap.views_unnamed.index_copy_(0, rows, (unnamed * scale + f_unnamed).float())

    def unnamed(self) -> Tensor:
        """[N] bool: Gaussians seen on unknown pixels in more than ``max_unnamed_share`` of their views
        (``GSplatConfig.max_unnamed_share``): their cost is not evidence (``GSplatVolume.sample_points``)."""
        g = self.map
        return g.views_unnamed > self.cfg.max_unnamed_share * (g.views_named + g.views_unnamed)

    def in_view(self, T_cam_odom: np.ndarray, intrinsics) -> Tensor:
        """[N] bool: Gaussian means inside the render view enlarged by ``view_margin``, up to ``view_max_depth``."""
        cfg = self.cfg
        T = torch.from_numpy(np.asarray(T_cam_odom, dtype=np.float32)).to(self.device)
        fx, fy, cx, cy = intrinsics
        mw, mh = cfg.view_margin * cfg.render_width, cfg.view_margin * cfg.render_height
        if use_numba(self.map.means) and self.map.means.dtype == torch.float32:  # the same test in one loop (spawn_cpu)
            return in_view_cpu(self.map.means, T, [cfg.near_plane, cfg.view_max_depth, fx, fy, cx, cy, -0.5 - mw,
                                                   cfg.render_width - 0.5 + mw, -0.5 - mh, cfg.render_height - 0.5 + mh,
                                                   1e-6])
        with torch.no_grad():
            # means @ R^T + t, the translation added column by column: the same sums, into
            # contiguous columns (without the [N, 3] + [3] broadcast and its strided columns).
            x, y, z = (self.map.means.detach() @ T[:3, :3].T).unbind(1)
            x, y, z = x + T[0, 3], y + T[1, 3], z + T[2, 3]
        zs = z.clamp_min(1e-6)
        u = fx * x / zs + cx
        v = fy * y / zs + cy
        return (
            (z > cfg.near_plane) & (z < cfg.view_max_depth)
            & (u >= -0.5 - mw) & (u <= cfg.render_width - 0.5 + mw)
            & (v >= -0.5 - mh) & (v <= cfg.render_height - 0.5 + mh)
        )

    def _evict(self, n_evict: int, T_cam_odom: np.ndarray, intrinsics) -> Tensor:
        """The ``n_evict`` rows to evict [n_evict] int64: out of view (farthest from the camera first), then
        the least recently seen. The caller overwrites them with new Gaussians.

        Ties (equal float32 distances, which occur at 0.1 m spacing; equal last-seen stamps) go in
        ascending row order: a stable order, so only the first ``n_evict`` need sorting (before
        issue #22 the distances took a full unstable sort, whose order among ties was its own).
        """
        gmap = self.map
        view = self.in_view(T_cam_odom, intrinsics)
        centre = torch.from_numpy(invert(T_cam_odom)[:3, 3].astype(np.float32)).to(self.device)
        out_idx = torch.nonzero(~view).squeeze(1)
        dist = (gmap.means.detach().index_select(0, out_idx) - centre).norm(dim=1)
        out_idx = out_idx[_first_of_stable_sort(dist, n_evict, descending=True)]
        if out_idx.numel() >= n_evict:
            return out_idx
        in_idx = torch.nonzero(view).squeeze(1)
        in_idx = in_idx[_first_of_stable_sort(gmap.last_seen_ns[in_idx], n_evict - out_idx.numel())]
        return torch.cat([out_idx, in_idx])

    # ================================================================== rendering and optimisation
    def _render(self, T_cam_odom: Tensor, intrinsics, window: tuple[int, int, int, int] | None = None) -> RenderOutput:
        g = self.map
        return rasterize(g.means, g.quats, g.scales, g.opacities, g.costs, T_cam_odom, intrinsics, self.raster, window,
                         opacity_in_cost=False)  # opacities move by the coverage term only (docs/gsplat.md)

    def _work_table(self, kf: Keyframe) -> tuple[Tensor, Tensor]:
        """The predicted work of a keyframe's view: ``(sat, centres)``.

        ``sat`` [h + 1, w + 1] float64: summed-area table of the predicted pairs per pixel;
        ``centres`` [K] int64: flat indices of the pixels with a valid target that some Gaussian
        covers (where a window can have something to fit). One projection of the map (no
        gradients); its time updates the projection rate.
        """
        g = self.map
        t0 = time.perf_counter()
        with torch.no_grad():
            dens = footprint_density(g.means, g.quats, g.scales, g.opacities, kf.T_cam_odom, kf.intrinsics, self.raster)
        sat = torch.zeros(dens.shape[0] + 1, dens.shape[1] + 1, dtype=torch.float64, device=dens.device)
        sat[1:, 1:] = dens.cumsum(0).cumsum(1)
        centres = torch.nonzero((kf.valid & (dens > 0)).reshape(-1)).squeeze(1).cpu()
        sat = sat.cpu()  # synchronises a GPU, so the time below is the pass's
        self.cost_model.pass_timed(time.perf_counter() - t0, len(g))
        return sat, centres

    def _window_sizes(self) -> list[tuple[int, int]]:
        """Window sizes (w, h) [px] from the full view down, halving the area, the image's aspect ratio kept."""
        W, H = self.cfg.render_width, self.cfg.render_height
        smallest = min(MIN_WINDOW, W, H)
        sizes = [(W, H)]
        f = 1.0
        while min(sizes[-1]) > smallest:
            f /= np.sqrt(2.0)
            k = max(1.0, smallest / min(W * f, H * f))  # the last one: smallest side exactly `smallest`
            sizes.append((min(W, int(round(W * f * k))), min(H, int(round(H * f * k)))))
        return sizes

    def _choose_window(self, table: tuple[Tensor, Tensor], allowance: float, smallest_only: bool = False,
                       ) -> tuple[tuple[int, int, int, int] | None, float] | None:
        """The largest window whose predicted pairs fit ``allowance``: ``(window or None = full view, pairs)``.

        Windows are centred on a random pixel of ``table``'s centres (valid and covered), clamped
        into the image. None when even the smallest window does not fit, or the view has no centre.
        """
        W, H = self.cfg.render_width, self.cfg.render_height
        sat, centres = table
        if centres.numel() == 0:
            return None
        c = int(centres[int(self._rng.integers(centres.numel()))])
        cu, cv = c % W, c // W
        sizes = self._window_sizes()
        s = sat.numpy()  # (a CPU tensor: _work_table): the same float64 sums as on the tensor, without its indexing
        for w, h in sizes[-1:] if smallest_only else sizes:
            u0 = min(max(cu - w // 2, 0), W - w)  # (np.clip of ints: the same int)
            v0 = min(max(cv - h // 2, 0), H - h)
            pairs = float(s[v0 + h, u0 + w] - s[v0, u0 + w] - s[v0 + h, u0] + s[v0, u0])
            if pairs <= allowance:
                return (None if (w, h) == (W, H) else (u0, v0, w, h)), pairs
        return None

    def render(self, camera: CameraModel, T_odom_cam: np.ndarray) -> RenderOutput:
        """Render the map (no gradients) at the render resolution from ``camera``'s pose ``T_odom_cam`` [4, 4]."""
        intr = render_intrinsics(camera, self.cfg.render_width, self.cfg.render_height)
        T = torch.from_numpy(invert(np.asarray(T_odom_cam, dtype=np.float64)).astype(np.float32)).to(self.device)
        with torch.no_grad():
            return self._render(T, intr)

    def render_cost(self, camera: CameraModel, T_odom_cam: np.ndarray) -> np.ndarray:
        """[h, w] float32 rendered cost image (render resolution, undistorted pinhole) of the view ``T_odom_cam``."""
        return self.render(camera, T_odom_cam).cost.float().cpu().numpy()

    def view_loss(self, cost_image: np.ndarray, camera: CameraModel, T_odom_cam: np.ndarray,
                  points_odom: np.ndarray | None = None) -> dict[str, float]:
        """The optimisation's objective on an arbitrary view (e.g. a held-out keyframe).

        Returns ``{loss, l1, ssim, coverage_loss, mae, n_valid, n_covered, n_support,
        support_alpha}``: ``loss`` (cost loss plus ``coverage_weight`` times ``coverage_loss``),
        ``l1`` and ``ssim`` as the optimisation computes them (see ``cost_loss``); ``mae`` the mean
        absolute error between the map's cost where it covers a pixel (rendered cost / alpha) and
        the given cost, over the ``n_covered`` valid pixels of alpha >= 0.5. With ``points_odom``
        (the view's LiDAR scan, [N, 3] odom), ``n_support`` pixels it hits on a known cost and their
        mean accumulated alpha ``support_alpha`` (else 0 and NaN, and no coverage term).
        """
        target = self._resampler(np.asarray(cost_image, dtype=np.float32), camera)
        intr = render_intrinsics(camera, self.cfg.render_width, self.cfg.render_height)
        support = np.zeros(target.shape, dtype=bool)
        if points_odom is not None:
            pts = np.asarray(points_odom, dtype=np.float64).reshape(-1, 3)
            T_cam_odom = invert(np.asarray(T_odom_cam, dtype=np.float64))
            pixel, inside = _point_pixels(pts, camera, T_cam_odom)
            point_cost = np.asarray(cost_image, dtype=np.float32)[pixel // camera.width, pixel % camera.width]
            known = inside & np.isfinite(point_cost)
            support = lidar_support(apply(T_cam_odom, pts[known]), intr, self.cfg.render_width, self.cfg.render_height,
                                    self.cfg.near_plane)
        valid = torch.from_numpy(np.isfinite(target)).to(self.device)
        sup = torch.from_numpy(support).to(self.device)
        tgt = torch.from_numpy(np.nan_to_num(target, nan=0.0)).to(self.device)
        out = self.render(camera, T_odom_cam)
        with torch.no_grad():
            loss, l1, ssim, cov = self._loss(out, tgt, valid, sup)
            covered = valid & (out.alpha >= 0.5)
            mae = ((out.cost / out.alpha.clamp_min(1e-6) - tgt).abs() * covered).sum() / covered.sum().clamp_min(1)
            n_sup = int(sup.sum())
            sup_alpha = float(out.alpha[sup].mean()) if n_sup else float("nan")
        return {"loss": float(loss), "l1": float(l1), "ssim": float(ssim), "coverage_loss": float(cov), "mae": float(mae),
                "n_valid": int(valid.sum()), "n_covered": int(covered.sum()), "n_support": n_sup, "support_alpha": sup_alpha}

    def _loss(self, out: RenderOutput, target: Tensor, valid: Tensor, support: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(loss, l1, ssim, coverage)`` of a rendering: cost loss + ``coverage_weight`` * coverage shortfall."""
        loss, l1, ssim = cost_loss(out.cost, target, valid, out.cost_alpha)
        cov = coverage_loss(out.alpha, support, self.cfg.coverage_target)
        return loss + self.cfg.coverage_weight * cov, l1, ssim, cov

    def _plan(self, batch: list[Keyframe], tables: dict[int, tuple[Tensor, Tensor]], left: float, n_map: int,
              ) -> tuple[list[tuple[Keyframe, tuple[int, int, int, int] | None, float]], float, float]:
        """Windows for the keyframes of ``batch`` that fit ``left`` seconds: ``(plan, pairs, predicted s)``.

        ``plan`` holds ``(keyframe, window or None for the full view, predicted pairs)``.

        Each keyframe in turn gets an equal share of the time not yet planned (its footprint pass,
        when ``tables`` lacks it, and one render of the map are charged first); keyframes whose
        smallest window does not fit their share are left out.
        """
        cm = self.cost_model
        s_pair, s_pass, s_render = cm.s_pair, cm.pass_s(n_map), cm.render_s(n_map)
        plan: list[tuple[Keyframe, tuple[int, int, int, int] | None, float]] = []
        pairs = predicted = 0.0
        for j, kf in enumerate(batch):
            if id(kf) not in tables:
                if predicted + s_pass + s_render > left:  # its footprint pass and one render
                    continue
                tables[id(kf)] = self._work_table(kf)
                predicted += s_pass
            share = (left - predicted) / (len(batch) - j) - s_render
            by_time = share / s_pair if s_pair > 0.0 else (float("inf") if share >= 0.0 else -1.0)
            allowance = min(by_time, PAIRS_GROWTH * max(cm.max_pairs, float(n_map)))
            choice = self._choose_window(tables[id(kf)], allowance)
            if choice is None and by_time > allowance:
                # The growth cap, not the time, rules out even the smallest window: take that one, so
                # the model is extrapolated by one smallest window at most and then knows the denser
                # map (without it a map that outgrew its first timed renders, e.g. 30 pairs per pixel
                # after a probe of 1000 pairs, ran no iteration for a dozen updates).
                choice = self._choose_window(tables[id(kf)], by_time, smallest_only=True)
            if choice is None:
                continue
            plan.append((kf, choice[0], choice[1]))
            pairs += choice[1]
            predicted += s_render + s_pair * choice[1]
        return plan, pairs, predicted

    def optimise(self, budget_s: float | None = None) -> OptimiseStats:
        """Optimise the map on keyframes for at most ``budget_s`` seconds (default ``cfg.update_budget_s``).

        Each iteration renders the newest keyframe and ``keyframes_per_iteration - 1`` random older
        ones, back-propagates L1 + (1 - SSIM) of the alpha-normalised cost over their valid pixels plus
        the coverage shortfall of their LiDAR-supported pixels (``_loss``) and takes one masked Adam step
        on the Gaussians visible in them (positions stay within ``max_mean_shift`` of their spawn
        point, scales within [min_scale, max_scale], costs in [0, 1]); at most ``max_iterations`` run.

        Time budget: the time of each piece of work is predicted by ``cost_model``
        (``IterationCost``) from the (Gaussian, pixel) pairs a render enumerates, predicted from
        the footprint boxes of each keyframe's view (a footprint pass, one projection of the map,
        per keyframe and call), and a fixed cost per render that grows with the map size. The first
        iteration a mapper runs, with no pair rate yet, is a probe: the newest keyframe's largest
        window with at most one projection's worth of pairs. After it, each keyframe of an
        iteration renders the largest window of its view (the full view, or a window of half, a
        quarter, ... of its area, centred on a random valid pixel, down to ``MIN_WINDOW`` px) whose
        predicted time fits its share of the budget left and whose pairs are at most
        ``PAIRS_GROWTH`` times the most any timed render had (the model is not extrapolated far); a
        keyframe whose smallest window does not fit is left out (when none fits, the newest
        keyframe alone gets all the time left), and the loop stops when nothing fits. So the work
        of an iteration shrinks with the budget instead of an iteration overrunning it. A call in
        which not even the smallest iteration fits runs nothing (``stop == "budget"``, ``next_ms``
        says what it would need) and scales the cost model by ``RATE_DECAY``, so that a transient
        slowdown cannot stop the optimisation for good.
        Losses are means over the rendered windows' valid pixels.
        """
        cfg = self.cfg
        budget = cfg.update_budget_s if budget_s is None else float(budget_s)
        t0 = time.perf_counter()
        nan = float("nan")
        if not self.keyframes:
            return OptimiseStats(0, nan, nan, 0, 0.0, stop="no_keyframes")
        if len(self.map) == 0:
            return OptimiseStats(0, nan, nan, 0, 0.0, stop="empty_map")
        if budget <= 0:
            return OptimiseStats(0, nan, nan, 0, 0.0, stop="no_budget")
        lrs = {
            "means": cfg.lr_means, "log_scales": cfg.lr_log_scales, "quats": cfg.lr_quats,
            "opacity_logits": cfg.lr_opacity, "costs": cfg.lr_cost,
        }
        losses: list[float] = []
        updated = torch.zeros(len(self.map), dtype=torch.bool, device=self.device)
        tables: dict[int, tuple[Tensor, Tensor]] = {}  # keyframe id -> its work table (once per call)
        n_map = len(self.map)
        predicted_s, pixels, full_views = 0.0, 0, 0
        stop, next_ms = "max_iterations", nan
        while len(losses) < cfg.max_iterations:
            ti = time.perf_counter()
            batch = self._iteration_batch()
            plan, pairs, predicted, stop_now = self._plan_iteration(batch, tables, budget, t0, ti, n_map)
            if stop_now == "nothing_in_view":
                stop = stop_now
                break
            if not plan:
                stop, next_ms = self._no_plan(batch, tables, n_map, first=not losses)
                break
            tr = time.perf_counter()  # the footprint passes are timed on their own
            total, visible, n_px, n_full = self._step(plan, lrs, n_map)
            pixels += n_px
            full_views += n_full
            updated |= visible
            losses.append(total)
            predicted_s += predicted
            self.cost_model.iteration_timed(time.perf_counter() - tr, len(plan), pairs, n_map, max(p for *_, p in plan))
        return OptimiseStats(
            len(losses),
            losses[0] if losses else nan,
            losses[-1] if losses else nan,
            int(updated.sum()),
            1e3 * (time.perf_counter() - t0),
            predicted_ms=1e3 * predicted_s,
            pixels=pixels,
            full_views=full_views,
            stop=stop,
            next_ms=next_ms,
        )

    def _iteration_batch(self) -> list[Keyframe]:
        """The keyframes of one iteration: the newest and ``keyframes_per_iteration - 1`` random older ones."""
        batch = [self.keyframes[-1]]
        older = len(self.keyframes) - 1
        k = min(self.cfg.keyframes_per_iteration - 1, older)
        if k > 0:
            batch += [self.keyframes[i] for i in self._rng.choice(older, size=k, replace=False)]
        return batch

    def _plan_iteration(self, batch: list[Keyframe], tables: dict, budget: float, t0: float, ti: float,
                        n_map: int) -> tuple[list, float, float, str]:
        """(plan [(keyframe, window or None, pairs)], pairs, predicted [s], "nothing_in_view" or "") of one
        iteration: the probe while nothing is timed, else a window per keyframe that fits its share of
        the time left, or the newest keyframe alone with all of it (``optimise``'s docstring)."""
        plan: list[tuple[Keyframe, tuple[int, int, int, int] | None, float]] = []
        pairs = 0.0
        predicted = 0.0
        if self.cost_model.s_pair is None:
            # Nothing timed yet: a probe to measure the rates, the newest keyframe's largest
            # window with at most one projection's worth of pairs (or its smallest).
            kf = batch[0]
            tables[id(kf)] = self._work_table(kf)
            choice = self._choose_window(tables[id(kf)], float(max(n_map, 1)))
            choice = choice or self._choose_window(tables[id(kf)], float("inf"), smallest_only=True)
            if choice is None:
                return plan, pairs, predicted, "nothing_in_view"  # no Gaussian covers a valid pixel of the newest keyframe
            plan.append((kf, choice[0], choice[1]))
            pairs = choice[1]
        else:
            plan, pairs, predicted = self._plan(batch, tables, budget - (ti - t0), n_map)
            if not plan and len(batch) > 1:
                plan, pairs, predicted = self._plan(batch[:1], tables, budget - (time.perf_counter() - t0), n_map)
        return plan, pairs, predicted, ""

    def _no_plan(self, batch: list[Keyframe], tables: dict, n_map: int, first: bool) -> tuple[str, float]:
        """(stop reason, next_ms) when no window fits: nothing in view, or the budget (then, in a call
        that ran nothing, what the smallest iteration would need, and the cost model decays)."""
        seen = [tables[id(kf)] for kf in batch if id(kf) in tables]
        if seen and len(seen) == len(batch) and all(t[1].numel() == 0 for t in seen):
            return "nothing_in_view", float("nan")  # no Gaussian covers a valid pixel of these keyframes
        next_ms = float("nan")
        cm = self.cost_model
        if first and cm.s_pair is not None:
            full_px = self.cfg.render_width * self.cfg.render_height
            smallest = self._window_sizes()[-1]
            min_pairs = float(seen[0][0][-1, -1]) * smallest[0] * smallest[1] / full_px if seen else 0.0
            next_ms = 1e3 * ((not seen) * cm.pass_s(n_map) + cm.render_s(n_map) + cm.s_pair * min_pairs)
            cm.decay()
        return "budget", next_ms

    def _step(self, plan: list, lrs: dict, n_map: int) -> tuple[float, Tensor, int, int]:
        """Render the plan's windows, back-propagate their mean loss and take one masked Adam step on the
        Gaussians they saw: (loss, visible [N] bool, valid pixels, full views)."""
        cfg = self.cfg
        self.map.zero_grad()
        visible = torch.zeros(n_map, dtype=torch.bool, device=self.device)
        total, pixels, full_views = 0.0, 0, 0
        for kf, window, _ in plan:  # a handful of keyframes per iteration
            out = self._render(kf.T_cam_odom, kf.intrinsics, window)
            if window is None:
                target, valid, support = kf.target, kf.valid, kf.support
                full_views += 1
            else:
                u0, v0, w, h = window
                target, valid, support = (im[v0 : v0 + h, u0 : u0 + w] for im in (kf.target, kf.valid, kf.support))
            pixels += int(valid.numel())
            loss, _, _, _ = self._loss(out, target, valid, support)
            (loss / len(plan)).backward()
            visible |= out.visible
            total += float(loss.detach()) / len(plan)
        rows = torch.nonzero(visible).squeeze(1)
        self.map.adam_step_rows(rows, lrs, cfg.adam_beta1, cfg.adam_beta2, cfg.adam_eps)
        self._constrain(rows)
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        return total, visible, pixels, full_views

    @torch.no_grad()
    def _constrain(self, rows: Tensor) -> None:
        cfg, g = self.cfg, self.map
        if rows.numel() == 0:
            return
        self._clamp_costs(rows)
        # (rows are distinct: index_select / index_copy_ do what t[rows] and t[rows] = ... do, faster)
        g.log_scales.index_copy_(0, rows, g.log_scales.index_select(0, rows).clamp(float(np.log(cfg.min_scale)),
                                                                                 float(np.log(cfg.max_scale))))
        a = g.anchors.index_select(0, rows)
        g.means.index_copy_(0, rows, torch.maximum(torch.minimum(g.means.index_select(0, rows), a + cfg.max_mean_shift),
                                                   a - cfg.max_mean_shift))
        q = g.quats.index_select(0, rows)
        g.quats.index_copy_(0, rows, q / q.norm(dim=1, keepdim=True).clamp_min(1e-12))

    @torch.no_grad()
    def _clamp_costs(self, rows: Tensor) -> None:
        """Costs within ``max_cost_shift`` of the measured cost, in [0, 1], and (estimator "votes")
        within the band of the Gaussian's votes (``evidence.estimate``)."""
        g, d = self.map, self.cfg.max_cost_shift
        a = g.cost_anchors.index_select(0, rows)
        lo = torch.maximum((a - d).clamp_min(0.0), g.cost_lo.index_select(0, rows).clamp_max(a))
        hi = torch.minimum((a + d).clamp_max(1.0), g.cost_hi.index_select(0, rows).clamp_min(a))
        g.costs.index_copy_(0, rows, torch.maximum(torch.minimum(g.costs.index_select(0, rows), hi), lo))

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
            # x = mean + M eps with M = R S: per output axis c, ((M_c0 e_0 + M_c1 e_1) + M_c2 e_2) + mean_c,
            # on CPU by spawn_cpu's numba loop over the samples, elsewhere on contiguous [n, k] planes
            # (the same float operations in the same order as on the [N, k, 3] layout, without its
            # 3-long broadcast loops), SAMPLE_BLOCK Gaussians at a time so that the planes stay in cache.
            s = g.log_scales.detach().exp()  # [N, 3]
            if use_numba(means):
                # The draws go into a buffer kept between calls (randn is empty + normal_: the same stream), so a
                # 100k-Gaussian map does not fault in ~10 MB of fresh pages per call after the heap was trimmed.
                buf = self._sample_eps
                if buf is None or buf.shape != (len(g), k, 3) or buf.dtype != means.dtype:
                    buf = self._sample_eps = torch.empty(len(g), k, 3, dtype=means.dtype)
                eps = buf.normal_(0.0, 1.0, generator=self._gen)
            else:
                eps = torch.randn(len(g), k, 3, generator=self._gen, device=self.device, dtype=means.dtype)
            if use_numba(eps) and eps.dtype == torch.float32:
                xyz = sample_affine_cpu(eps, g.quats.detach(), s, means)
            else:
                R = rotmat_entries(g.quats.detach())  # 9 x [N], row-major
                Mc = [(R[j] * s[:, j % 3])[:, None] for j in range(9)]  # 9 x [N, 1]: M = R S, row-major
                xyz = torch.empty_like(eps)  # [N, k, 3]
                B = max(1, min(SAMPLE_BLOCK, len(g)))
                e, acc, tmp = torch.empty(3, B, k, dtype=eps.dtype, device=eps.device), eps.new_empty(B, k), eps.new_empty(B, k)
                for a in range(0, len(g), B):
                    b = min(a + B, len(g))
                    eb, ab, tb = e[:, : b - a], acc[: b - a], tmp[: b - a]
                    eb.copy_(eps[a:b].permute(2, 0, 1))
                    for c in range(3):
                        torch.mul(eb[0], Mc[3 * c][a:b], out=ab)
                        for i in (1, 2):
                            ab += torch.mul(eb[i], Mc[3 * c + i][a:b], out=tb)
                        torch.add(means[a:b, c : c + 1], ab, out=xyz[a:b, :, c])
            xyz = xyz.reshape(-1, 3)
            costs = costs[:, None].expand(-1, k).reshape(-1)  # repeat_interleave(k) as one copy
            opac = opac[:, None].expand(-1, k).reshape(-1)
        return (
            xyz.float().cpu().numpy(),
            costs.float().cpu().numpy(),
            opac.float().cpu().numpy(),
        )
