"""Unit tests of the MPPI core pieces: config validation, motion models, costmap lookups, path fields,
planner, critics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from splatblox_ros.core.costmap import LETHAL, UNKNOWN
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi import MppiConfig, MppiController, replace_nested
from splatblox_ros.core.mppi.config import PlannerConfig
from splatblox_ros.core.mppi.costmap_view import CostmapView
from splatblox_ros.core.mppi.critics import CRITICS, CriticData, make_critics
from splatblox_ros.core.mppi.critics.cost import CostCriticConfig
from splatblox_ros.core.mppi.models import DiffDrive, Omni, make_motion_model
from splatblox_ros.core.mppi.path import PathView, path_length, resample_path
from splatblox_ros.core.mppi.planner import GuidePlanner
from splatblox_ros.core.robot import load_robot
from test.core.mppi import scenes

JACKAL = load_robot("jackal")
GHOST = load_robot("ghost")


# ----------------------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"batch_size": 0}, "batch_size"),
        ({"temperature": 0.0}, "temperature"),
        ({"critics": ("cost", "nonsense")}, "critics"),
        ({"motion_model": "ackermann"}, "motion_model"),
        ({"cost__unknown_cost": 300}, "unknown_cost"),
        ({"planner__downsample": 0}, "downsample"),
        ({"freeze__freeze_time_s": -1.0}, "freeze_time_s"),
    ],
)
def test_config_rejects_bad_values_naming_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        replace_nested(MppiConfig(), **changes)


def test_every_critic_has_a_config_section_and_a_registered_class():
    cfg = replace_nested(MppiConfig(), critics=tuple(CRITICS))
    critics = make_critics(cfg)
    assert [c.name for c in critics] == list(CRITICS)
    assert len(CRITICS) == 9


# ----------------------------------------------------------------------------------------- models
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), v0=st.tuples(st.floats(-0.5, 1.0), st.floats(-0.5, 0.5), st.floats(-1.2, 1.2)))
def test_constrained_sequences_respect_velocity_and_acceleration_limits(seed, v0):
    for robot, cls in ((JACKAL, DiffDrive), (GHOST, Omni)):
        m = cls(robot.limits)
        dt = 0.05
        v = np.random.default_rng(seed).normal(0, 1.5, (3, 20, 64)).astype(np.float32)
        m.constrain(v, np.array(v0, np.float32), dt)
        assert (v >= m.v_min[:, None, None] - 1e-6).all() and (v <= m.v_max[:, None, None] + 1e-6).all()
        start = np.clip(np.array(v0, np.float32), m.v_min, m.v_max)[:, None, None]
        steps = np.diff(np.concatenate([np.broadcast_to(start, (3, 1, 64)), v], axis=1), axis=1)
        assert (np.abs(steps) <= m.a_max[:, None, None] * dt + 1e-5).all()
        if cls is DiffDrive:
            assert not v[1].any()


def test_integration_matches_arcs():
    m = make_motion_model("omni", GHOST.limits)
    T, dt = 200, 0.01
    v = np.zeros((3, T, 2), np.float32)
    v[0] = 0.5
    v[2, :, 1] = 0.5  # a circle of radius 1 m
    x, y, yaw = m.integrate(1.0, 2.0, 0.3, v, dt)
    assert x[-1, 0] == pytest.approx(1.0 + 1.0 * math.cos(0.3), abs=1e-4)
    assert y[-1, 0] == pytest.approx(2.0 + 1.0 * math.sin(0.3), abs=1e-4)
    # arc: chord from centre; endpoint on the circle of radius 1 about the centre
    cx, cy = 1.0 - math.sin(0.3), 2.0 + math.cos(0.3)
    assert math.hypot(x[-1, 1] - cx, y[-1, 1] - cy) == pytest.approx(1.0, abs=5e-3)
    assert yaw[-1, 1] == pytest.approx(0.3 + 1.0, abs=1e-5)
    v2 = np.zeros((3, T, 1), np.float32)
    v2[1] = 0.2  # omni sideways
    x2, y2, _ = m.integrate(0.0, 0.0, math.pi / 2, v2, dt)
    assert x2[-1, 0] == pytest.approx(-0.4, abs=1e-5) and y2[-1, 0] == pytest.approx(0.0, abs=1e-5)


# ---------------------------------------------------------------------------------- costmap view
def test_footprint_cost_matches_brute_force_rasterisation():
    rng = np.random.default_rng(3)
    g = Grid2D.centred((0.0, 0.0), 6.0, 6.0, 0.05, fill=0, dtype=np.uint8)
    g.data[:] = rng.integers(0, 200, g.shape).astype(np.uint8)
    g.data[rng.random(g.shape) < 0.01] = LETHAL
    view = CostmapView(g, GHOST.footprint_polygon(), unknown_cost=100, yaw_bins=36)
    poses = np.column_stack([rng.uniform(-1.5, 1.5, 60), rng.uniform(-1.5, 1.5, 60), rng.uniform(-np.pi, np.pi, 60)])
    _, fp = view.pose_cost(poses[:, 0], poses[:, 1], poses[:, 2])
    for p, got in zip(poses, fp):
        exact = scenes.footprint_cells(g, GHOST.footprint_polygon(), p).max()
        # the bin kernel covers its whole yaw span and the nearest cell centre: never below the exact cost
        assert got >= exact
        near = scenes.footprint_cells(g, GHOST.footprint_polygon() * 1.15, p).max()
        assert got <= near


def test_unknown_and_off_map_points_get_the_unknown_cost():
    g = Grid2D.centred((0.0, 0.0), 2.0, 2.0, 0.1, fill=0, dtype=np.uint8)
    g.data[5, 5] = UNKNOWN
    view = CostmapView(g, JACKAL.footprint_polygon(), unknown_cost=77, yaw_bins=0)
    x = np.array([g.xs()[5], 50.0, -50.0], np.float32)
    y = np.array([g.ys()[5], 0.0, 3.0], np.float32)
    assert view.centre_cost(view.flat_index(x, y)).tolist() == [77, 77, 77]


# ------------------------------------------------------------------------------------ path fields
def test_path_view_distance_and_nearest_index():
    g = Grid2D.centred((0.0, 0.0), 10.0, 10.0, 0.1, fill=0, dtype=np.uint8)
    pv = PathView(np.array([[-3.0, 0.0], [3.0, 0.0]]), 0.05, g)
    assert len(pv) == 121 and pv.length == pytest.approx(6.0, abs=1e-5)
    x = np.array([0.0, 1.0, -2.0], np.float32)
    y = np.array([1.0, -2.0, 0.0], np.float32)
    np.testing.assert_allclose(pv.distance(x, y), [1.0, 2.0, 0.0], atol=0.1)
    np.testing.assert_allclose(pv.points[pv.nearest_index(x, y), 0], x, atol=0.1)


def test_resample_keeps_ends_and_spacing():
    p = resample_path(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), 0.1)
    assert np.allclose(p[0], [0, 0]) and np.allclose(p[-1], [1, 1])
    assert path_length(p) == pytest.approx(2.0, abs=0.02)


# ---------------------------------------------------------------------------------------- planner
def test_plan_on_empty_map_is_nearly_straight():
    pl = GuidePlanner(PlannerConfig())
    pl.set_costmap(scenes.empty())
    r = pl.plan((-8.0, -1.0), (8.0, 2.0))
    assert r.reaches_goal and r.reason == ""
    assert path_length(r.path) < 1.03 * math.hypot(16, 3)
    assert np.allclose(r.path[0], [-8, -1]) and np.allclose(r.path[-1], [8, 2])


def test_plan_goes_through_the_corridor_without_entering_inscribed_cells():
    g = scenes.corridor(1.2, JACKAL.inscribed_radius)
    pl = GuidePlanner(PlannerConfig(smoothing_window=0.0))
    pl.set_costmap(g)
    r = pl.plan((-4.0, 2.0), (4.0, -2.0))
    assert r.reaches_goal
    dense = resample_path(r.path, 0.02)
    assert (g.sample(dense) < 253).all()
    assert np.abs(dense[np.abs(dense[:, 0]) < 1.9, 1]).max() < 0.6


def test_plan_to_goal_beyond_the_map_ends_at_the_border_toward_it():
    pl = GuidePlanner(PlannerConfig())
    g = scenes.empty(size=(10.0, 10.0))
    pl.set_costmap(g)
    r = pl.plan((0.0, 0.0), (30.0, 5.0))
    assert not r.reaches_goal and r.reason == "goal off the map"
    end = r.path[-1]
    assert end[0] > 4.7  # on the +x border
    assert r.remaining == pytest.approx(path_length(r.path) + math.hypot(30 - end[0], 5 - end[1]))


def test_unreachable_goal_plans_to_the_nearest_reachable_place():
    g = scenes.boxed_goal(goal=(3.0, 0.0))
    pl = GuidePlanner(PlannerConfig())
    pl.set_costmap(g)
    r = pl.plan((-4.0, 0.0), (3.0, 0.0))
    assert not r.reaches_goal and r.reason == "goal unreachable"
    assert 1.0 < math.hypot(*(r.path[-1] - [3.0, 0.0])) < 1.6


def test_robot_inside_an_inscribed_band_can_plan_out():
    g = scenes.corridor(1.2, JACKAL.inscribed_radius)
    pl = GuidePlanner(PlannerConfig())
    pl.set_costmap(g)
    start = (-1.0, 0.45)  # 0.15 m from the wall: inscribed
    assert g.sample(np.array([start]))[0] == 253
    r = pl.plan(start, (4.0, 0.0))
    assert r.reaches_goal


def _wall_with_gap(gap: float) -> Grid2D:
    """A 0.4 m thick wall across y in [-3, 3] at x = 0 with a centred gap; the ends are open."""
    g = Grid2D.centred((0.0, 0.0), 10.0, 10.0, 0.05, fill=0, dtype=np.uint8)
    X, Y = g.cell_centres()
    lethal = (np.abs(X) <= 0.2) & (np.abs(Y) <= 3.0) & (np.abs(Y) >= gap / 2)
    return scenes.costmap_from_lethal(lethal, g, GHOST.inscribed_radius)


@pytest.mark.parametrize("penalty", [0.0, 10.0])
def test_plan_avoids_a_gap_too_tight_for_the_footprint_in_every_orientation(penalty):
    # 0.8 m: the Ghost's centre passes (0.4 m > its 0.27 m inscribed radius), but its 0.54 m wide
    # footprint touches inscribed costs in every orientation, which the cost critic charges as near
    # collision: the plan must go round the wall unless the penalty is off.

    g = _wall_with_gap(0.8)
    ctrl = MppiController(replace_nested(MppiConfig(robot="ghost"), planner__near_collision_penalty=penalty), GHOST)
    ctrl.set_costmap(g, 0)
    r = ctrl.plan_route((-2.0, 0.2), (2.0, 0.0))
    assert r.reaches_goal
    dense = resample_path(r.path, 0.02)
    crossing = np.abs(dense[np.abs(dense[:, 0]) < 0.25, 1])
    assert (crossing.min() > 3.0) if penalty else (crossing.max() < 0.4)


def test_plan_keeps_a_gap_the_footprint_fits_through():
    ctrl = MppiController(MppiConfig(robot="ghost"), GHOST)
    ctrl.set_costmap(_wall_with_gap(1.4), 0)  # 0.43 m each side of the 0.54 m wide body when aligned
    r = ctrl.plan_route((-2.0, 0.2), (2.0, 0.0))
    dense = resample_path(r.path, 0.02)
    assert r.reaches_goal and np.abs(dense[np.abs(dense[:, 0]) < 0.25, 1]).max() < 0.4


def test_near_collision_mask_must_match_the_costmap():
    pl = GuidePlanner(PlannerConfig())
    with pytest.raises(ValueError, match="near_collision"):
        pl.set_costmap(scenes.empty(), np.zeros((3, 3), bool))


def test_pointer_doubling_chain_equals_walking_the_tree():
    rng = np.random.default_rng(0)
    n = 500
    pred = np.full(n, -9999)
    order = rng.permutation(n)
    for i in range(1, n):  # a random tree rooted at order[0] (reference, small)
        pred[order[i]] = order[rng.integers(0, i)]
    for target in order[[5, 100, 499]]:
        walk = [int(target)]
        while walk[-1] != order[0]:
            walk.append(int(pred[walk[-1]]))
        assert GuidePlanner._chain(pred, int(order[0]), int(target)).tolist() == walk[::-1]


# ---------------------------------------------------------------------------------------- critics
def _data(x, y, yaw, v, goal=(5.0, 0.0, math.nan), dist_to_goal=5.0, grid=None, path=None, robot=JACKAL):
    grid = grid or scenes.empty()
    view = CostmapView(grid, robot.footprint_polygon(), 200, 16)
    model = make_motion_model(robot.motion_model, robot.limits)
    return CriticData(x, y, yaw, v, 0.05, (float(x[0, 0]), float(y[0, 0]), float(yaw[0, 0])), goal, True, dist_to_goal,
                      view, path, model)


def _lines(starts_y, T=20, speed=(1.0,), yaw=0.0):
    """Straight rollouts [T, B] from (0, y0) heading ``yaw``."""
    B = len(starts_y)
    t = np.arange(1, T + 1, dtype=np.float32)[:, None] * 0.05
    sp = np.broadcast_to(np.asarray(speed, np.float32), (B,))
    x = (t * sp * math.cos(yaw)).astype(np.float32) * np.ones((1, B), np.float32)
    y = np.asarray(starts_y, np.float32)[None] + (t * sp * math.sin(yaw)).astype(np.float32)
    v = np.zeros((3, T, B), np.float32)
    v[0] = sp
    return x, y, np.full((T, B), yaw, np.float32), v


def test_cost_critic_scores_collision_and_inflation():
    g = scenes.corridor(1.2, JACKAL.inscribed_radius, length=20.0)
    x, y, yaw, v = _lines([0.0, 0.3, 0.6])
    c = CRITICS["cost"](CostCriticConfig())
    s = c.score(_data(x, y, yaw, v, grid=g))
    assert s[0] < s[1] < 1e5 < s[2]  # centre < near the wall < into the wall


def test_path_critics_prefer_the_path():
    g = scenes.empty()
    path = PathView(np.array([[0.0, 0.0], [6.0, 0.0]]), 0.05, Grid2D(g.data, g.origin, 0.1))
    x, y, yaw, v = _lines([0.0, 0.5])
    d = _data(x, y, yaw, v, path=path)
    cfg = MppiConfig()
    for name in ("path_align", "path_follow"):
        s = CRITICS[name](cfg.critic_config(name)).score(d)
        assert s[0] < s[1], name


def test_goal_prefer_forward_twirling_and_goal_angle_critics():
    cfg = MppiConfig()
    x, y, yaw, v = _lines([0.0, 0.0], speed=(0.5, -0.5))
    d = _data(x, y, yaw, v, goal=(1.0, 0.0, math.pi / 2), dist_to_goal=0.3)
    g = CRITICS["goal"](cfg.goal).score(d)
    assert g[0] < g[1]  # driving toward the goal
    d_far = _data(x, y, yaw, v, goal=(1.0, 0.0, math.nan), dist_to_goal=5.0)
    assert CRITICS["goal"](cfg.goal).score(d_far) is None  # beyond threshold_to_consider
    pf = CRITICS["prefer_forward"](cfg.prefer_forward).score(d_far)
    assert pf[0] == 0 and pf[1] > 0
    v2 = v.copy()
    v2[2, :, 1] = 1.0
    tw = CRITICS["twirling"](cfg.twirling).score(_data(x, y, yaw, v2))
    assert tw[0] == 0 and tw[1] > 0
    yaw2 = yaw.copy()
    yaw2[:, 1] = math.pi / 2
    ga = CRITICS["goal_angle"](cfg.goal_angle).score(_data(x, y, yaw2, v, goal=(0.5, 0.0, math.pi / 2), dist_to_goal=0.3))
    assert ga[1] < ga[0]


def test_constraint_critic_penalises_only_overspeed():
    x, y, yaw, v = _lines([0.0, 0.0], speed=(0.5, 1.5))
    s = CRITICS["constraint"](MppiConfig().constraint).score(_data(x, y, yaw, v))
    assert s[0] == 0 and s[1] == pytest.approx(4.0 * 0.5 * 20 * 0.05, rel=1e-4)
