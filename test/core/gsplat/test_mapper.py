"""GaussianMapper: capacity and eviction, sampling, masked optimisation, the time budget, the optimisation itself."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig
from splatblox_ros.core.gsplat import mapper as mapper_module
from splatblox_ros.core.gsplat.geometry import covariances
from splatblox_ros.core.gsplat.loss import cost_loss, ssim_map
from splatblox_ros.core.transforms import invert

from .synthetic import Scene


def _ground_frame(x0: float, rng: np.random.Generator, n: int = 32 * 1024):
    """Random ground points in a 20 m x 20 m patch ahead of a camera at x0, and that camera (sees the patch)."""
    pts = np.stack([x0 + 1.0 + 20.0 * rng.random(n), 20.0 * rng.random(n) - 10.0, np.zeros(n)], axis=1)
    scene = Scene(camera=CameraModel.from_fov(128, 96, 120.0), pitch_deg=35.0)
    T_oc = scene.T_odom_cam(scene.robot_pose(x0))
    img = np.full((96, 128), 0.3, dtype=np.float32)
    return pts.astype(np.float32), img, scene.camera, T_oc


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="max_gaussians"):
        GSplatConfig(max_gaussians=0)
    with pytest.raises(ValueError, match="max_scale"):
        GSplatConfig(min_scale=0.5, max_scale=0.1)
    with pytest.raises(ValueError, match="initial_opacity"):
        GSplatConfig(initial_opacity=1.0)
    with pytest.raises(ValueError, match="device"):
        GSplatConfig(device="tpu")
    assert dataclasses.asdict(GSplatConfig())["max_gaussians"] == 100_000


def test_cap_holds_at_100k_and_gaussians_in_view_survive(one_thread):
    cap = 100_000
    rng = np.random.default_rng(0)
    m = GaussianMapper(GSplatConfig(max_gaussians=cap))
    evicted = 0
    for i in range(8):  # the robot drives 10 m per frame: ~15-20k new voxels each
        frame = _ground_frame(10.0 * i, rng)
        if i == 7:
            T_cam_odom = invert(frame[3])
            intr = mapper_module.render_intrinsics(frame[2], m.cfg.render_width, m.cfg.render_height)
            in_view_keys = m.map.voxel_keys[m.in_view(T_cam_odom, intr)]
            assert in_view_keys.numel() > 0
        stats = m.integrate(frame[0], i, frame[1], frame[2], frame[3])
        assert len(m) <= cap and stats.n_gaussians == len(m)
        evicted += stats.n_evicted
    assert evicted > 0 and len(m) == cap
    assert in_view_keys.numel() + stats.n_spawned <= cap  # the test's premise: room for everything in view
    assert torch.isin(in_view_keys, m.map.voxel_keys).all()  # every Gaussian in view before the last scan is kept
    # Eviction took the patches farthest behind the camera first.
    assert float(m.map.means[:, 0].detach().min()) > 10.0


def test_eviction_prefers_far_out_of_view_then_least_recently_seen():
    m = GaussianMapper(GSplatConfig(max_gaussians=300, spawn_resolution=0.5, view_max_depth=50.0))
    cam = CameraModel.from_fov(64, 48, 60.0)
    T_oc = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=float)  # looks along +x
    img = np.full((48, 64), 0.5, dtype=np.float32)
    behind_near = np.stack(np.meshgrid(np.arange(-3.0, -1.0, 0.5), np.arange(-5, 5, 0.5), [0.25]), -1).reshape(-1, 3)
    behind_far = behind_near - [20.0, 0, 0]
    # Out of view (behind the camera) Gaussians: spawn them with a backward camera.
    T_back = T_oc.copy()
    T_back[:3, :3] = np.diag([-1, -1, 1]) @ T_oc[:3, :3]
    m.integrate(np.concatenate([behind_near, behind_far]).astype(np.float32), 1, img, cam, T_back)
    n_behind = len(m)
    ahead = np.stack(np.meshgrid(np.arange(4.0, 30.0, 0.5), np.arange(-2, 2, 0.5), [0.25]), -1).reshape(-1, 3)
    stats = m.integrate(ahead.astype(np.float32), 2, img, cam, T_oc)
    assert stats.n_evicted > 0 and len(m) == 300
    x = m.map.means[:, 0].detach().numpy()
    kept_far = int((x < -15).sum())
    kept_near = int(((x > -4) & (x < 0)).sum())
    assert kept_far < n_behind // 2 and (kept_near == n_behind // 2 or kept_far == 0)


def test_sample_points_statistics_and_means_only():
    cfg = GSplatConfig(samples_per_gaussian=10_000, max_scale=1.0)
    m = GaussianMapper(cfg)
    q = torch.tensor([[0.3, -0.2, 0.4, 0.85]])
    q = q / q.norm()
    s = torch.tensor([[0.4, 0.1, 0.2]])
    m.map.append(
        means=torch.tensor([[1.0, 2.0, 3.0], [-1.0, 0.0, 0.5]]), log_scales=torch.log(torch.cat([s, s * 0.5])),
        quats=torch.cat([q, q]), opacity_logits=torch.tensor([0.0, 1.0]), costs=torch.tensor([0.25, 0.75]),
        anchors=torch.zeros(2, 3), cost_anchors=torch.tensor([0.25, 0.75]), voxel_keys=torch.tensor([1, 2]), created_ns=torch.zeros(2, dtype=torch.int64),
        last_seen_ns=torch.zeros(2, dtype=torch.int64), obs_count=torch.ones(2, dtype=torch.int64),
    )
    xyz, cost, opac = m.sample_points(1.0)
    assert xyz.shape == (20_000, 3) and cost.shape == opac.shape == (20_000,)
    first = xyz[:10_000].astype(np.float64)
    cov = covariances(q.double(), s.double())[0].numpy()
    n = first.shape[0]
    sd = np.sqrt(np.diag(cov))
    np.testing.assert_allclose(first.mean(axis=0), [1.0, 2.0, 3.0], atol=float(5 * sd.max() / np.sqrt(n)))
    np.testing.assert_allclose(np.cov(first.T), cov, atol=5 * np.sqrt(2.0 / n) * float(np.max(np.diag(cov))))
    assert np.all(cost[:10_000] == 0.25) and np.all(cost[10_000:] == 0.75)
    np.testing.assert_allclose(opac[:10_000], 0.5) and np.testing.assert_allclose(opac[10_000:], 1 / (1 + np.exp(-1)), rtol=1e-6)
    means, cost0, _ = m.sample_points(0.0)
    assert np.array_equal(means, m.map.means.detach().numpy()) and np.array_equal(cost0, [0.25, 0.75])
    quarter, _, _ = m.sample_points(0.25)
    assert quarter.shape == (2 * 2_500, 3)
    with pytest.raises(ValueError, match="sample_fraction"):
        m.sample_points(1.5)


_FRAMES: dict = {}


def _scene_frames():
    """The synthetic sequence (6 frames, 0.5 m apart) and a held-out view between them, ray-cast once per session."""
    if not _FRAMES:
        scene = Scene(max_range=15.0)
        _FRAMES["frames"] = [scene.frame(float(x), stamp_ns=i * 100_000_000) for i, x in enumerate(np.arange(0.0, 3.0, 0.5))]
        _FRAMES["held_out"] = scene.frame(1.25, 0.2, 0.05)
    return _FRAMES["frames"], _FRAMES["held_out"]


def _scene_mapper(**overrides) -> tuple[GaussianMapper, tuple]:
    frames, held_out = _scene_frames()
    m = GaussianMapper(GSplatConfig(**overrides))
    for frame in frames:
        m.integrate(*frame)
    return m, held_out


def test_only_gaussians_seen_by_the_keyframes_are_updated(one_thread):
    # coverage_target 0.99: supported pixels fall short of it, so the opacities move too (only the
    # coverage term moves them); the "mean" estimator's band lets every visible cost move
    m, _ = _scene_mapper(max_iterations=2, keyframes_per_iteration=1, render_width=80, render_height=60, coverage_target=0.99,
                         cost_estimator="mean")
    # Gaussians no keyframe can see: far behind the cameras.
    n = 50
    far = torch.zeros(n, 3)
    far[:, 0] = -30.0
    far[:, 1] = torch.linspace(-2, 2, n)
    m.map.append(
        means=far, log_scales=torch.full((n, 3), -3.0), quats=torch.tensor([[0, 0, 0, 1.0]]).repeat(n, 1),
        opacity_logits=torch.zeros(n), costs=torch.full((n,), 0.5), anchors=far.clone(),
        cost_anchors=torch.full((n,), 0.5),
        voxel_keys=-torch.arange(1, n + 1), created_ns=torch.zeros(n, dtype=torch.int64),
        last_seen_ns=torch.zeros(n, dtype=torch.int64), obs_count=torch.ones(n, dtype=torch.int64),
    )
    before = {k: getattr(m.map, k).detach().clone() for k in ("means", "log_scales", "quats", "opacity_logits", "costs")}
    stats = m.optimise(budget_s=60.0)
    assert stats.iterations == 2 and stats.n_updated > 0
    for k, v in before.items():
        now = getattr(m.map, k).detach()
        assert torch.equal(now[-n:], v[-n:]), k
        assert not torch.equal(now[:-n], v[:-n]), k
    assert torch.all(m.map.adam_step[-n:] == 0) and m.map.adam_step[:-n].max() == 2


def test_optimise_fits_each_iteration_to_the_time_budget(monkeypatch, one_thread):
    """On a fake clock where a render takes time in proportion to the (Gaussian, pixel) pairs it
    enumerates, and a full view of the newest keyframe 1 s: with 0.2 s per call the mapper still
    optimises every call, on windows of the views, and stays within the budget; with room for full
    views it renders them; when not even the smallest window fits it runs nothing and says why."""
    m, _ = _scene_mapper(max_iterations=100, keyframes_per_iteration=2, render_width=80, render_height=60)
    clock = [0.0]
    monkeypatch.setattr(mapper_module.time, "perf_counter", lambda: clock[0])
    newest = m.keyframes[-1]
    with torch.no_grad():
        per_pair = 1.0 / m._render(newest.T_cam_odom, newest.intrinsics).n_candidates
    real_render = m._render
    renders: list[int] = []

    def slow_render(*args):
        out = real_render(*args)
        clock[0] += per_pair * out.n_candidates
        renders.append(int(out.cost.numel()))
        return out

    monkeypatch.setattr(m, "_render", slow_render)
    full = 80 * 60
    probe = m.optimise(budget_s=0.2)  # no rate measured yet: the first iteration probes a small window
    assert probe.iterations >= 1 and renders[0] < full and probe.time_ms <= 200.0 * 1.1, probe
    for _ in range(6):
        stats = m.optimise(budget_s=0.2)
        assert stats.iterations >= 1 and stats.stop == "budget" and stats.full_views == 0
        assert 0 < stats.pixels < stats.iterations * 2 * full  # windows, not whole views
        assert stats.time_ms <= 200.0 * 1.1, stats  # a full iteration (two views) would take over 1 s
    renders.clear()
    roomy = m.optimise(budget_s=30.0)  # about 15 iterations of two full views
    assert roomy.iterations >= 10 and roomy.full_views > 0 and full in renders
    assert roomy.time_ms <= 30_000.0 * 1.1, roomy
    tiny = m.optimise(budget_s=1e-6)  # less than one pair takes
    assert tiny.iterations == 0 and tiny.stop == "budget" and tiny.next_ms > 0.1  # what the smallest iteration needs
    assert m.optimise(budget_s=0.2).iterations >= 1  # the skipped call did not stop the optimisation
    none = m.optimise(budget_s=0.0)
    assert none.iterations == 0 and none.stop == "no_budget"


def test_a_map_denser_than_any_timed_render_still_gets_its_smallest_window(one_thread):
    """The growth cap on a window's pairs (``PAIRS_GROWTH`` x the most pairs any render timed) must not
    stop the optimisation: a map that outgrew its first timed renders (here: the model has timed only
    a few pairs, and even the smallest window holds more) still runs its smallest window when the time
    allows it, and then knows the denser map. Before, such a mapper ran nothing call after call (the
    bag e2e: 16 of 69 updates)."""
    # thick Gaussians (min_scale 0.15 m): many pairs per pixel, more than twice the map in a smallest window
    m, _ = _scene_mapper(max_iterations=3, keyframes_per_iteration=1, render_width=80, render_height=60, min_scale=0.15,
                         isotropic_scale=0.15)
    assert m.optimise(budget_s=60.0).iterations == 3  # the probe and two more: the model has rates
    cm = m.cost_model
    sat, centres = m._work_table(m.keyframes[-1])
    w, h = m._window_sizes()[-1]
    densest = float(sat[-1, -1]) * w * h / (80 * 60)  # the smallest window's pairs at the mean density
    cm.max_pairs = 1.0
    assert mapper_module.PAIRS_GROWTH * max(cm.max_pairs, len(m)) < densest  # the cap rules out every window
    stats = m.optimise(budget_s=60.0)
    assert stats.iterations == 3 and stats.stop == "max_iterations", stats
    assert cm.max_pairs > mapper_module.PAIRS_GROWTH * len(m)  # it timed a window above the old cap


def test_optimise_says_when_no_gaussian_is_in_view(one_thread):
    rng = np.random.default_rng(3)
    m = GaussianMapper(GSplatConfig(render_width=64, render_height=48))
    pts, img, cam, T_oc = _ground_frame(0.0, rng, n=4000)
    m.integrate(pts, 0, img, cam, T_oc)
    assert m.optimise(budget_s=10.0).iterations >= 1
    with torch.no_grad():
        m.map.means += torch.tensor([0.0, 0.0, 500.0])  # the whole map far above the camera
    stats = m.optimise(budget_s=10.0)
    assert stats.iterations == 0 and stats.stop == "nothing_in_view"


def test_loss_ignores_invalid_pixels_and_ssim_of_identical_images_is_one():
    g = torch.Generator().manual_seed(0)
    img = torch.rand(30, 40, generator=g)
    assert torch.allclose(ssim_map(img, img), torch.ones(30, 40))
    target = torch.rand(30, 40, generator=g)
    valid = torch.zeros(30, 40, dtype=torch.bool)
    valid[5:25, 5:30] = True
    loss, l1, ssim = cost_loss(img, target, valid)
    other = torch.where(valid, target, torch.rand(30, 40, generator=g))
    loss2, _, _ = cost_loss(img, other, valid)
    assert float(loss) == pytest.approx(float(loss2), rel=1e-6)
    assert float(l1) == pytest.approx(float((img - target).abs()[valid].mean()), rel=1e-6)
    assert float(cost_loss(target, target, valid)[0]) == pytest.approx(0.0, abs=1e-6)



def test_optimisation_reduces_held_out_loss_and_matches_segmentation(one_thread):
    """On the synthetic scene: held-out keyframe loss falls >= 30 % from the spawned state; rendered MAE < 0.1;
    and what the optimiser could trade for it does not fall: the held-out view's covered pixels
    (alpha >= 0.5, at most 1 % fewer), the mean alpha of its LiDAR-supported pixels (at most 0.01
    lower) and the opacity of every lethal Gaussian (at most 1 % lower)."""
    m, held_out = _scene_mapper(max_iterations=50)
    lethal = m.map.cost_anchors >= 0.9
    opacity = m.map.opacities.detach().clone()
    before = m.view_loss(held_out[2], held_out[3], held_out[4], held_out[0])
    stats = m.optimise(budget_s=600.0)
    assert stats.iterations == 50 and stats.loss_last < stats.loss_first
    after = m.view_loss(held_out[2], held_out[3], held_out[4], held_out[0])
    assert after["loss"] <= 0.7 * before["loss"], (before, after)
    assert after["mae"] < 0.1
    assert before["n_valid"] > 0.5 * m.cfg.render_width * m.cfg.render_height
    assert before["n_support"] > 1000  # the scan hits the view (the coverage figures mean something)
    assert after["n_covered"] >= 0.99 * before["n_covered"], (before, after)
    assert after["support_alpha"] >= before["support_alpha"] - 0.01, (before, after)
    assert lethal.sum() > 100 and float((m.map.opacities.detach()[lethal] / opacity[lethal]).min()) >= 0.99


def _old_cost_loss(rendered, target, valid, alpha):
    """The loss before issue #16 (the uncovered share 1 - alpha shows the target): its minimiser is a faded map."""
    rendered = rendered + (1.0 - alpha) * torch.where(valid, target, torch.zeros_like(target))
    n = valid.sum().clamp_min(1)
    filled = torch.where(valid, target, rendered.detach())
    l1 = ((rendered - filled).abs() * valid).sum() / n
    return l1 + 1.0 - (ssim_map(rendered, filled) * valid).sum() / n


def _disagreeing_mapper():
    """The synthetic scene's mapper (80 x 60) whose keyframes' targets are then replaced by costs it
    cannot fit within ``max_cost_shift``: 1 - target plus seeded noise (sd 0.1), clipped to [0, 1]."""
    m, _ = _scene_mapper(max_iterations=15, render_width=80, render_height=60)
    rng = np.random.default_rng(16)
    for kf in m.keyframes:
        noise = torch.from_numpy(rng.normal(0.0, 0.1, kf.target.shape).astype(np.float32))
        kf.target = torch.where(kf.valid, (1.0 - kf.target + noise).clamp(0.0, 1.0), torch.zeros_like(kf.target))
    return m


def test_fading_the_map_lowers_the_old_loss_but_not_the_new_one(one_thread):
    """The trivial minimiser: on the synthetic scene's newest keyframe, every opacity scaled by 0.1
    and by 1e-4 (all but gone). The old loss (uncovered shares show the target) falls, to 0 for the
    gone map; the shipped one (alpha-normalised cost + LiDAR coverage) rises, to at least
    coverage_weight * coverage_target for the gone map."""
    m, _ = _scene_mapper(render_width=80, render_height=60)
    kf = m.keyframes[-1]
    opacity = m.map.opacities.detach().clone()
    old, new = [], []
    with torch.no_grad():
        for f in (1.0, 0.1, 1e-4):
            m.map.opacity_logits.copy_(torch.logit(f * opacity))
            out = m._render(kf.T_cam_odom, kf.intrinsics)
            old.append(float(_old_cost_loss(out.cost, kf.target, kf.valid, out.alpha)))
            new.append(float(m._loss(out, kf.target, kf.valid, kf.support)[0]))
    assert old[1] < 0.5 * old[0] and old[2] < 1e-3, old  # the old loss's way out
    assert new[1] > 2.0 * new[0] and new[2] >= 0.99 * m.cfg.coverage_weight * m.cfg.coverage_target > 5 * new[0], new


def test_optimisation_does_not_fade_the_map_when_the_camera_disagrees(one_thread):
    """Targets the costs cannot follow (see ``_disagreeing_mapper``): 15 iterations keep the coverage
    of every keyframe's LiDAR-supported pixels (mean alpha at most 0.01 lower, pixels of alpha >= 0.5
    at most 1 % fewer) and every lethal Gaussian's opacity (at most 1 % lower). With the loss before
    issue #16 (and opacity in it, no coverage term) the same run fails: support alpha 0.984 -> 0.970
    on the first keyframe, lethal opacities down to 0.88x (5 % of them below 0.9x)."""
    m = _disagreeing_mapper()
    lethal = m.map.cost_anchors >= 0.9
    opacity = m.map.opacities.detach().clone()

    def coverage():
        with torch.no_grad():
            outs = [m._render(kf.T_cam_odom, kf.intrinsics).alpha[kf.support] for kf in m.keyframes]
        return [float(a.mean()) for a in outs], [int((a >= 0.5).sum()) for a in outs]

    alpha0, n0 = coverage()
    assert m.optimise(budget_s=600.0).iterations == 15
    alpha1, n1 = coverage()
    for a0, a1, c0, c1 in zip(alpha0, alpha1, n0, n1):
        assert a1 >= a0 - 0.01 and c1 >= 0.99 * c0, (alpha0, alpha1, n0, n1)
    ratio = m.map.opacities.detach()[lethal] / opacity[lethal]
    assert lethal.sum() > 100 and float(ratio.min()) >= 0.99, float(ratio.min())


def test_optimised_costs_stay_within_max_cost_shift_of_the_measured_cost(one_thread):
    """Blending may ask a Gaussian for another class's cost; the optimisation refines costs only
    within ``max_cost_shift`` of what the Gaussian's LiDAR points measured in the cost images."""
    m, _ = _scene_mapper(max_iterations=20, max_cost_shift=0.1, cost_estimator="mean")
    measured = m.map.cost_anchors.clone()
    assert torch.equal(measured, m.map.costs.detach())  # spawned and re-observed: cost = measurement
    free, _ = _scene_mapper(max_iterations=20, max_cost_shift=1.0, cost_estimator="mean")
    m.optimise(budget_s=600.0)
    free.optimise(budget_s=600.0)
    shift = (m.map.costs.detach() - m.map.cost_anchors).abs()
    assert float(shift.max()) <= 0.1 + 1e-6 and float(shift.max()) > 0.05  # refined, within the band
    assert float((free.map.costs.detach() - free.map.cost_anchors).abs().max()) > 0.1  # the band is what held it
    with pytest.raises(ValueError, match="max_cost_shift"):
        GSplatConfig(max_cost_shift=1.5)
