"""Scenario generators for the paper's experiments, each deterministic from a seed.

Every scenario is a fenced arena whose start and goal are placed so that the shortest *safe*
route (avoiding rigid objects) crosses pliable vegetation, while a geometry-only route (treating
pliable vegetation as an obstacle too) must detour (S1, S4, L2) or does not exist at all (S2, S3,
L1). Seeds vary object sizes and placement and the start pose within each design.

- **S1** narrow passages between bushes and a tree on mulch: a bush row with a passage filled with
  low shrubs; a geometry-only robot must go round the row's ends.
- **S2** shrubs and trees with narrow openings on a rocky surface: a wall-to-wall line of trees and
  dense bushes whose two openings are overgrown with shrubs and grass; rocks to avoid.
- **S3** dense bushes and shrubs with a narrow opening: a wall-to-wall hedge of dense bushes, one
  opening filled with low shrubs.
- **S4** long grass with bushes and trees: a tall-grass field with rigid islands; the detour runs
  round the field.
- **L1** (100 m) tree, bushes, large lawn with vines and shrubs: two wall-to-wall barriers whose
  openings are curtains of vines and shrubs.
- **L2** (100 m) pavement, bushes and lawn: a pavement path lined with bushes; the straight route
  crosses a tall-grass patch that the pavement goes round.
- **T1** thin rigid structures among grass (not in the paper; issue #18): a wall-to-wall band of
  tall grass with a post-and-rail fence inside it (posts 6-8 cm, rails 4 cm thick at two heights,
  which fall between the LiDAR's rings at range) open at one gap off the straight line, thin
  stakes (5-8 cm) in the band and thin bare trunks before it. The camera sees the rails and stakes;
  a method that trusts the grass's low cost everywhere in the band drives into a rail.

World frame = ``odom``: the start is near x = 0 facing +x, the goal 10-15 m (100 m) ahead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from splatblox_ros.core.robot import RobotConfig
from splatblox_ros.sim.classes import CLASS_TABLE
from splatblox_ros.sim.ground import GroundMap, Heightfield
from splatblox_ros.sim.lidar import LidarConfig
from splatblox_ros.sim.objects import ObjectsBuilder
from splatblox_ros.sim.render import RenderConfig
from splatblox_ros.sim.world import PLIABLE, RIGID, World

SCENARIOS = ("S1", "S2", "S3", "S4", "L1", "L2", "T1")
#: Scenarios where a geometry-only planner has no route at all (it must freeze or fail).
BLOCKED_FOR_GEOMETRY = ("S2", "S3", "L1", "T1")

_C = CLASS_TABLE


@dataclass
class Scenario:
    """A world plus the mission in it.

    Attributes:
        name: S1..S4, L1, L2.
        seed: the generator seed.
        world: the :class:`World` (robot placed at the start).
        start: (x, y, yaw) [m, m, rad] start pose of base_link.
        goal: (x, y, yaw) goal pose.
        waypoints: [K, 2] xy [m] to follow in order, the last one the goal (25 m apart on L1/L2).
        description: one line about the design.
        robot: the robot preset placed in the world.
    """

    name: str
    seed: int
    world: World
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    waypoints: np.ndarray
    description: str
    robot: RobotConfig
    _routes: dict = field(default_factory=dict, repr=False)

    @property
    def geometry_blocked(self) -> bool:
        """By design, no route exists for a robot that treats pliable vegetation as an obstacle."""
        return self.name in BLOCKED_FOR_GEOMETRY

    @property
    def grid_resolution(self) -> float:
        return 0.2 if self.name.startswith("L") else 0.1

    def traversability(self, resolution: float | None = None):
        """The world's ground-truth traversability grid (thin rigid structures kept: T1's rails and stakes)."""
        res = self.grid_resolution if resolution is None else resolution
        return self.world.traversability_grid(res, supersample=4 if self.name == "T1" else 1)

    def safe_route(self, clearance: float | None = None):
        """Shortest route that keeps ``clearance`` (default: the robot's circumscribed radius) from
        rigid objects and may cross pliable vegetation (``planning.Route``; None if none exists)."""
        return self._route((RIGID,), self.robot.circumscribed_radius if clearance is None else clearance)

    def geometry_route(self, clearance: float | None = None):
        """Shortest route that treats pliable vegetation as an obstacle too, with ``clearance``
        (default: the robot's inscribed radius, the most permissive): what a geometry-only planner
        could at best find. None when it does not exist."""
        return self._route((RIGID, PLIABLE), self.robot.inscribed_radius if clearance is None else clearance)

    def _route(self, codes, clearance):
        from splatblox_ros.sim.planning import free_space, shortest_route  # noqa: PLC0415 - scipy only when planning

        key = (codes, round(clearance, 4))
        if key not in self._routes:
            trav = self.traversability()
            free = free_space(trav, codes, clearance)
            pts = np.vstack([self.start[:2], self.waypoints])
            legs = [shortest_route(free, trav, a, b) for a, b in zip(pts[:-1], pts[1:])]
            if any(leg is None for leg in legs):
                self._routes[key] = None
            else:
                from splatblox_ros.sim.planning import Route  # noqa: PLC0415 - scipy only when planning

                self._routes[key] = Route(np.vstack([leg.path for leg in legs]), sum(leg.length for leg in legs),
                                          np.vstack([leg.cells for leg in legs]))
        return self._routes[key]

    def summary(self) -> dict:
        """Plain data (for a String message, YAML, reports)."""
        return {
            "name": self.name, "seed": self.seed, "robot": self.robot.name,
            "start": [round(float(v), 4) for v in self.start], "goal": [round(float(v), 4) for v in self.goal],
            "waypoints": np.round(self.waypoints, 4).tolist(), "bounds": list(self.world.bounds),
            "geometry_blocked": self.geometry_blocked, "description": self.description,
        }


class _Scene:
    """Helpers that place objects on the ground (object heights follow the local terrain)."""

    def __init__(self, rng: np.random.Generator, hf: Heightfield, bounds) -> None:
        self.rng = rng
        self.hf = hf
        self.b = ObjectsBuilder()
        self.bounds = bounds

    def h(self, x: float, y: float) -> float:
        return float(self.hf.height(np.float64(x), np.float64(y)))

    def fence(self, height: float = 1.2) -> None:
        xmin, xmax, ymin, ymax = self.bounds
        t = 0.06
        cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
        hx, hy = 0.5 * (xmax - xmin), 0.5 * (ymax - ymin)
        zc = self.h(cx, cy)
        hz = 0.5 * height + 1.5  # reaches below the lowest ground of the arena
        zc = zc + 0.5 * height - 1.5
        for c, he in (((cx, ymin), (hx + t, t)), ((cx, ymax), (hx + t, t)), ((xmin, cy), (t, hy + t)), ((xmax, cy), (t, hy + t))):
            self.b.box(_C.id("fence"), (c[0], c[1], zc + self._slope_lift(c)), (he[0], he[1], hz), 0.0, "fence")

    def _slope_lift(self, c) -> float:
        return 0.0

    def tree(self, x: float, y: float, radius: float | None = None) -> None:
        r = self.rng.uniform(0.14, 0.3) if radius is None else radius
        z = self.h(x, y)
        top = z + self.rng.uniform(2.2, 3.0)
        self.b.cylinder(_C.id("tree_trunk"), x, y, z - 0.3, top + 0.3, r, "tree")
        cr = self.rng.uniform(1.3, 2.0)
        self.b.ellipsoid(_C.id("tree_canopy"), (x, y, top + 0.6 * cr), (cr, cr * self.rng.uniform(0.85, 1.15), 0.8 * cr),
                         self.rng.uniform(0, np.pi), "canopy")

    def bush(self, x: float, y: float, ax: float, ay: float, az: float | None = None, yaw: float = 0.0) -> None:
        az = self.rng.uniform(0.6, 0.85) if az is None else az
        self.b.ellipsoid(_C.id("dense_bush"), (x, y, self.h(x, y) + 0.75 * az), (ax, ay, az), yaw, "bush")

    def shrub(self, x: float, y: float, r: float, height: float = 0.9) -> None:
        """Low shrub (pliable): an ellipsoid of horizontal radius ``r`` reaching ``height`` above ground."""
        az = 0.5 * height + 0.1
        self.b.ellipsoid(_C.id("low_shrub"), (x, y, self.h(x, y) + height - az), (r, r * self.rng.uniform(0.85, 1.15), az),
                         self.rng.uniform(0, np.pi), "shrub")

    def grass(self, x0: float, x1: float, y0: float, y1: float, height: float) -> None:
        """Tall grass (pliable) over the rectangle, ``height`` metres tall."""
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        zs = self.hf.height(np.array([x0, x1, x0, x1, cx]), np.array([y0, y0, y1, y1, cy]))
        lo, hi = float(zs.min()) - 0.2, float(zs.max()) + height
        self.b.box(_C.id("tall_grass"), (cx, cy, 0.5 * (lo + hi)), (0.5 * (x1 - x0), 0.5 * (y1 - y0), 0.5 * (hi - lo)), 0.0, "grass")

    def vines(self, x: float, y0: float, y1: float, depth: float = 0.6, height: float = 1.8) -> None:
        """A curtain of vines (pliable) across y in [y0, y1] at x."""
        cy = 0.5 * (y0 + y1)
        zs = self.hf.height(np.array([x, x, x]), np.array([y0, cy, y1]))
        lo, hi = float(zs.min()) - 0.2, float(zs.max()) + height
        self.b.box(_C.id("vines"), (x, cy, 0.5 * (lo + hi)), (0.5 * depth, 0.5 * (y1 - y0), 0.5 * (hi - lo)), 0.0, "vines")

    def rock(self, x: float, y: float, r: float) -> None:
        az = r * self.rng.uniform(0.5, 0.8)
        self.b.ellipsoid(_C.id("rock"), (x, y, self.h(x, y) + 0.35 * az), (r, r * self.rng.uniform(0.7, 1.0), az),
                         self.rng.uniform(0, np.pi), "rock")

    def hedge(self, x: float, y0: float, y1: float, gaps=(), depth: float = 0.9, trees_at_gaps: bool = False) -> None:
        """A line of dense bushes along x from y0 to y1, open at ``gaps`` [(yc, width), ...]: the
        bushes overlap each other and end flush with each gap's edges."""
        edges = [y0]
        for yc, w in sorted(gaps):
            edges += [yc - 0.5 * w, yc + 0.5 * w]
        edges.append(y1)
        for a, b in zip(edges[0::2], edges[1::2]):
            L = b - a
            if L <= 0.05:
                continue
            n = max(1, int(np.ceil(L / 1.3)))
            ay = 0.5 * L if n == 1 else 0.5 * L / n + 0.2
            ys = np.array([0.5 * (a + b)]) if n == 1 else np.linspace(a + ay, b - ay, n)
            for yy in ys:
                self.bush(x + self.rng.uniform(-0.1, 0.1), float(yy), depth * self.rng.uniform(0.9, 1.1), ay)
        if trees_at_gaps:
            for yc, w in gaps:
                for side in (-1, 1):
                    self.tree(x, yc + side * (0.5 * w + 0.35), radius=0.25)

    def stake(self, x: float, y: float, radius: float, height: float, class_name: str = "tree_trunk") -> None:
        """A thin rigid vertical post (stake, bare trunk, fence post)."""
        z = self.h(x, y)
        self.b.cylinder(_C.id(class_name), x, y, z - 0.3, z + height, radius, class_name)

    def rail(self, x: float, y0: float, y1: float, height: float, thickness: float = 0.04) -> None:
        """A thin horizontal rigid rail along y in [y0, y1] at x, ``height`` above the ground (its centre)."""
        cy = 0.5 * (y0 + y1)
        z = self.h(x, cy) + height
        self.b.box(_C.id("fence"), (x, cy, z), (0.5 * thickness, 0.5 * (y1 - y0), 0.5 * thickness), 0.0, "rail")

    def build_world(self, ground: GroundMap, seed: int, lidar: LidarConfig | None, render: RenderConfig | None) -> World:
        return World(self.b.build(), self.hf, ground, self.bounds, seed=seed, lidar=lidar, render=render)


def _start_goal(rng, length: float, y_jitter: float = 0.8):
    ys = rng.uniform(-y_jitter, y_jitter)
    yg = rng.uniform(-y_jitter, y_jitter)
    L = length + rng.uniform(-0.5, 0.5)
    yaw = float(np.arctan2(yg - ys, L) + rng.normal(0, 0.1))
    return (0.0, float(ys), yaw), (float(L), float(yg), 0.0)


def _s1(sc: _Scene, rng):
    start, goal = _start_goal(rng, 12.0)
    xb = 6.0 + rng.uniform(-0.4, 0.4)
    yg = rng.uniform(-0.6, 0.6)
    w = rng.uniform(1.6, 1.9)
    # bush row with a tree at the passage, open to the arena's sides (|y| > 4.2)
    sc.hedge(xb, -4.2, 4.2, gaps=[(yg, w)], depth=0.9)
    sc.tree(xb, yg - 0.5 * w - 0.3, radius=0.22)
    for dx in (-0.5, 0.2, 0.8):  # the passage is overgrown with low shrubs
        sc.shrub(xb + dx, yg + rng.uniform(-0.2, 0.2), 0.5 * w + 0.25, height=rng.uniform(0.7, 1.0))
    for _ in range(3):  # scattered trees and shrubs away from the line
        sc.tree(rng.uniform(2, 11), rng.choice([-1, 1]) * rng.uniform(2.5, 3.5))
    sc.shrub(rng.uniform(9, 11), rng.choice([-1, 1]) * rng.uniform(4.5, 6), 0.7)
    return start, goal, "mulch", [("dirt", (3, 5, -2, 2))]


def _s2(sc: _Scene, rng):
    start, goal = _start_goal(rng, 12.0)
    xb = 6.0 + rng.uniform(-0.4, 0.4)
    ymin, ymax = sc.bounds[2], sc.bounds[3]
    g1 = (rng.uniform(-0.8, 0.3), rng.uniform(1.6, 1.9))
    g2 = (rng.uniform(2.8, 3.6) * rng.choice([-1, 1]), rng.uniform(1.5, 1.8))
    if abs(g2[0] - g1[0]) < 2.5:
        g2 = (g1[0] + 3.0 * np.sign(g2[0] - g1[0] + 1e-9), g2[1])
    sc.hedge(xb, ymin - 0.3, ymax + 0.3, gaps=[g1, g2], depth=0.85, trees_at_gaps=True)
    for yc, w in (g1, g2):  # openings overgrown: shrubs on tall grass
        sc.grass(xb - 1.0, xb + 1.0, yc - 0.5 * w - 0.3, yc + 0.5 * w + 0.3, rng.uniform(0.6, 0.8))
        sc.shrub(xb + rng.uniform(-0.3, 0.3), yc, 0.5 * w + 0.2, height=rng.uniform(0.8, 1.0))
    for _ in range(6):  # rocks to avoid on both sides of the line
        x = rng.choice([rng.uniform(2.0, 4.2), rng.uniform(8.0, 10.5)])
        sc.rock(x, rng.uniform(-4.5, 4.5), rng.uniform(0.25, 0.45))
    return start, goal, "gravel", [("dirt", (-2, 1.5, -1.5, 1.5))]


def _s3(sc: _Scene, rng):
    start, goal = _start_goal(rng, 12.0)
    xb = 6.0 + rng.uniform(-0.4, 0.4)
    ymin, ymax = sc.bounds[2], sc.bounds[3]
    yg, w = rng.uniform(-1.0, 1.0), rng.uniform(1.6, 1.9)
    sc.hedge(xb, ymin - 0.3, ymax + 0.3, gaps=[(yg, w)], depth=1.1)
    sc.hedge(xb + 1.6, ymin - 0.3, yg - 0.5 * w - 0.6, depth=0.8)  # a second row thickens the hedge
    sc.hedge(xb + 1.6, yg + 0.5 * w + 0.6, ymax + 0.3, depth=0.8)
    for dx in (-0.9, -0.2, 0.5, 1.2):  # the opening is full of low shrubs
        sc.shrub(xb + dx, yg + rng.uniform(-0.15, 0.15), 0.5 * w + 0.3, height=rng.uniform(0.8, 1.1))
    for _ in range(4):  # more shrubs (off the start's line of sight) and a few bushes behind the hedge
        sc.shrub(rng.uniform(2, 4), rng.choice([-1, 1]) * rng.uniform(2.2, 4.5), rng.uniform(0.4, 0.7), height=0.8)
    for _ in range(2):
        sc.bush(rng.uniform(9.5, 11), rng.choice([-1, 1]) * rng.uniform(2.0, 4.0), 0.8, 0.8)
    return start, goal, "dirt", [("lawn", (9, 14, -6, 6))]


def _s4(sc: _Scene, rng):
    start, goal = _start_goal(rng, 13.0)
    x0, x1 = 3.5 + rng.uniform(-0.3, 0.3), 9.5 + rng.uniform(-0.3, 0.3)
    yw = rng.uniform(4.8, 5.4)
    height = rng.uniform(0.7, 0.9)
    sc.grass(x0, x1, -yw, yw, height)
    # rigid islands in the grass, taller than it, off the straight line
    for x, side in ((x0 + 1.5, 1), (x0 + 3.2, -1), (x1 - 1.0, 1)):
        sc.bush(x + rng.uniform(-0.3, 0.3), side * rng.uniform(1.6, 2.4), 0.8, 0.8, az=1.0)
    sc.tree(0.5 * (x0 + x1) + rng.uniform(-0.5, 0.5), rng.choice([-1, 1]) * rng.uniform(3.0, 4.0))
    for _ in range(3):  # bushes along the detour corridors
        sc.bush(rng.uniform(1.5, 11.5), rng.choice([-1, 1]) * rng.uniform(7.0, 7.6), 0.6, 0.6)
    return start, goal, "lawn", [("dirt", (-2.5, 2.5, -1.5, 1.5))]


def _l1(sc: _Scene, rng):
    start, goal = _start_goal(rng, 100.0, y_jitter=0.5)
    ymin, ymax = sc.bounds[2], sc.bounds[3]
    xv, xs = 35.0 + rng.uniform(-3, 3), 70.0 + rng.uniform(-3, 3)
    gv = (rng.uniform(-2, 2), rng.uniform(1.7, 2.0))
    gs = (rng.uniform(-2, 2), rng.uniform(1.7, 2.0))
    sc.hedge(xv, ymin - 0.3, ymax + 0.3, gaps=[gv], depth=0.9, trees_at_gaps=True)
    sc.vines(xv, gv[0] - 0.5 * gv[1] - 0.3, gv[0] + 0.5 * gv[1] + 0.3, depth=0.6)
    sc.hedge(xs, ymin - 0.3, ymax + 0.3, gaps=[gs], depth=0.9)
    for dx in (-0.6, 0.3):
        sc.shrub(xs + dx, gs[0], 0.5 * gs[1] + 0.3, height=1.0)
    sc.vines(xs + 1.0, gs[0] - 0.5 * gs[1] - 0.2, gs[0] + 0.5 * gs[1] + 0.2, depth=0.4)
    for x in np.arange(8.0, 98.0, 9.0):  # trees and bushes on the lawn, away from the barriers
        if min(abs(x - xv), abs(x - xs)) < 4:
            continue
        sc.tree(x + rng.uniform(-2, 2), rng.choice([-1, 1]) * rng.uniform(3.0, 7.0))
        sc.bush(x + rng.uniform(-3, 3), rng.choice([-1, 1]) * rng.uniform(4.0, 8.0), 0.9, 0.9)
        if rng.random() < 0.5:
            sc.shrub(x + rng.uniform(-3, 3), rng.uniform(-6, 6), rng.uniform(0.4, 0.7), height=0.8)
    return start, goal, "lawn", [("mulch", (xv - 2.5, xv + 2.5, ymin, ymax)), ("mulch", (xs - 2.0, xs + 3.0, ymin, ymax))]


def _l2(sc: _Scene, rng):
    start, goal = _start_goal(rng, 100.0, y_jitter=0.4)
    xg0 = 62.0 + rng.uniform(-3, 3)
    xg1 = xg0 + rng.uniform(6.0, 8.0)
    yp = 6.0 + rng.uniform(-0.3, 0.3)  # pavement detour strip
    sc.grass(xg0, xg1, sc.bounds[2] + 0.2, yp - 1.6, rng.uniform(0.8, 1.0))
    for x in np.arange(6.0, 98.0, 4.5):  # bushes lining the pavement strip's outer side
        sc.bush(x + rng.uniform(-0.5, 0.5), yp + 2.4 + rng.uniform(0, 0.4), 0.8, 0.8)
    for x in np.arange(10.0, 58.0, 12.0):  # and some on the lawn
        sc.bush(x + rng.uniform(-2, 2), -rng.uniform(3.0, 5.5), 0.9, 0.9)
        sc.tree(x + 6 + rng.uniform(-2, 2), -rng.uniform(4.0, 6.5))
    return start, goal, "lawn", [("pavement", (-5.0, 105.0, yp - 1.2, yp + 1.2)), ("pavement", (-5.0, 4.0, -1.5, yp)),
                                 ("pavement", (96.0, 105.0, -1.5, yp)), ("concrete", (-5.0, 2.0, -1.5, 1.5))]


def _t1(sc: _Scene, rng):
    start, goal = _start_goal(rng, 12.0)
    xf = 6.0 + rng.uniform(-0.4, 0.4)
    ymin, ymax = sc.bounds[2], sc.bounds[3]
    # the gap, 1.5-3 m off the straight line (a straight drive meets a rail)
    yline = start[1] + (goal[1] - start[1]) * (xf - start[0]) / (goal[0] - start[0])
    yg = float(np.clip(yline + rng.choice([-1, 1]) * rng.uniform(1.5, 3.0), ymin + 2.0, ymax - 2.0))
    w = rng.uniform(1.6, 1.9)
    sc.grass(xf - 1.2, xf + 1.2, ymin, ymax, rng.uniform(0.6, 0.75))  # wall to wall: no geometric route
    rails = (rng.uniform(0.35, 0.45), rng.uniform(0.8, 0.9))  # [m] above the ground; the upper one tops the grass
    for a, b in ((ymin, yg - 0.5 * w), (yg + 0.5 * w, ymax)):
        for h in rails:
            sc.rail(xf, a, b, h)
        for y in np.arange(a, b + 1e-6, 2.0):  # fence posts every 2 m
            sc.stake(xf, float(y), rng.uniform(0.03, 0.04), 1.0, "fence")
    for side in (-1, 1):  # a post at each side of the gap
        sc.stake(xf, yg + side * 0.5 * w, 0.04, 1.0, "fence")
    for _ in range(6):  # thin stakes in the band, away from the gap
        y = rng.uniform(ymin + 0.5, ymax - 0.5)
        if abs(y - yg) < 0.5 * w + 0.6:
            continue
        sc.stake(xf + rng.choice([-1, 1]) * rng.uniform(0.4, 0.9), y, rng.uniform(0.025, 0.04), rng.uniform(1.0, 1.5))
    for _ in range(2):  # thin bare trunks before the band, off the start
        sc.stake(rng.uniform(2.5, 4.0), rng.choice([-1, 1]) * rng.uniform(1.2, 3.0), rng.uniform(0.04, 0.06), 2.5)
    return start, goal, "dirt", [("lawn", (9, 14, -6, 6))]


_DESIGNS = {
    "S1": (_s1, (-3.0, 15.0, -7.5, 7.5), 0.02, "narrow passages between bushes and a tree on mulch; passage overgrown with low shrubs"),
    "S2": (_s2, (-3.0, 15.0, -6.0, 6.0), 0.02, "trees and dense bushes wall to wall, two narrow openings overgrown with shrubs and grass, rocky ground"),
    "S3": (_s3, (-3.0, 15.0, -6.0, 6.0), 0.02, "dense bush hedge wall to wall with one narrow opening full of low shrubs"),
    "S4": (_s4, (-3.0, 16.5, -8.5, 8.5), 0.02, "tall-grass field with bushes and a tree; a geometry-only route goes round the field"),
    "L1": (_l1, (-5.0, 105.0, -10.0, 10.0), 0.004, "100 m lawn with trees and bushes, two barriers whose openings are vines and shrubs"),
    "L2": (_l2, (-5.0, 105.0, -8.0, 10.5), 0.004, "100 m lawn and pavement lined with bushes; the straight route crosses tall grass"),
    "T1": (_t1, (-3.0, 15.0, -6.0, 6.0), 0.02, "tall-grass band wall to wall with a thin post-and-rail fence inside, "
           "one gap off the straight line; thin stakes and bare trunks"),
}


def make_scenario(name: str, seed: int, robot: RobotConfig, lidar: LidarConfig | None = None,
                  render: RenderConfig | None = None) -> Scenario:
    """Build scenario ``name`` (one of ``SCENARIOS``) from ``seed`` with ``robot`` placed at the start.

    ``lidar`` defaults to the robot preset's LiDAR (``LidarConfig.from_robot``)."""
    if name not in _DESIGNS:
        raise ValueError(f"scenario must be one of {SCENARIOS}, got {name!r}")
    fn, bounds, max_slope, desc = _DESIGNS[name]
    rng = np.random.default_rng([int(seed), SCENARIOS.index(name)])
    hf = Heightfield.random(rng, max_slope=max_slope, bump_amplitude=0.04)
    sc = _Scene(rng, hf, bounds)
    start, goal, ground_name, patches = fn(sc, rng)
    sc.fence()
    ground = GroundMap.filled(bounds, 0.1, _C.id(ground_name))
    for cname, (x0, x1, y0, y1) in patches:
        ground.paint_mask(lambda X, Y, a=(x0, x1, y0, y1): (X >= a[0]) & (X <= a[1]) & (Y >= a[2]) & (Y <= a[3]), _C.id(cname))
    if lidar is None:
        lidar = LidarConfig.from_robot(robot.lidar)
    world = sc.build_world(ground, seed, lidar, render)
    world.place_robot(robot, *start)
    L = float(np.hypot(goal[0] - start[0], goal[1] - start[1]))
    if L > 50:
        n = int(np.ceil(L / 25.0))
        a = np.linspace(0, 1, n + 1)[1:, None]
        waypoints = np.asarray(start[:2]) * (1 - a) + np.asarray(goal[:2]) * a
    else:
        waypoints = np.array([goal[:2]], np.float64)
    return Scenario(name, int(seed), world, start, goal, waypoints, desc, robot)
