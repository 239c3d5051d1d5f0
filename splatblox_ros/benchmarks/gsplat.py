"""Gaussian splat core benchmarks (issue #5), with 100k Gaussians in the map, on the configured device.

The map is filled directly with 100k flat ground Gaussians (0.1 m apart, as spawning makes them)
around and ahead of a forward-looking camera; scans are an OS1-32-like 32 x 1024 sweep that hits
flat ground below the horizon and a 15 m cylinder of "vegetation" above it.

Issue #22's acceptance is machine-independent: spawn, sampling and the whole mapper update
(``gsplat_mapper.update_100k_gaussians``) take the machine-speed unit (:func:`machine_unit`, one
1024 x 1024 x 1024 float32 matmul on one thread) as their reference, so their ``ratio`` is their
time in units, timed alternately with them in the same run.
"""

from __future__ import annotations

import numpy as np

from splatblox_ros.benchmarks import benchmark

N_GAUSSIANS = 100_000
UNIT_REFERENCE = "the machine-speed unit: one 1024 x 1024 x 1024 float32 torch matmul on one thread (issue #22)"
# Camera optical frame in odom for a robot at x, camera 0.7 m up, looking along +x, pitched down 12 deg.
_PITCH = np.radians(12.0)


def _T_odom_cam(x: float) -> np.ndarray:
    R_base_optical = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)
    R_pitch = np.array([[np.cos(_PITCH), 0, np.sin(_PITCH)], [0, 1, 0], [-np.sin(_PITCH), 0, np.cos(_PITCH)]])
    T = np.eye(4)
    T[:3, :3] = R_pitch @ R_base_optical
    T[:3, 3] = [x, 0.0, 0.7]
    return T


def _os1_scan(x: float, rng: np.random.Generator) -> np.ndarray:
    """[32768, 3] float32 odom points of a 32 x 1024 scan from a LiDAR 0.8 m above (x, 0)."""
    el = np.radians(np.linspace(-16.6, 16.6, 32))[:, None]
    az = np.linspace(-np.pi, np.pi, 1024, endpoint=False)[None, :]
    h, wall = 0.8, 15.0
    rng_ground = h / np.maximum(np.sin(-el), 1e-6)
    r = np.where(el < -0.01, np.minimum(rng_ground * np.cos(el), wall), wall) * np.ones_like(az)
    z = np.where(el < -0.01, np.where(rng_ground * np.cos(el) < wall, 0.0, h + wall * np.tan(el)), h + wall * np.tan(el))
    z = z * np.ones_like(az)
    pts = np.stack([x + r * np.cos(az), r * np.sin(az), z], axis=-1).reshape(-1, 3)
    return (pts + rng.normal(0.0, 0.01, pts.shape)).astype(np.float32)


def machine_unit():
    """The machine-speed unit of issue #22 as a callable: one 1024^3 float32 ``torch.matmul`` on one
    thread (41.9 ms on an AMD EPYC host). Operands are made once; the thread count is set to 1
    inside the call and restored after it."""
    import torch

    g = torch.Generator().manual_seed(0)
    a = torch.rand(1024, 1024, generator=g)
    b = torch.rand(1024, 1024, generator=g)

    def unit():
        n = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return torch.matmul(a, b)
        finally:
            torch.set_num_threads(n)

    return unit


def _filled_mapper(device: str = "cpu", **overrides):
    import torch

    from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig

    m = GaussianMapper(GSplatConfig(device=device, **overrides))
    side = int(np.ceil(np.sqrt(N_GAUSSIANS)))
    gx, gy = np.meshgrid(np.arange(side) * 0.1 - 5.0, np.arange(side) * 0.1 - side * 0.05)
    means = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1)[:N_GAUSSIANS]
    g = torch.Generator().manual_seed(0)
    n = means.shape[0]
    means_t = torch.from_numpy(means).float() + 0.01 * torch.randn(n, 3, generator=g)
    m.map.append(
        means=means_t,
        log_scales=torch.log(torch.tensor([[0.06, 0.06, 0.01]]).repeat(n, 1)),
        quats=torch.tensor([[0.0, 0.0, 0.0, 1.0]]).repeat(n, 1) + 0.05 * torch.randn(n, 4, generator=g),
        opacity_logits=torch.full((n,), 0.5),
        costs=(costs := torch.rand(n, generator=g)),
        anchors=means_t.clone(),
        cost_anchors=costs.clone(),
        voxel_keys=torch.arange(n, dtype=torch.int64) - 10 * n,  # keys no scan voxel uses
        created_ns=torch.zeros(n, dtype=torch.int64),
        last_seen_ns=torch.zeros(n, dtype=torch.int64),
        obs_count=torch.ones(n, dtype=torch.int64),
    )
    return m


def _camera_and_cost():
    from splatblox_ros.core.camera import CameraModel

    cam = CameraModel.from_fov(640, 480, 90.0, D=(-0.05, 0.01, 0.0, 0.0, 0.0))
    v = np.arange(480, dtype=np.float32)[:, None] * np.ones((1, 640), dtype=np.float32)
    cost = np.clip(v / 480.0, 0, 1).astype(np.float32)
    cost[:120] = np.nan  # sky
    return cam, cost


@benchmark("gsplat.spawn_os1_scan_100k", reference=UNIT_REFERENCE, target_ms=60.0, repeats=15)
def _spawn():
    m = _filled_mapper()
    cam, cost = _camera_and_cost()
    rng = np.random.default_rng(0)
    scans = [(_os1_scan(3.0 * i, rng), _T_odom_cam(3.0 * i)) for i in range(40)]
    state = {"i": 0}

    def run():  # a new position each call: new voxels to spawn, old ones evicted at the cap
        pts, T = scans[state["i"] % len(scans)]
        state["i"] += 1
        m.integrate(pts, state["i"], cost, cam, T)

    return run, machine_unit()


def _optimise_setup(device: str):
    import torch

    from splatblox_ros.core.gsplat.keyframes import make_keyframe, render_intrinsics

    m = _filled_mapper(device, max_iterations=1, keyframes_per_iteration=1)
    cam, cost = _camera_and_cost()
    T = _T_odom_cam(0.0)
    m.keyframes.append(make_keyframe(m._resampler(cost, cam), T, render_intrinsics(cam, 160, 120), 0, m.device))
    kf = m.keyframes[-1]

    def sync():
        if m.device.type == "cuda":
            torch.cuda.synchronize()

    def run():
        m.optimise(budget_s=1e9)
        sync()

    def reference():
        with torch.no_grad():
            m._render(kf.T_cam_odom, kf.intrinsics)
        sync()

    return run, reference


@benchmark("gsplat.optimise_iteration_160x120_100k", reference="a forward render alone (no gradients)",
           target_ms=300.0, repeats=10)
def _optimise():
    return _optimise_setup("cpu")


@benchmark("gsplat.sample_points_fraction1_100k", reference=UNIT_REFERENCE, target_ms=60.0, repeats=15)
def _sample():
    m = _filled_mapper()
    return (lambda: m.sample_points(1.0)), machine_unit()


def _cuda_available() -> bool:
    import torch

    return torch.cuda.is_available()


if _cuda_available():

    @benchmark("gsplat.optimise_iteration_160x120_100k_cuda", reference="a forward render alone (no gradients), CUDA",
               target_ms=300.0, repeats=20)
    def _optimise_cuda():
        return _optimise_setup("cuda")
