"""The MPPI core's speed-ups give the outputs of the code they replaced.

Each reference below is a copy of the implementation before the speed-up (kept here only, as the
slow, obvious twin); inputs are costmaps the code under test did not make: random obstacle fields
inflated the Nav2 way with unknown patches, and a simulator box world seen by a geometric sensor.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from splatblox_ros.core.costmap import UNKNOWN
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi import ALL_CRITICS, Goal, MppiConfig, MppiController, RobotState, replace_nested
from splatblox_ros.core.mppi.costmap_view import CostmapView, _bin_kernels
from splatblox_ros.core.mppi.critics import CRITICS, CriticData
from splatblox_ros.core.mppi.models import make_motion_model
from splatblox_ros.core.robot import load_robot
from test.core.mppi import scenes

JACKAL = load_robot("jackal")
GHOST = load_robot("ghost")


# ------------------------------------------------------------------------------------ references
def footprint_max_reference(grid: Grid2D, footprint: np.ndarray, unknown_cost: int, yaw_bins: int) -> np.ndarray:
    """[K, rows+2, cols+2] uint8: the per-bin grey dilations as ``CostmapView`` built them before
    the row-run version (one ``cv2.dilate`` per bin)."""
    sym = CostmapView._half_turn_symmetric(np.asarray(footprint, np.float64))
    span = (np.pi if sym else 2 * np.pi) / yaw_bins
    eff = np.where(grid.data == UNKNOWN, np.uint8(unknown_cost), grid.data).astype(np.uint8)
    rows, cols = grid.shape
    kernels = _bin_kernels(tuple(np.asarray(footprint, np.float64).ravel()), float(grid.resolution), yaw_bins, span)
    m = kernels[0].shape[0] // 2
    big = np.pad(eff, m + 1, constant_values=unknown_cost)
    stack = []
    for kern in kernels:
        dil = cv2.dilate(big, kern, borderType=cv2.BORDER_CONSTANT, borderValue=unknown_cost)
        stack.append(dil[m : m + rows + 2, m : m + cols + 2])
    return np.stack(stack)


# ---------------------------------------------------------------------------------------- inputs
def random_costmap(seed: int, size=(12.0, 9.0), res=0.05, inscribed=0.27, unknown_frac=0.1) -> Grid2D:
    """Nav2 costs of random lethal discs and boxes, with random unknown blobs (255)."""
    rng = np.random.default_rng(seed)
    g = Grid2D.centred((rng.uniform(-3, 3), rng.uniform(-3, 3)), size[0], size[1], res, fill=0, dtype=np.uint8)
    X, Y = g.cell_centres()
    x0, y0 = X.min(), Y.min()
    lethal = np.zeros(g.shape, bool)
    for _ in range(rng.integers(5, 25)):
        cx, cy = x0 + rng.uniform(0, size[0]), y0 + rng.uniform(0, size[1])
        if rng.random() < 0.5:
            lethal |= np.hypot(X - cx, Y - cy) <= rng.uniform(0.05, 0.6)
        else:
            lethal |= (np.abs(X - cx) <= rng.uniform(0.05, 1.0)) & (np.abs(Y - cy) <= rng.uniform(0.05, 0.3))
    unknown = np.zeros(g.shape, bool)
    for _ in range(rng.integers(0, 8)):
        cx, cy = x0 + rng.uniform(0, size[0]), y0 + rng.uniform(0, size[1])
        unknown |= np.hypot(X - cx, Y - cy) <= rng.uniform(0.1, 2.0) * unknown_frac * 10
    return scenes.costmap_from_lethal(lethal, g, inscribed, unknown)


def sim_costmap(robot=JACKAL) -> Grid2D:
    """A simulator box world's costmap seen from one place (occlusion unknown), 12 m window."""
    boxes = [("tree_trunk", (2.0, 0.5), (0.3, 0.3)), ("rock", (4.0, -1.5), (0.6, 0.2)), ("wall", (6.5, 1.0), (0.1, 2.0)),
             ("fence", (3.0, 2.5), (0.8, 0.25))]
    world = scenes.box_world(boxes, (-2.0, 10.0, -5.0, 5.0), robot, (0.0, 0.0, 0.0))
    return scenes.observed_window(scenes.world_costmap(world, robot), (0.3, 0.1), size=12.0)


COSTMAPS = [("random0", lambda: random_costmap(0)), ("random1", lambda: random_costmap(1, res=0.1)),
            ("random2", lambda: random_costmap(2, size=(5.0, 7.3), res=0.04, unknown_frac=0.3)),
            ("sim", sim_costmap)]


# ---------------------------------------------------------------------------------- costmap view
@pytest.mark.parametrize("name,make", COSTMAPS)
@pytest.mark.parametrize("robot,bins,unknown_cost", [(JACKAL, 16, 200), (GHOST, 16, 200), (GHOST, 36, 100),
                                                     (JACKAL, 5, 254), (GHOST, 1, 0)])
def test_footprint_max_equals_cv2_dilation(name, make, robot, bins, unknown_cost):
    grid = make()
    view = CostmapView(grid, robot.footprint_polygon(), unknown_cost, bins)
    ref = footprint_max_reference(grid, robot.footprint_polygon(), unknown_cost, bins)
    assert view.footprint_max.dtype == np.uint8 and view.footprint_max.shape == ref.shape
    assert np.array_equal(view.footprint_max, ref)
    assert np.array_equal(view.lowest_footprint_cost(), ref.min(axis=0)[1:-1, 1:-1])


def test_footprint_max_equals_cv2_dilation_asymmetric_footprint():
    """A footprint that is not half-turn symmetric (bins over a full turn), off-centre."""
    grid = random_costmap(5)
    poly = np.array([[0.6, 0.2], [-0.2, 0.3], [-0.3, -0.25], [0.5, -0.2]])
    view = CostmapView(grid, poly, 150, 12)
    assert np.array_equal(view.footprint_max, footprint_max_reference(grid, poly, 150, 12))


# --------------------------------------------------------------------------------- motion models
def constrain_reference(model, v: np.ndarray, v0: np.ndarray, dt: float) -> np.ndarray:
    """``MotionModel.constrain`` before the time-major version (in place, strided per step)."""
    model.clip_velocity(v)
    prev = np.clip(np.asarray(v0, np.float32), model.v_min, model.v_max)[:, None]
    step = (model.a_max * dt).astype(np.float32)[:, None]
    lo = np.empty((3, v.shape[2]), np.float32)
    hi = np.empty_like(lo)
    for t in range(v.shape[1]):
        np.subtract(prev, step, out=lo)
        np.add(prev, step, out=hi)
        vt = v[:, t]
        np.clip(vt, lo, hi, out=vt)
        prev = vt
    return v


def integrate_reference(model, x0: float, y0: float, yaw0: float, v: np.ndarray, dt: float):
    """``MotionModel.integrate`` before the per-step cumulative sums (numpy's cumsum along axis 0)."""
    vx, vy, wz = v[0], v[1], v[2]
    yaw = np.cumsum(wz, axis=0, dtype=np.float32)
    yaw *= np.float32(dt)
    yaw += np.float32(yaw0)
    yaw_prev = np.empty_like(yaw)
    yaw_prev[0] = yaw0
    yaw_prev[1:] = yaw[:-1]
    c = np.cos(yaw_prev)
    s = np.sin(yaw_prev)
    dx = vx * c
    dy = vx * s
    if model.holonomic:
        dx -= vy * s
        dy += vy * c
    x = np.cumsum(dx, axis=0, out=dx)
    x *= np.float32(dt)
    x += np.float32(x0)
    y = np.cumsum(dy, axis=0, out=dy)
    y *= np.float32(dt)
    y += np.float32(y0)
    return x, y, yaw


def sampled_controls(seed: int, T: int, B: int, dtype=np.float32) -> np.ndarray:
    """[3, T, B] noisy control sequences around a smooth mean, some far outside the limits."""
    rng = np.random.default_rng(seed)
    mean = np.stack([np.linspace(0.0, 1.2, T), 0.3 * np.sin(np.linspace(0, 3, T)), np.linspace(-0.5, 0.8, T)])
    return (mean[:, :, None] + rng.normal(0.0, [[[0.6]], [[0.4]], [[1.5]]], (3, T, B))).astype(dtype)


@pytest.mark.parametrize("robot", [JACKAL, GHOST])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("T,B", [(56, 2000), (1, 7), (13, 1)])
def test_motion_model_constrain_and_integrate_equal_reference(robot, dtype, T, B):
    for name in ("diff_drive", "omni"):
        model = make_motion_model(name, robot.limits)
        v = sampled_controls(T * B + len(name), T, B, dtype)
        v0 = np.array([0.4, -0.1, 0.3], np.float32)
        got = model.constrain(v.copy(), v0, 0.05)
        ref = constrain_reference(model, v.copy(), v0, 0.05)
        assert got.dtype == ref.dtype and np.array_equal(got, ref)
        for pose in [(1.5, -2.0, 0.3), (np.float64(-40.2), np.float64(13.1), np.float64(-3.1))]:
            out = model.integrate(*pose, ref, 0.05)
            exp = integrate_reference(model, *pose, ref.copy(), 0.05)
            for a, b in zip(out, exp):
                assert a.dtype == b.dtype and np.array_equal(a, b)


# ------------------------------------------------------------------------------- yaw bins, critics
@pytest.mark.parametrize("bins", [16, 36, 5, 1])
def test_yaw_bin_equals_integer_remainder(bins):
    view = CostmapView(random_costmap(3, size=(2.0, 2.0)), GHOST.footprint_polygon(), 200, bins)
    rng = np.random.default_rng(bins)
    yaw = np.concatenate([rng.uniform(-7, 7, 5000), rng.uniform(-1e4, 1e4, 500), [np.nan, np.inf, -np.inf, 0.0, -0.0],
                          np.arange(-2 * bins, 2 * bins + 1) * view._yaw_span * 0.5]).astype(np.float32)
    with np.errstate(invalid="ignore"):
        ref = np.floor(yaw * np.float32(1.0 / view._yaw_span) + np.float32(0.5)).astype(np.int32) % bins
        got = view.yaw_bin(yaw)
        assert got.dtype == np.int32 and np.array_equal(got, ref)
        one = np.float32(2.5)
        assert view.yaw_bin(one) == np.floor(one * np.float32(1.0 / view._yaw_span) + np.float32(0.5)).astype(np.int32) % bins
        assert view.yaw_bin(yaw.reshape(-1, 1)).shape == (len(yaw), 1)


def constraint_score_reference(critic, data) -> np.ndarray:
    """``ConstraintCritic.score`` before the in-place version."""
    m = data.model
    over = np.maximum(data.v[0] - m.v_max[0], 0) + np.maximum(m.v_min[0] - data.v[0], 0)
    if m.holonomic:
        over += np.maximum(np.abs(data.v[1]) - m.v_max[1], 0)
    return critic.weighted(over.sum(axis=0) * np.float32(data.model_dt))


@pytest.mark.parametrize("robot", [JACKAL, GHOST])
def test_constraint_critic_equals_reference(robot):
    cfg = MppiConfig()
    critic = CRITICS["constraint"](cfg.critic_config("constraint"), robot)
    view = CostmapView(random_costmap(4), robot.footprint_polygon(), 200, 16)
    for name in ("diff_drive", "omni"):
        model = make_motion_model(name, robot.limits)
        for dtype in (np.float32, np.float64):
            v = sampled_controls(7, 56, 500, dtype)  # unconstrained: beyond the limits
            x = y = yaw = np.zeros((56, 500), np.float32)
            data = CriticData(x, y, yaw, v, 0.05, (0.0, 0.0, 0.0), (1.0, 0.0, np.nan), True, 5.0, view, None, model)
            before = v.copy()
            got, ref = critic.score(data), constraint_score_reference(critic, data)
            assert got.dtype == ref.dtype and np.array_equal(got, ref) and np.array_equal(v, before)


# ------------------------------------------------------------------------------ closed loop
def _reference_controller(cfg, robot):
    """An ``MppiController`` whose speed-up sites run the references above: the motion model's
    constrain/integrate, the footprint lookups (cv2.dilate per bin, integer-remainder yaw bins) and
    the constraint critic."""

    class Reference(MppiController):
        @property
        def costmap(self):
            stale = self._view_stale
            view = MppiController.costmap.fget(self)
            if stale and view is not None and view.yaw_bins > 0:
                view.footprint_max = footprint_max_reference(view.grid, view.footprint, view.unknown_cost, view.yaw_bins)
                view._fp_flat = view.footprint_max.ravel()
                view.yaw_bin = lambda yaw, v=view: (
                    np.floor(yaw * np.float32(1.0 / v._yaw_span) + np.float32(0.5)).astype(np.int32) % v.yaw_bins)
            return view

    ctrl = Reference(cfg, robot)
    model = ctrl.model
    model.constrain = lambda v, v0, dt: constrain_reference(model, v, v0, dt)
    model.integrate = lambda x0, y0, yaw0, v, dt: integrate_reference(model, x0, y0, yaw0, v, dt)
    for critic in ctrl.critics:
        if critic.name == "constraint":
            critic.score = lambda data, c=critic: constraint_score_reference(c, data)
    return ctrl


@pytest.mark.parametrize("robot", [JACKAL, GHOST], ids=["jackal", "ghost"])
def test_controller_closed_loop_equals_reference(robot):
    """The same seeded MPPI follower, as shipped and with the reference implementations, driven in
    lock-step through a simulator box world with a fresh occluded costmap every other step: every
    command, near-collision mask and optimizer output is bit-identical (same noise, same float ops)."""

    cfg = replace_nested(MppiConfig(robot=robot.name), batch_size=300, critics=ALL_CRITICS)
    boxes = [("tree_trunk", (2.0, 0.4), (0.3, 0.3)), ("rock", (4.0, -1.2), (0.6, 0.2)), ("wall", (6.5, 1.2), (0.1, 1.5))]
    world = scenes.box_world(boxes, (-2.0, 10.0, -5.0, 5.0), robot, (0.0, 0.0, 0.0))
    truth = scenes.world_costmap(world, robot)
    new, ref = MppiController(cfg, robot), _reference_controller(cfg, robot)
    state = RobotState(0.0, 0.0, 0.0)
    for step in range(70):
        now = step * 50_000_000
        if step % 2 == 0:
            grid = scenes.observed_window(truth, (state.x, state.y), size=12.0)
            for c in (new, ref):
                c.set_costmap(grid, now)
            assert new._near is not None and np.array_equal(new._near, ref._near)
        if step == 0:
            for c in (new, ref):
                c.set_goal(Goal(8.5, -0.5))
        cmd, info = new.compute(state, now)
        cmd_r, info_r = ref.compute(state, now)
        assert np.array_equal(cmd, cmd_r) and info.state == info_r.state and info.reason == info_r.reason
        if new.last_result is not None:
            for f in ("sequence", "x", "y", "yaw", "costs", "weights"):
                assert np.array_equal(getattr(new.last_result, f), getattr(ref.last_result, f)), f
            assert np.array_equal(info.optimal_path, info_r.optimal_path)
        pose = new.model.step(state.pose, cmd, cfg.model_dt)
        state = RobotState(pose[0], pose[1], pose[2], cmd[0], cmd[1] if new.model.holonomic else 0.0, cmd[2], now)
    assert np.hypot(state.x, state.y) > 0.2 and new.state == ref.state  # it drove
