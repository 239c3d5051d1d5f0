"""World dynamics, ground truth and scenario design."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.transforms import yaw_of
from splatblox_ros.sim import (
    CLASS_TABLE,
    FREE,
    PLIABLE,
    RIGID,
    SCENARIOS,
    GroundMap,
    Heightfield,
    ObjectsBuilder,
    OdometryConfig,
    OdometryModel,
    World,
    make_scenario,
)
from splatblox_ros.sim.runner import SimConfig

C = CLASS_TABLE


@pytest.fixture
def tree_and_grass_world():
    b = ObjectsBuilder()
    b.cylinder(C.id("tree_trunk"), 3.0, 0.0, -0.3, 3.0, 0.25, "tree")
    b.box(C.id("tall_grass"), (3.0, 4.0, 0.4), (1.0, 1.0, 0.6), 0.0, "grass")
    bounds = (-5.0, 10.0, -5.0, 8.0)
    hf = Heightfield(0.0, (0.01, 0.0), [0.03], [[1.0, 0.5]], [0.2])
    return World(b.build(), hf, GroundMap.filled(bounds, 0.1, C.id("lawn")), bounds, seed=0)


def _drive(w: World, cmd, seconds: float, dt: float = 0.02):
    results = [w.step(cmd, dt) for _ in range(int(seconds / dt))]
    return results


@pytest.mark.parametrize("robot_name", ["ghost", "jackal"])
def test_driving_into_a_tree_collides(tree_and_grass_world, robot_name):
    w = tree_and_grass_world
    robot = load_robot(robot_name)
    w.place_robot(robot, 0.0, 0.0, 0.0)
    res = _drive(w, (1.0, 0.0, 0.0), 5.0)
    hit = [r for r in res if r.collided]
    assert hit, "driving straight into a tree must report a collision"
    assert hit[0].classes == ("tree_trunk",)
    # the robot is stopped at the trunk, its front edge within a few cm of the bark
    front = w.state.x + robot.length / 2
    assert 3.0 - 0.25 - 0.06 < front <= 3.0 - 0.25 + 1e-3  # footprint sampled every 2 cm
    assert w.state.vx == 0.0


def test_driving_through_grass_does_not_collide(tree_and_grass_world):
    w = tree_and_grass_world
    w.place_robot(load_robot("ghost"), 0.0, 4.0, 0.0)
    res = _drive(w, (1.0, 0.0, 0.0), 6.0)
    assert not any(r.collided for r in res)
    assert any(r.in_pliable for r in res), "the footprint did pass through the grass"
    assert w.state.x > 4.5


def test_limits_and_diff_drive(tree_and_grass_world):
    w = tree_and_grass_world
    w.place_robot(load_robot("jackal"), 0.0, -3.0, 0.0)
    r = w.step((5.0, 2.0, 0.0), 0.1)  # accel limit 1.5 m/s^2, no lateral motion
    assert r.state.vx == pytest.approx(0.15) and r.state.vy == 0.0
    _drive(w, (5.0, 2.0, 0.0), 2.0)
    assert w.state.vx == pytest.approx(1.0) and abs(w.state.y + 3.0) < 1e-9
    g = load_robot("ghost")
    w.place_robot(g, 0.0, -3.0, 0.0)
    _drive(w, (0.0, 1.0, 0.0), 2.0)
    assert w.state.vy == pytest.approx(g.limits.vy_max)


def test_pose_follows_ground(tree_and_grass_world):
    w = tree_and_grass_world
    w.place_robot(load_robot("ghost"), 1.0, 2.0, 0.7)
    T = w.T_odom_base
    assert T[2, 3] == pytest.approx(float(w.ground_height(1.0, 2.0)))
    assert yaw_of(T) == pytest.approx(0.7, abs=0.02)
    n = w.heightfield.normal(np.float64(1.0), np.float64(2.0))
    assert np.allclose(T[:3, 2], n, atol=1e-9)


def test_traversability_grid(tree_and_grass_world):
    w = tree_and_grass_world
    g = w.traversability_grid(0.05)
    assert g.data.dtype == np.uint8 and set(np.unique(g.data)) == {FREE, PLIABLE, RIGID}
    assert g.sample(np.array([[3.0, 0.0]]))[0] == RIGID
    assert g.sample(np.array([[3.0, 0.3]]))[0] == FREE
    assert g.sample(np.array([[3.5, 4.5]]))[0] == PLIABLE
    area = np.count_nonzero(g.data == RIGID) * 0.05**2
    assert area == pytest.approx(np.pi * 0.25**2, rel=0.15)
    cost = w.cost_grid(0.05)
    assert cost.sample(np.array([[3.0, 0.0]]))[0] == 1.0
    assert cost.sample(np.array([[3.5, 4.5]]))[0] == pytest.approx(C["tall_grass"].cost)
    assert cost.sample(np.array([[-2.0, -2.0]]))[0] == pytest.approx(C["lawn"].cost)


def test_class_table():
    kinds = {c.name: c.kind for c in C}
    for n in ("tree_trunk", "dense_bush", "rock", "fence", "wall"):
        assert kinds[n] == "rigid" and C[n].cost == 1.0
    for n in ("tall_grass", "vines", "low_shrub"):
        assert kinds[n] == "pliable" and 0 < C[n].cost < 1 and C[n].volumetric
    for n in ("pavement", "concrete", "mulch", "dirt", "gravel", "lawn"):
        assert kinds[n] == "ground"
    with pytest.raises(ValueError, match="cost"):
        type(C[1])(99, "bad", "rigid", 2.0, (0, 0, 0), "smooth")


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_design(name):
    robot = load_robot("ghost")
    for seed in (0, 3):
        sc = make_scenario(name, seed, robot)
        straight = float(np.hypot(sc.goal[0] - sc.start[0], sc.goal[1] - sc.start[1]))
        assert (95 if name.startswith("L") else 10) <= straight <= (105 if name.startswith("L") else 15)
        safe = sc.safe_route()
        assert safe is not None, f"{name}/{seed}: no safe route"
        trav = sc.world.traversability_grid(sc.grid_resolution)
        crossed = trav.data[safe.cells[:, 0], safe.cells[:, 1]] == PLIABLE
        assert crossed.sum() * sc.grid_resolution > 1.0, f"{name}/{seed}: the safe route must cross pliable vegetation"
        geo = sc.geometry_route()
        if sc.geometry_blocked:
            assert geo is None, f"{name}/{seed}: a geometry-only route must not exist"
        else:
            assert geo is not None and geo.length > safe.length * 1.03, f"{name}/{seed}: geometry-only must detour"
        # start and goal are free of obstacles, robot placed at the start
        assert trav.sample(np.array([sc.start[:2], sc.goal[:2]])).tolist() == [FREE, FREE]
        assert (sc.world.state.x, sc.world.state.y) == sc.start[:2]
        assert np.allclose(sc.waypoints[-1], sc.goal[:2])


def test_scenarios_deterministic_and_seed_dependent():
    robot = load_robot("ghost")
    a, b, c = make_scenario("S2", 4, robot), make_scenario("S2", 4, robot), make_scenario("S2", 5, robot)
    assert np.array_equal(a.world.objects.params, b.world.objects.params) and a.start == b.start
    assert not np.array_equal(a.world.objects.params, c.world.objects.params)
    with pytest.raises(ValueError, match="scenario"):
        make_scenario("S9", 0, robot)


def test_odometry_exact_and_drifting():
    robot = load_robot("ghost")
    sc = make_scenario("S4", 0, robot)
    w = sc.world
    exact, drift = OdometryModel(OdometryConfig(), 1), OdometryModel(OdometryConfig(drift_xy=0.02, drift_yaw=0.01), 1)
    errs = []
    for _ in range(100):
        for _ in range(5):
            w.step((1.0, 0.0, 0.05), 0.02)
        T = w.T_odom_base
        assert np.array_equal(exact.update(T), T)
        errs.append(np.linalg.norm(drift.update(T)[:2, 3] - T[:2, 3]))
    assert errs[0] < 1e-9 and errs[-1] > 1e-3 and np.mean(errs[-20:]) > np.mean(errs[:20])


def test_config_validation_names_field():
    with pytest.raises(ValueError, match="lidar_rate_hz"):
        SimConfig(lidar_rate_hz=7.0)
    with pytest.raises(ValueError, match="scenario"):
        SimConfig(scenario="X")
    with pytest.raises(ValueError, match="drift_xy"):
        OdometryConfig(drift_xy=-1.0)


def test_t1_thin_rails_and_stakes_block_the_straight_line_and_leave_one_gap():
    """T1: a grass band wall to wall with a post-and-rail fence inside, open at one gap off the straight
    line; the rails are thin (the LiDAR's rings mostly pass them at range), the ground truth keeps them."""

    robot = load_robot("ghost")
    for seed in (0, 1000):
        sc = make_scenario("T1", seed, robot)
        w = sc.world
        rails = np.array([i for i, n in enumerate(w.objects.names) if n == "rail"])
        assert rails.size == 4  # two heights, both sides of the gap
        assert np.all(w.objects.params[rails, 3] <= 0.025)  # half thickness: 4-5 cm rails
        xf = float(w.objects.params[rails[0], 0])
        trav = sc.traversability()
        # the straight start-goal line meets a rigid rail or post in the band
        t = np.linspace(0, 1, 400)[:, None]
        line = np.asarray(sc.start[:2]) * (1 - t) + np.asarray(sc.goal[:2]) * t
        r, c, ok = trav.index_of(line)
        assert np.any(trav.data[r[ok], c[ok]] == RIGID), seed
        assert sc.geometry_blocked and sc.geometry_route() is None
        route = sc.safe_route()
        assert route is not None
        y_cross = float(np.interp(xf, route.path[:, 0], route.path[:, 1]))
        gap_edges = sorted(float(w.objects.params[i, 1] + s * w.objects.params[i, 4]) for i in rails[:2] for s in (-1, 1))
        assert any(abs(y_cross - e) < 2.0 for e in gap_edges)  # crosses at the gap
        # at range the LiDAR's rings mostly miss the rails: a few returns from 10 m of rail
        w.place_robot(robot, xf - 6.0, sc.start[1], 0.0)
        ls = w.lidar_scan_labeled(w.T_odom_base @ robot.T_base_lidar, 0)
        assert np.isin(ls.obj, rails).sum() < 60
