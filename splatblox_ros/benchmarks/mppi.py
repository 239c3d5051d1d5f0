"""MPPI follower benchmarks (issue #8): one optimizer iteration, one costmap update (the footprint
lookups) and one guide-path replan on a 20 m x 20 m, 5 cm costmap with obstacles (Nav2 inflation,
0.8 m)."""

from __future__ import annotations

import numpy as np

from splatblox_ros.benchmarks import benchmark


def _scene():
    """A 400 x 400 costmap (5 cm) with 40 lethal discs, inflated the Nav2 way for the Jackal."""
    from scipy.ndimage import distance_transform_edt

    from splatblox_ros.core.costmap import InflationConfig, costs_from_distance
    from splatblox_ros.core.grid import Grid2D
    from splatblox_ros.core.robot import load_robot

    robot = load_robot("jackal")
    g = Grid2D.centred((0.0, 0.0), 20.0, 20.0, 0.05, fill=0, dtype=np.uint8)
    X, Y = g.cell_centres()
    rng = np.random.default_rng(7)
    lethal = np.zeros(g.shape, bool)
    for cx, cy, r in zip(rng.uniform(-9, 9, 40), rng.uniform(-9, 9, 40), rng.uniform(0.1, 0.5, 40)):  # 40 discs
        if np.hypot(cx + 8.0, cy) > 1.5 and np.hypot(cx - 8.0, cy) > 1.5:
            lethal |= np.hypot(X - cx, Y - cy) <= r
    d = np.where(lethal, 0.0, distance_transform_edt(~lethal) * g.resolution).astype(np.float32)
    costs = costs_from_distance(d, InflationConfig(0.8, robot.inscribed_radius, 3.0))
    return robot, Grid2D(costs, g.origin, g.resolution)


@benchmark(
    "mppi.iteration_2000x56_all_critics",
    reference="the same 2000 x 56 state updates (noise + unicycle integration) in one numpy pass, no critics",
    target_ms=33.0,
    repeats=20,
)
def _iteration():
    from splatblox_ros.core.mppi import ALL_CRITICS, Goal, MppiConfig, MppiController, RobotState, replace_nested

    robot, grid = _scene()
    cfg = replace_nested(MppiConfig(), critics=ALL_CRITICS)
    ctrl = MppiController(cfg, robot)
    ctrl.set_costmap(grid, 0)
    ctrl.set_goal(Goal(8.0, 0.0, 0.0))
    state = RobotState(-8.0, 0.0, 0.0, 0.5, 0.0, 0.0)
    ctrl.compute(state, 0)  # plans, builds the costmap lookups, warms the solution
    opt, pose, vel = ctrl.optimizer, state.pose, state.velocity
    view, path = ctrl.costmap, ctrl.path

    def run():
        return opt.optimize(pose, vel, view, path, (8.0, 0.0, 0.0), True, 16.0)

    noise = np.random.default_rng(0).standard_normal((3, cfg.time_steps, cfg.batch_size), dtype=np.float32)
    model = ctrl.model

    def reference():
        v = noise + opt.sequence[:, :, None]
        return model.integrate(pose[0], pose[1], pose[2], v, cfg.model_dt)

    return run, reference


@benchmark(
    "mppi.set_costmap_20m_5cm",
    reference="one cv2.dilate of the padded costmap with one yaw bin's footprint kernel (the previous "
              "lookups ran 16 of these)",
    target_ms=15.0,
    repeats=20,
)
def _set_costmap():
    """A new costmap: the footprint lookups (16 yaw bins), the near-collision mask, the global map."""
    import cv2

    from splatblox_ros.core.mppi import MppiConfig, MppiController
    from splatblox_ros.core.mppi.costmap_view import _bin_kernels

    robot, grid = _scene()
    cfg = MppiConfig(robot=robot.name)
    ctrl = MppiController(cfg, robot)
    ctrl.set_costmap(grid, 0)
    view = ctrl.costmap
    kern = _bin_kernels(tuple(view.footprint.ravel()), view.resolution, view.yaw_bins, view._yaw_span)[0]
    big = np.pad(grid.data, kern.shape[0] // 2 + 1, constant_values=cfg.cost.unknown_cost)
    stamp = [0]

    def run():
        stamp[0] += 1
        return ctrl.set_costmap(grid, stamp[0])

    def reference():
        return cv2.dilate(big, kern, borderType=cv2.BORDER_CONSTANT, borderValue=cfg.cost.unknown_cost)

    return run, reference


@benchmark(
    "mppi.replan_guide_path_20m_5cm",
    reference="the same replan at full 5 cm resolution (planner.downsample = 1)",
    target_ms=50.0,
    repeats=10,
)
def _replan():
    from splatblox_ros.core.mppi.config import PlannerConfig
    from splatblox_ros.core.mppi.planner import GuidePlanner

    _, grid = _scene()
    coarse, full = GuidePlanner(PlannerConfig()), GuidePlanner(PlannerConfig(downsample=1))
    for p in (coarse, full):
        p.set_costmap(grid)
        p.plan((-8.0, 0.0), (8.0, 0.0))

    def run():  # a new costmap arrived: rebuild the graph and plan
        coarse.set_costmap(grid)
        return coarse.plan((-8.0, 0.0), (8.0, 0.0))

    def reference():
        full.set_costmap(grid)
        return full.plan((-8.0, 0.0), (8.0, 0.0))

    return run, reference


def _near(robot, grid):
    """The near-collision cells the controller derives from a costmap (for its planners)."""
    from splatblox_ros.core.mppi import MppiConfig, MppiController

    ctrl = MppiController(MppiConfig(robot=robot.name), robot)
    ctrl.set_costmap(grid, 0)
    return ctrl._near


@benchmark(
    "mppi.global_costmap_update",
    reference="one copy of the local grid (400 x 400 uint8)",
    target_ms=10.0,
    repeats=30,
)
def _global_update():
    from splatblox_ros.core.costmap import UNKNOWN
    from splatblox_ros.core.mppi import MppiConfig
    from splatblox_ros.core.mppi.global_costmap import GlobalCostmap

    robot, grid = _scene()
    X, Y = grid.cell_centres()
    grid.data[np.hypot(X, Y) > 9.5] = UNKNOWN  # a LiDAR window leaves its corners unobserved
    near = _near(robot, grid)
    gm = GlobalCostmap(MppiConfig().global_costmap)  # the shipped map: 120 m, 0.1 m cells
    gm.update(grid, 0, near)
    stamp = [0]

    def run():  # one incoming costmap, written where it observed
        stamp[0] += 1
        return gm.update(grid, stamp[0], near, goal_xy=(90.0, 0.0))

    def reference():
        return grid.data.copy()

    return run, reference


@benchmark(
    "mppi.replan_global_100m",
    reference="today's replan on the 20 m, 5 cm local costmap alone (global_costmap.enabled: false)",
    target_ms=100.0,
    repeats=10,
)
def _replan_global():
    return _global_replan(cached=False)


@benchmark(
    "mppi.replan_global_100m_coarse_reused",
    reference="today's replan on the 20 m, 5 cm local costmap alone (global_costmap.enabled: false)",
    target_ms=100.0,
    repeats=10,
)
def _replan_global_cached():
    """The usual replan: the window moved less than global_costmap.coarse_replan_distance since
    the coarse search, which is reused (only the fine search on the window runs)."""
    return _global_replan(cached=True)


@benchmark(
    "mppi.replan_global_100m_vs_searches",
    reference="the replan's two scipy csgraph.dijkstra calls alone on its graphs (coarse backward search + fine "
              "window search): the floor of this design",
    repeats=10,
)
def _replan_global_searches():
    """The full replan against the two compiled searches inside it: the ratio is what the graph
    weights, pooling, path extraction and straightening add."""
    from scipy.sparse.csgraph import dijkstra

    run, _ = _global_replan(cached=False)
    ctrl = run.ctrl
    run()  # builds both graphs on the current map
    coarse, fine = ctrl.coarse_planner, ctrl.planner
    virtual = coarse.grid.rows * coarse.grid.cols  # the coarse search's source (joined to the goal's cells)
    r, c, _ = fine.grid.index_of(np.array([[-45.0, 0.0]]))
    start = np.array([int(r[0]) * fine.grid.cols + int(c[0])])

    def reference():
        dijkstra(coarse._graph, directed=True, indices=virtual, return_predecessors=True)
        return dijkstra(fine._graph, directed=True, indices=start, return_predecessors=True, min_only=True)

    return run, reference


def _global_replan(cached: bool):
    from splatblox_ros.core.costmap import InflationConfig, costs_from_distance
    from splatblox_ros.core.grid import Grid2D
    from splatblox_ros.core.mppi import MppiConfig, MppiController, replace_nested

    robot, local = _scene()
    # A fully observed 100 m x 100 m field of obstacles (the worst case for the search) on the
    # shipped global costmap, the robot at its west edge, the goal 90 m east.
    field = Grid2D.centred((0.0, 0.0), 100.0, 100.0, 0.1, fill=0, dtype=np.uint8)
    rng = np.random.default_rng(11)
    lethal = np.zeros(field.shape, bool)
    off6 = np.arange(-6, 7) * field.resolution  # a 1.3 m stamp around each disc centre
    for cx, cy, r in zip(rng.uniform(-49, 49, 900), rng.uniform(-49, 49, 900), rng.uniform(0.1, 0.6, 900)):  # 900 discs
        if np.hypot(cx + 45.0, cy) < 1.5 or np.hypot(cx - 45.0, cy) < 1.5:
            continue  # keep the start and the goal free
        row, col, _ = field.index_of(np.array([[cx, cy]]))
        disc = np.hypot(off6[None, :] + field.xs()[col[0]] - cx, off6[:, None] + field.ys()[row[0]] - cy) <= r
        lethal[row[0] - 6 : row[0] + 7, col[0] - 6 : col[0] + 7] |= disc
    from scipy.ndimage import distance_transform_edt

    d = np.where(lethal, 0.0, distance_transform_edt(~lethal) * field.resolution).astype(np.float32)
    field = Grid2D(costs_from_distance(d, InflationConfig(0.8, robot.inscribed_radius, 3.0)), field.origin, field.resolution)
    start, goal = (-45.0, 0.0), (45.0, 0.0)
    ctrl = MppiController(MppiConfig(robot=robot.name), robot)  # shipped: global costmap on
    ctrl.set_costmap(field, 0)  # the whole field observed once (at 0.1 m: written as it is)
    window = Grid2D(local.data, (local.origin[0] - 45.0, local.origin[1]), local.resolution)  # 20 m around the robot
    ctrl.set_costmap(window, 1)
    gm = ctrl.global_map
    assert ctrl.plan_route(start, goal).reaches_goal
    off = MppiController(replace_nested(MppiConfig(robot=robot.name), global_costmap__enabled=False), robot)
    off.set_costmap(local, 0)
    near = off._near
    stamp = [1]

    def run():  # a new costmap arrived and the coarse search is due: the planners see the new map, then plan
        stamp[0] += 1
        gm.version += 1  # as an update does (the map itself is unchanged, so every run does the same work)
        return ctrl.plan_route(start, goal, full=not cached)

    def reference():
        off.planner.set_costmap(local, near)
        return off.planner.plan((-8.0, 0.0), (8.0, 0.0))

    run.ctrl = ctrl  # for the benchmarks that look inside the replan
    return run, reference
