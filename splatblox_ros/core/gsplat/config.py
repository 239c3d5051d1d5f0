"""Configuration of the Gaussian splat mapper (issue #5): one frozen dataclass, units in comments."""

from __future__ import annotations

from dataclasses import dataclass

from splatblox_ros.core.checks import check_range


@dataclass(frozen=True)
class GSplatConfig:
    """Every parameter of the Gaussian map, its spawning, rendering and online optimisation.

    The gsplat mapper node declares one ROS parameter per field (same names, same units).
    """

    # --- compute
    device: str = "cpu"  # torch device: "cpu", "cuda", "cuda:0", ...
    num_threads: int = 1  # torch intra-op threads set at start-up (0: torch's default). 1 by default: the graph runs several
    # processes on few cores, and two contending torch threads ran the splat stages 5-20x slower here
    seed: int = 0  # seed of the random keyframe choice and of point sampling

    # --- map capacity
    max_gaussians: int = 100_000  # [count] active Gaussians at most (the paper's budget)
    view_margin: float = 0.2  # [fraction of the image size] border around the image that still counts as "in view" for eviction
    view_max_depth: float = 30.0  # [m] Gaussians farther than this along the optical axis count as out of view for eviction

    # --- spawning
    spawn_resolution: float = 0.1  # [m] voxel size of the spatial hash: at most one Gaussian spawned per voxel
    min_scale: float = 0.01  # [m] smallest Gaussian standard deviation along any axis
    max_scale: float = 0.3  # [m] largest Gaussian standard deviation along any axis
    pca_min_points: int = 4  # [count] fewer LiDAR points in the 3x3x3-voxel neighbourhood -> isotropic Gaussian
    isotropic_scale: float = 0.05  # [m] standard deviation of a Gaussian with too few neighbours for PCA
    initial_opacity: float = 0.8  # opacity of a freshly spawned Gaussian of cost 1, in (0, 1)
    opacity_cost_weight: float = 0.5  # [0, 1] initial opacity = initial_opacity * (1 - w + w * cost) (the paper's alpha_i weighted by c_i)
    cost_count_cap: int = 20  # [count] the past weighs at most this many observations (estimator "mean": points; "votes": views)
    # Cost estimator of a Gaussian from its views (docs/gsplat.md): "votes" = median of per-view binned
    # votes (evidence.py; the optimisation stays within the votes' 0.4-0.6 quantile band), "mean" =
    # running mean of the points' costs (before issue #16).
    cost_estimator: str = "votes"
    cost_bins: int = 20  # [count] cost bins of the votes (width 1 / cost_bins)
    # A Gaussian whose views saw its LiDAR points on unknown pixels (NaN cost, or weight 0: what the
    # segmenter could not name) in more than this share of them is "unnamed": its sampled points carry
    # no cost, so its cells fall back to the LiDAR (1: off). Its few named views are then the suspect
    # ones: an object the camera cannot name (a fence, a grey rock) gets a cost only from views where
    # it hid behind vegetation or lay at a silhouette, and would take the vegetation's cost from them.
    max_unnamed_share: float = 0.5

    # --- rendering (undistorted pinhole at the render resolution)
    render_width: int = 160  # [px] width of rendered and keyframe cost images
    render_height: int = 120  # [px] height of rendered and keyframe cost images
    near_plane: float = 0.1  # [m] Gaussians closer to the camera than this are not rendered
    far_plane: float = 60.0  # [m] Gaussians farther from the camera than this are not rendered
    sigma_cutoff: float = 3.0  # [standard deviations] footprint of a Gaussian on screen
    screen_dilation: float = 0.3  # [px^2] added to the diagonal of every 2D covariance (anti-aliasing)
    min_alpha: float = 1.0 / 255.0  # alpha below this is skipped when compositing
    max_alpha: float = 0.99  # alpha is clamped to this
    min_transmittance: float = 1e-4  # compositing stops at a pixel once transmittance would fall below this
    # Compositing of CPU renders: "numba" (the numba kernels, core/gsplat/rasterize_cpu.py), "torch"
    # (the pure-torch pairs, as on CUDA), "auto" (numba where it imports, else torch). CUDA renders use torch.
    rasterizer: str = "auto"

    # --- keyframes and optimisation
    keyframe_translation: float = 0.5  # [m] camera motion since the last keyframe that makes a new one
    keyframe_rotation_deg: float = 15.0  # [deg] camera rotation since the last keyframe that makes a new one
    max_keyframes: int = 16  # [count] keyframe store size; the oldest is dropped
    keyframes_per_iteration: int = 2  # [count] newest keyframe plus (this - 1) random older ones per iteration
    max_iterations: int = 10  # [count] optimisation iterations per update at most
    update_budget_s: float = 0.2  # [s] default time budget of one optimise() call (the node's YAML default too)
    lr_means: float = 1e-3  # [m] Adam step on positions (small: LiDAR fixes the geometry)
    lr_log_scales: float = 5e-3  # Adam step on log standard deviations
    lr_quats: float = 1e-3  # Adam step on (unnormalised) quaternions
    lr_opacity: float = 5e-2  # Adam step on opacity logits
    lr_cost: float = 2.5e-2  # Adam step on costs
    max_mean_shift: float = 0.1  # [m] a Gaussian's mean stays within this distance (per axis) of where it spawned
    # a Gaussian's optimised cost stays within this of the cost its LiDAR points measured (1: free).
    # Blending moves costs across class boundaries (a grass Gaussian whose footprint covers a tree
    # behind it is asked for the tree's cost): 0.1 keeps the 0.75 vegetation class below the 0.9
    # lethal threshold and obstacles (1.0) above it, while the optimisation still refines within.
    max_cost_shift: float = 0.1
    # Coverage: every pixel a keyframe's LiDAR points hit (on a known cost) should be covered to at
    # least coverage_target; the shortfall, weighted by coverage_weight, is added to the cost loss
    # (which compares the alpha-normalised cost and so cannot be lowered by fading; docs/gsplat.md).
    coverage_target: float = 0.9  # [accumulated alpha, (0, 1)] coverage asked of LiDAR-supported pixels
    coverage_weight: float = 1.0  # [0, 100] weight of the coverage shortfall in the loss (0: off)
    adam_beta1: float = 0.9  # Adam first-moment decay
    adam_beta2: float = 0.999  # Adam second-moment decay
    adam_eps: float = 1e-15  # Adam denominator epsilon

    # --- Gaussians to points
    samples_per_gaussian: int = 8  # [count] points drawn per Gaussian at sample_fraction 1

    def __post_init__(self) -> None:
        if not isinstance(self.device, str) or not (self.device == "cpu" or self.device.startswith("cuda")):
            raise ValueError(f"device must be 'cpu' or 'cuda[:N]', got {self.device!r}")
        check_range("num_threads", self.num_threads, 0, 256)
        check_range("max_gaussians", self.max_gaussians, 1, 100_000_000)
        check_range("view_margin", self.view_margin, 0.0, 10.0)
        check_range("view_max_depth", self.view_max_depth, 0.0, 1e6, lo_open=True)
        check_range("spawn_resolution", self.spawn_resolution, 0.001, 10.0)
        check_range("min_scale", self.min_scale, 0.0, 10.0, lo_open=True)
        check_range("max_scale", self.max_scale, self.min_scale, 100.0)
        check_range("pca_min_points", self.pca_min_points, 3, 10_000)
        check_range("isotropic_scale", self.isotropic_scale, self.min_scale, self.max_scale)
        check_range("initial_opacity", self.initial_opacity, 0.0, 1.0, lo_open=True, hi_open=True)
        check_range("opacity_cost_weight", self.opacity_cost_weight, 0.0, 1.0)
        check_range("cost_count_cap", self.cost_count_cap, 1, 1_000_000)
        if self.cost_estimator not in ("votes", "mean"):
            raise ValueError(f"cost_estimator must be 'votes' or 'mean', got {self.cost_estimator!r}")
        check_range("cost_bins", self.cost_bins, 2, 1000)
        check_range("max_unnamed_share", self.max_unnamed_share, 0.0, 1.0)
        check_range("render_width", self.render_width, 4, 8192)
        check_range("render_height", self.render_height, 4, 8192)
        check_range("near_plane", self.near_plane, 0.0, 100.0, lo_open=True)
        check_range("far_plane", self.far_plane, self.near_plane, 1e6, lo_open=True)
        check_range("sigma_cutoff", self.sigma_cutoff, 1.0, 10.0)
        check_range("screen_dilation", self.screen_dilation, 0.0, 100.0)
        check_range("min_alpha", self.min_alpha, 0.0, 0.5)
        check_range("max_alpha", self.max_alpha, 0.5, 1.0, hi_open=True)
        check_range("min_transmittance", self.min_transmittance, 0.0, 0.5)
        if self.rasterizer not in ("auto", "torch", "numba"):
            raise ValueError(f"rasterizer must be 'auto', 'torch' or 'numba', got {self.rasterizer!r}")
        check_range("keyframe_translation", self.keyframe_translation, 0.0, 1e3)
        check_range("keyframe_rotation_deg", self.keyframe_rotation_deg, 0.0, 180.0)
        check_range("max_keyframes", self.max_keyframes, 1, 10_000)
        check_range("keyframes_per_iteration", self.keyframes_per_iteration, 1, self.max_keyframes)
        check_range("max_iterations", self.max_iterations, 0, 100_000)
        check_range("update_budget_s", self.update_budget_s, 0.0, 3600.0)
        for name in ("lr_means", "lr_log_scales", "lr_quats", "lr_opacity", "lr_cost"):
            check_range(name, getattr(self, name), 0.0, 10.0)
        check_range("max_mean_shift", self.max_mean_shift, 0.0, 10.0)
        check_range("max_cost_shift", self.max_cost_shift, 0.0, 1.0)
        check_range("coverage_target", self.coverage_target, 0.0, 1.0, lo_open=True, hi_open=True)
        check_range("coverage_weight", self.coverage_weight, 0.0, 100.0)
        check_range("adam_beta1", self.adam_beta1, 0.0, 1.0, hi_open=True)
        check_range("adam_beta2", self.adam_beta2, 0.0, 1.0, hi_open=True)
        check_range("adam_eps", self.adam_eps, 0.0, 1.0, lo_open=True)
        check_range("samples_per_gaussian", self.samples_per_gaussian, 1, 10_000)
