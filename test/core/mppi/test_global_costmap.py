"""The follower's rolling global costmap and the guide path's hysteresis (unit level, no ROS)."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.costmap import LETHAL, UNKNOWN
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi import Goal, MppiConfig, MppiController, RobotState, replace_nested
from splatblox_ros.core.mppi.config import GlobalCostmapConfig, PlannerConfig
from splatblox_ros.core.mppi.global_costmap import GlobalCostmap
from splatblox_ros.core.mppi.path import resample_path
from splatblox_ros.core.mppi.planner import path_cost
from splatblox_ros.core.robot import load_robot
from test.core.mppi import scenes

GHOST = load_robot("ghost")
CFG = replace_nested(MppiConfig(robot="ghost"), batch_size=200)


def _local(centre, size=4.0, res=0.05, fill=0) -> Grid2D:
    return Grid2D.centred(centre, size, size, res, fill=fill, dtype=np.uint8)


def _value_at(gm: GlobalCostmap, xy) -> int:
    r, c, inside = gm.grid.index_of(np.array([xy], np.float64))
    assert inside[0], f"{xy} is off the global map"
    return int(gm.grid.data[r[0], c[0]])


def _brute_force(gm_grid: Grid2D, local: Grid2D) -> tuple[np.ndarray, np.ndarray]:
    """Reference write, cell by cell: per global cell, the max of the known local cells whose
    centre lies inside it, and whether there is any."""
    out = np.zeros(gm_grid.shape, np.int64)
    known = np.zeros(gm_grid.shape, bool)
    X, Y = local.cell_centres()
    R = gm_grid.resolution
    for (i, j), v in np.ndenumerate(local.data):  # small grids only
        if v == UNKNOWN:
            continue
        c = int(np.floor((X[i, j] - gm_grid.origin[0]) / R + 0.5))
        r = int(np.floor((Y[i, j] - gm_grid.origin[1]) / R + 0.5))
        if 0 <= r < gm_grid.rows and 0 <= c < gm_grid.cols:
            out[r, c] = max(out[r, c], v) if known[r, c] else v
            known[r, c] = True
    return out, known


# ------------------------------------------------------------------------------- the map
@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.05, 0.0), (0.012, 0.037), (-0.31, 0.26)])
def test_pooled_write_matches_a_cell_by_cell_reference_at_any_alignment(offset):
    rng = np.random.default_rng(3)
    gm = GlobalCostmap(GlobalCostmapConfig(size=20.0))
    local = _local((1.0 + offset[0], -2.0 + offset[1]), size=2.0)
    local.origin = (local.origin[0] + offset[0] % 0.05, local.origin[1] + offset[1] % 0.05)  # off the 5 cm lattice too
    local.data[:] = rng.choice(np.array([0, 30, 120, 253, 254, 255], np.uint8), size=local.shape, p=[0.4, 0.1, 0.1, 0.05, 0.05, 0.3])
    gm.update(_local((0.0, 0.0), size=1.0, fill=7), 0)  # allocates the map; an old value to keep or overwrite
    before = gm.grid.data.copy()
    gm.update(local, 1)
    ref, known = _brute_force(gm.grid, local)
    np.testing.assert_array_equal(gm.grid.data[known], ref[known])  # observed: max of what was seen
    np.testing.assert_array_equal(gm.grid.data[~known], before[~known])  # unobserved: as it was
    assert known.sum() > 300 and (ref[known] == LETHAL).sum() > 10


def test_unknown_cells_leave_the_map_as_it_was_and_cleared_cells_are_cleared():
    gm = GlobalCostmap(GlobalCostmapConfig(size=30.0))
    first = _local((0.0, 0.0), size=6.0)
    X, Y = first.cell_centres()
    first.data[np.hypot(X - 1.0, Y) < 0.3] = LETHAL  # an obstacle at (1, 0)
    first.data[np.hypot(X + 1.0, Y) < 0.3] = LETHAL  # and one at (-1, 0)
    gm.update(first, 0)
    assert _value_at(gm, (1.0, 0.0)) == LETHAL and _value_at(gm, (-1.0, 0.0)) == LETHAL
    second = _local((0.0, 0.0), size=6.0)  # (1, 0) now hidden (unknown), (-1, 0) seen free
    second.data[np.hypot(X - 1.0, Y) < 1.0] = UNKNOWN
    gm.update(second, 1)
    assert _value_at(gm, (1.0, 0.0)) == LETHAL  # unknown left it as it was
    assert _value_at(gm, (-1.0, 0.0)) == 0  # cleared
    assert _value_at(gm, (10.0, 10.0)) == UNKNOWN  # never seen


def test_the_map_survives_leaving_an_area_and_moves_by_whole_cells():
    gm = GlobalCostmap(GlobalCostmapConfig(size=40.0, recentre_margin=2.0))
    first = _local((0.0, 0.0), size=10.0)
    first.data[100:104, 100:104] = LETHAL  # around (0.1, 0.1)
    gm.update(first, 0)
    for k, x in enumerate(np.arange(2.0, 24.0, 2.0)):  # drive 22 m along x, windows never seeing the start
        gm.update(_local((x + 5.0, 0.0), size=10.0), k + 1)
    assert gm.moves >= 1
    assert _value_at(gm, (30.0, 0.0)) == 0
    assert _value_at(gm, (0.1, 0.1)) == LETHAL  # the obstacle near the start is still on the map
    assert abs((gm.grid.origin[0] - 0.05) / 0.1 - round((gm.grid.origin[0] - 0.05) / 0.1)) < 1e-6  # on the lattice


def test_the_final_goal_is_kept_on_the_map_when_it_fits():
    gm = GlobalCostmap(GlobalCostmapConfig())  # 120 m, the shipped size
    gm.update(_local((0.0, 0.0), size=20.0), 0, goal_xy=(100.0, 0.0))
    r, c, inside = gm.grid.index_of(np.array([[100.0, 0.0], [-9.9, 0.0], [9.9, 9.9]]))
    assert inside.all()


def test_a_stamp_back_in_time_resets_the_map():
    gm = GlobalCostmap(GlobalCostmapConfig(size=20.0))
    local = _local((0.0, 0.0))
    local.data[:] = LETHAL
    gm.update(local, 10_000_000_000)
    assert _value_at(gm, (0.0, 0.0)) == LETHAL
    st = gm.update(_local((5.0, 5.0), fill=UNKNOWN), 5_000_000_000)
    assert st.reset and gm.resets == 1
    assert (gm.grid.data == UNKNOWN).all()  # the old timeline's cells are gone
    assert not gm.update(_local((5.0, 5.0)), 6_000_000_000).reset  # forward again: no reset


def test_the_controller_resets_its_global_map_and_route_on_a_clock_jump():
    ctrl = MppiController(CFG, GHOST)
    local = _local((0.0, 0.0), size=10.0)
    local.data[:, 120:124] = LETHAL
    ctrl.set_costmap(local, 10_000_000_000)
    ctrl.set_goal(Goal(4.0, 0.0))
    ctrl.compute(RobotState(-3.0, 0.0, 0.0, stamp_ns=10_000_000_000), 10_000_000_000)
    assert ctrl.plan is not None
    ctrl.set_costmap(_local((0.0, 0.0), size=10.0), 2_000_000_000)
    assert [e.kind for e in ctrl.events][-1] == "global_costmap_reset"
    assert ctrl.plan is None
    known = ctrl.global_costmap.data[ctrl.global_costmap.data != UNKNOWN]
    assert known.size == 100 * 100 and int(known.max()) == 0  # only the new (free) costmap is on it


def test_cell_sampling_when_the_global_cell_is_not_a_whole_number_of_local_cells():
    gm = GlobalCostmap(GlobalCostmapConfig(size=20.0, resolution=0.1, coarse_resolution=0.5))
    local = Grid2D.centred((0.0, 0.0), 3.0, 3.0, 0.15, fill=0, dtype=np.uint8)
    local.data[:, :10] = UNKNOWN
    local.data[:, 12:14] = LETHAL
    gm.update(local, 0)
    X, Y = gm.grid.cell_centres()
    inside = (np.abs(X) < 1.45) & (np.abs(Y) < 1.45)
    expect = local.sample(np.stack([X[inside], Y[inside]], 1), fill=UNKNOWN)
    got = gm.grid.data[inside]
    np.testing.assert_array_equal(got, expect)  # unknown local cells leave 255 (the fresh map's value)


def test_config_rejects_a_coarse_resolution_that_is_not_a_multiple():
    with pytest.raises(ValueError, match="coarse_resolution"):
        GlobalCostmapConfig(resolution=0.1, coarse_resolution=0.25)
    with pytest.raises(ValueError, match="switch_ratio"):
        PlannerConfig(switch_ratio=0.0)


# ---------------------------------------------------------------------------- planning on it
def test_the_guide_path_plans_round_a_remembered_wall_beyond_the_local_window():
    """A wall seen once, then out of the local window: the plan still goes round its open end."""
    ctrl = MppiController(CFG, GHOST)
    seen = _local((0.0, 0.0), size=16.0)
    X, Y = seen.cell_centres()
    seen.data[:] = scenes.costmap_from_lethal((np.abs(X - 4.0) < 0.2) & (Y < 6.0), seen, GHOST.inscribed_radius).data
    ctrl.set_costmap(seen, 0)
    small = _local((-6.0, 0.0), size=4.0)  # the robot now sees only 2 m around itself
    ctrl.set_costmap(small, 1)
    plan = ctrl.plan_route((-6.0, 0.0), (10.0, 0.0))
    assert plan.reaches_goal
    dense = resample_path(plan.path, 0.05)
    crossing = dense[np.abs(dense[:, 0] - 4.0) < 0.3]
    assert crossing[:, 1].min() > 6.0  # round the wall's end, not through it
    off = MppiController(replace_nested(CFG, global_costmap__enabled=False), GHOST)
    off.set_costmap(seen, 0)
    off.set_costmap(small, 1)
    assert not off.plan_route((-6.0, 0.0), (10.0, 0.0)).reaches_goal  # today's behaviour: goal off the map


def test_unknown_space_is_planned_through_only_when_allowed():
    ctrl = MppiController(CFG, GHOST)
    ctrl.set_costmap(_local((0.0, 0.0), size=6.0), 0)
    assert ctrl.plan_route((0.0, 0.0), (30.0, 0.0)).reaches_goal  # through unknown (allow_unknown)
    strict = MppiController(replace_nested(CFG, planner__allow_unknown=False), GHOST)
    strict.set_costmap(_local((0.0, 0.0), size=6.0), 0)
    p = strict.plan_route((0.0, 0.0), (30.0, 0.0))
    assert not p.reaches_goal and p.path[:, 0].max() < 3.1  # stops at the known area's border


def test_path_cost_counts_cost_and_blocking_like_the_planner():
    g = _local((0.0, 0.0), size=10.0)
    cfg = PlannerConfig()
    free, blocked = path_cost(np.array([[-4.0, 0.0], [4.0, 0.0]]), g, None, cfg)
    assert free == pytest.approx(8.0, rel=0.02) and not blocked
    g.data[:, 100:102] = 126  # a 0.1 m band of cost 126: factor 1 + 3 * 0.5 = 2.5
    c, b = path_cost(np.array([[-4.0, 0.0], [4.0, 0.0]]), g, None, cfg)
    assert c == pytest.approx(8.0 + 0.1 * 1.5, abs=0.03) and not b
    g.data[:, 100:102] = LETHAL
    whole = PlannerConfig(block_horizon=0.0)  # any blocking cell on the route blocks it
    assert path_cost(np.array([[-4.0, 0.0], [4.0, 0.0]]), g, None, whole)[1]
    assert not path_cost(np.array([[0.04, 0.0], [4.0, 0.0]]), g, None, whole)[1]  # the robot's own cell: escape radius
    # the shipped 3 m horizon: the band 4 m ahead does not block, and costs as unknown (factor 1 + 3 * 150 / 252)
    c, b = path_cost(np.array([[-4.0, 0.0], [4.0, 0.0]]), g, None, cfg)
    assert not b and c == pytest.approx(8.0 + 0.1 * 3.0 * 150 / 252, abs=0.03)
    assert path_cost(np.array([[-2.0, 0.0], [4.0, 0.0]]), g, None, cfg)[1]  # 2 m ahead: blocks


# ------------------------------------------------------------------------------- hysteresis
def _two_gaps(extra_top: int = 0, block_top: bool = False) -> Grid2D:
    """A wall at x = 0 from y = -6 to 6 with two equal gaps at y = +-2 (1.6 m wide); the top gap
    optionally costlier (``extra_top`` added over a 1 m stretch before it) or blocked."""
    g = _local((0.0, 0.0), size=14.0)
    X, Y = g.cell_centres()
    wall = (np.abs(X) < 0.2) & (np.abs(Y) < 6.0) & ~(np.abs(np.abs(Y) - 2.0) < 0.8)
    if block_top:
        wall |= (np.abs(X) < 0.2) & (np.abs(Y - 2.0) < 0.8)
    g = scenes.costmap_from_lethal(wall, g, GHOST.inscribed_radius)
    if extra_top:
        band = (Y > 0.9) & (Y < 3.5) & (X > -3.0) & (X < -0.3)  # across the approach to the top gap
        g.data[band] = np.minimum(g.data[band].astype(int) + extra_top, 252).astype(np.uint8)
    return g


def _through_top(path) -> bool:
    dense = resample_path(np.asarray(path), 0.05)
    return bool(np.mean(dense[np.abs(dense[:, 0]) < 0.2, 1]) > 0)


def _replan_on(ctrl, grid, t_s: float):
    now = int(t_s * 1e9)
    ctrl.set_costmap(grid, now)
    ctrl.compute(RobotState(-4.0, 0.3, 0.0, stamp_ns=now), now)  # due: the replan period has passed
    return ctrl.plan.path


@pytest.mark.parametrize(("ratio", "extra", "block", "switches"), [
    (0.8, 0, False, False),   # same map: kept
    (0.8, 40, False, False),  # the current route a little costlier (new one < 20 % cheaper): kept
    (1.0, 40, False, True),   # ... without hysteresis it flips
    (0.8, 250, False, True),  # much costlier: the new route is clearly cheaper, taken
    (0.8, 0, True, True),     # blocked: replaced
])
def test_a_new_route_replaces_the_current_one_only_when_clearly_cheaper_or_blocked(ratio, extra, block, switches):
    # block_horizon 0: a blocking cell anywhere on the route blocks it (the wall is 4 m ahead here)
    ctrl = MppiController(replace_nested(CFG, planner__switch_ratio=ratio, planner__block_horizon=0.0), GHOST)
    ctrl.set_costmap(_two_gaps(), 0)
    ctrl.set_goal(Goal(4.0, 0.3))
    ctrl.compute(RobotState(-4.0, 0.3, 0.0, stamp_ns=0), 0)
    first = ctrl.plan.path
    assert _through_top(first)  # the robot is a little closer to the top gap
    cost_top = path_cost(first, _two_gaps(extra, block), None, ctrl.cfg.planner)[0]
    path = _replan_on(ctrl, _two_gaps(extra, block), 0.6)
    kinds = [e.kind for e in ctrl.events]
    if ratio < 1.0:  # (without hysteresis every replan replaces the route: no event)
        assert kinds.count("route_switch") == int(switches), [(e.kind, e.detail) for e in ctrl.events]
    assert _through_top(path) != switches
    if extra == 40:  # the alternative is cheaper, so only the hysteresis keeps the top route
        cost_bottom = path_cost(ctrl.plan_route((-4.0, 0.3), (4.0, 0.3)).path, _two_gaps(extra), None, ctrl.cfg.planner)[0]
        assert 0.8 * cost_top < cost_bottom < cost_top
    if block:
        assert "blocked" in ctrl.events[-1].detail


def test_a_route_blocked_only_beyond_the_block_horizon_is_kept_until_the_block_comes_within_it():
    """The shipped block_horizon (3 m): the top gap closes 4 m ahead, the route is kept (it costs the
    closed cells as unknown); once the robot has driven to 2 m from it, the route is replaced."""
    cfg = replace_nested(CFG, planner__block_horizon=3.0)
    ctrl = MppiController(cfg, GHOST)
    ctrl.set_costmap(_two_gaps(), 0)
    ctrl.set_goal(Goal(4.0, 0.3))
    ctrl.compute(RobotState(-4.0, 0.3, 0.0, stamp_ns=0), 0)
    assert _through_top(ctrl.plan.path)
    closed = _two_gaps(block_top=True)
    rest = ctrl.plan.path
    c_far, blocked_far = path_cost(rest, closed, None, cfg.planner)
    assert not blocked_far and path_cost(rest, closed, None, PlannerConfig(block_horizon=0.0))[1]
    assert c_far > path_cost(rest, _two_gaps(), None, cfg.planner)[0]  # the closed cells cost as unknown
    assert _through_top(_replan_on(ctrl, closed, 0.6))
    assert "route_switch" not in [e.kind for e in ctrl.events]
    now = int(1.2e9)  # the robot drove on: the wall is 2 m ahead, inside the horizon
    ctrl.set_costmap(closed, now)
    ctrl.compute(RobotState(-2.0, 0.6, 0.3, stamp_ns=now), now)
    assert not _through_top(ctrl.plan.path)
    assert ctrl.events[-1].kind == "route_switch" and "blocked" in ctrl.events[-1].detail


def test_block_horizon_is_checked():
    with pytest.raises(ValueError, match="block_horizon"):
        PlannerConfig(block_horizon=-1.0)


def test_the_coarse_search_is_reused_until_the_window_moves_and_the_window_stays_exact():
    ctrl = MppiController(CFG, GHOST)
    calls = []
    search = ctrl.coarse_planner.cost_to_go
    ctrl.coarse_planner.cost_to_go = lambda goal: (calls.append(goal), search(goal))[1]
    ctrl.set_costmap(_local((0.0, 0.0), size=10.0), 0)
    ctrl.plan_route((0.0, 0.0), (20.0, 0.0))
    wall = _local((0.5, 0.0), size=10.0)  # the window moved 0.5 m and now shows a wall ahead
    X, Y = wall.cell_centres()
    wall.data[:] = scenes.costmap_from_lethal((np.abs(X - 3.0) < 0.2) & (np.abs(Y) < 3.0), wall, GHOST.inscribed_radius).data
    ctrl.set_costmap(wall, 1)
    plan = ctrl.plan_route((0.5, 0.0), (20.0, 0.0))
    assert len(calls) == 1  # reused
    dense = resample_path(plan.path, 0.05)
    assert np.abs(dense[np.abs(dense[:, 0] - 3.0) < 0.25, 1]).min() > 3.0  # round the wall all the same
    ctrl.set_costmap(_local((1.6, 0.0), size=10.0), 2)  # 1.6 m from where it searched
    ctrl.plan_route((1.6, 0.0), (20.0, 0.0))
    ctrl.plan_route((1.6, 0.0), (20.0, 3.0))  # a new goal
    assert len(calls) == 3


def test_a_local_costmap_with_absurd_cells_is_rejected_or_bounded():
    gm = GlobalCostmap(GlobalCostmapConfig(size=20.0))
    huge = Grid2D(np.zeros((3, 3), np.uint8), (0.0, 0.0), 1e30)  # one cell covers everything
    gm.update(huge, 0)
    assert gm.grid.shape == (200, 200) and (gm.grid.data == 0).all()  # written where it lies, no more
    bad = Grid2D(np.zeros((3, 3), np.uint8), (float("nan"), 0.0), 0.05)
    with pytest.raises(ValueError, match="finite"):
        gm.update(bad, 1)
