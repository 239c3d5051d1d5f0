"""Read a recording of the graph's outputs and turn it into figures and a text summary.

Used by ``splatblox-demo`` and by the end-to-end test (which asserts on the same numbers).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from splatblox_ros.bag.messages import read_messages
from splatblox_ros.convert.esdf import esdf_from_cloud
from splatblox_ros.convert.geometry import transform_from_odometry
from splatblox_ros.convert.image import compressed_to_rgb, image_to_array, rgb_from_image
from splatblox_ros.convert.occupancy import occupancy_to_grid
from splatblox_ros.convert.time import stamp_to_ns
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.robot import RobotConfig
from splatblox_ros.core.tf import OdometryTfBuffer, TransformError
from splatblox_ros.core.traversability.region import FrontRegion

ODOM = "/lio_sam/mapping/odometry"
OCC_BLOCKED = 99  # OccupancyGrid value of Nav2's inscribed cost: a footprint there collides


@dataclass
class Recording:
    """Messages per topic as ``(receive_ns, header_stamp_ns, msg)``, in receive order."""

    topics: dict[str, list[tuple[int, int, object]]] = field(default_factory=dict)

    @classmethod
    def load(cls, path: Path | str, topics=None) -> Recording:
        rec = cls()
        for topic, msg, recv_ns in read_messages(path, topics):
            header = getattr(msg, "header", None)
            stamp = stamp_to_ns(header.stamp) if header is not None else recv_ns
            rec.topics.setdefault(topic, []).append((recv_ns, stamp, msg))
        return rec

    def count(self, topic: str) -> int:
        return len(self.topics.get(topic, []))

    def rate_hz(self, topic: str) -> float:
        """Messages per second of receive time (the recorder's clock: sim time under use_sim_time)."""
        m = self.topics.get(topic, [])
        if len(m) < 2:
            return 0.0
        span = (m[-1][0] - m[0][0]) / 1e9
        return (len(m) - 1) / span if span > 0 else 0.0

    def latencies_s(self, topic: str) -> np.ndarray:
        """Receive time minus header stamp [s] per message (the header stamp is the scan's stamp)."""
        return np.array([(r - s) / 1e9 for r, s, _ in self.topics.get(topic, [])])

    def by_stamp(self, topic: str) -> dict[int, object]:
        return {s: m for _, s, m in self.topics.get(topic, [])}

    def nearest(self, topic: str, stamp_ns: int, before: bool = False):
        best, best_dt = None, None
        for _, s, m in self.topics.get(topic, []):
            if before and s > stamp_ns:
                continue
            dt = abs(s - stamp_ns)
            if best_dt is None or dt < best_dt:
                best, best_dt = (s, m), dt
        return best

    def tf(self, robot: RobotConfig) -> OdometryTfBuffer:
        buf = OdometryTfBuffer("odom", robot.frame("base"), window_ns=10**15, tolerance_ns=100_000_000)
        buf.add_static(robot.frame("base"), robot.frame("lidar"), robot.T_base_lidar)
        for _, s, m in sorted(self.topics.get(ODOM, []), key=lambda x: x[1]):
            buf.add_odometry(s, transform_from_odometry(m))
        return buf


def blocked_but_fused_free(fused: Grid2D, lidar: Grid2D, mask: np.ndarray | None = None) -> tuple[int, int]:
    """Cells (of the fused grid) traversable in the fused costmap but blocked in the LiDAR one.

    Returns (that count, the count of the opposite: blocked in fused, free in LiDAR). Blocked means
    inscribed or lethal (>= 99); unknown cells count as neither.
    """
    X, Y = fused.cell_centres()
    lid = lidar.sample(np.stack([X.ravel(), Y.ravel()], 1), fill=-1).reshape(fused.shape)
    f = fused.data.astype(np.int16)
    lid = lid.astype(np.int16)
    known = (f >= 0) & (lid >= 0)
    if mask is not None:
        known &= mask
    freed = known & (f < OCC_BLOCKED) & (lid >= OCC_BLOCKED)
    added = known & (f >= OCC_BLOCKED) & (lid < OCC_BLOCKED)
    return int(freed.sum()), int(added.sum())


def _camera_rgb(rec: Recording, stamp_ns: int):
    for topic in ("/camera/image_raw", "/camera/image_raw/compressed"):
        hit = rec.nearest(topic, stamp_ns)
        if hit is not None:
            msg = hit[1]
            return hit[0], (compressed_to_rgb(msg) if hasattr(msg, "format") else rgb_from_image(msg))
    return None, None


def write_report(rec: Recording, robot: RobotConfig, out: Path, rate: float = 1.0, bag: Path | None = None,
                 region: FrontRegion | None = None) -> str:
    """Write overview.png, one PNG per panel and summary.txt into ``out``; return the summary text."""
    import matplotlib  # noqa: PLC0415 - matplotlib only when a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - matplotlib only when a figure is drawn

    region = region or FrontRegion()
    lines = [f"splatblox demo summary{f' ({bag})' if bag else ''}", "", "messages per topic (rate in sim time):"]
    for t in sorted(rec.topics):
        lines.append(f"  {t:34s} {rec.count(t):5d} msgs  {rec.rate_hz(t):6.2f} Hz")
    lat = rec.latencies_s("/fused_esdf") / rate  # sim-time latency at replay rate r -> wall time
    if lat.size:
        lines += ["", f"latency scan stamp -> /fused_esdf (wall, at rate {rate}): median {np.median(lat):.3f} s, "
                      f"p95 {np.percentile(lat, 95):.3f} s, over {lat.size} updates"]
    glat = rec.latencies_s("/gsplat/esdf") / rate
    if glat.size:
        lines.append(f"latency scan stamp -> /gsplat/esdf: median {np.median(glat):.3f} s, p95 {np.percentile(glat, 95):.3f} s")
    fused_cm = rec.by_stamp("/fused_costmap")
    lidar_cm = rec.by_stamp("/lidar_esdf/costmap")
    tf = rec.tf(robot)
    freed_front = []
    common = sorted(set(fused_cm) & set(lidar_cm))
    for s in common:
        try:
            T = tf.lookup("odom", robot.frame("base"), s)
        except TransformError:
            continue
        fg = occupancy_to_grid(fused_cm[s])
        lg = occupancy_to_grid(lidar_cm[s])
        freed, added = blocked_but_fused_free(fg, lg, region.grid_mask(fg, T))
        freed_front.append((s, freed, added))
    if freed_front:
        cell = occupancy_to_grid(fused_cm[common[0]]).resolution ** 2
        f = np.array([x[1] for x in freed_front]) * cell
        a = np.array([x[2] for x in freed_front]) * cell
        lines += ["", "front region: traversable in /fused_costmap but blocked (inscribed/lethal) in /lidar_esdf/costmap:",
                  f"  mean {f.mean():.2f} m^2, max {f.max():.2f} m^2 over {len(f)} costmaps "
                  f"(blocked in fused but free in LiDAR: mean {a.mean():.2f} m^2)"]
    else:
        lines += ["", "no pair of fused and LiDAR costmaps with the same stamp was recorded"]
    # the frame to draw: where the fusion changed the most (the largest front area freed), else the
    # first fused update after the newest GSplat ESDF
    fused = rec.topics.get("/fused_esdf", [])
    if fused:
        best = max(freed_front, key=lambda x: x[1], default=None)
        if best is not None and best[1] > 0:
            s_draw, why = best[0], "largest front area freed by the fusion"
        else:
            gs = rec.topics.get("/gsplat/esdf", [])
            after = [s for _, s, _ in fused if gs and s >= gs[-1][1]]
            s_draw, why = (after[0] if after else fused[-1][1]), "newest GSplat ESDF"
        _draw(rec, robot, region, s_draw, out, plt)
        lines += ["", f"figures drawn at stamp {s_draw / 1e9:.2f} s ({why}): overview.png"]
    text = "\n".join(lines) + "\n"
    (out / "summary.txt").write_text(text)
    return text


def _draw(rec: Recording, robot: RobotConfig, region: FrontRegion, stamp: int, out: Path, plt) -> None:
    tf = rec.tf(robot)
    try:
        T = tf.lookup("odom", robot.frame("base"), stamp)
    except TransformError:
        T = None
    panels = []
    cam_stamp, rgb = _camera_rgb(rec, stamp)
    cost = rec.nearest("/traversability/cost_image", cam_stamp if cam_stamp else stamp)
    panels.append(("camera + cost overlay", "image", (rgb, image_to_array(cost[1]) if cost else None)))
    for title, topic in (("GSplat ESDF", "/gsplat/esdf"), ("LiDAR ESDF", "/lidar_esdf/esdf"), ("fused ESDF", "/fused_esdf")):
        hit = rec.nearest(topic, stamp, before=True)
        panels.append((title, "esdf", esdf_from_cloud(hit[1]) if hit else None))
    hit = rec.nearest("/fused_costmap", stamp)
    panels.append(("fused costmap", "costmap", occupancy_to_grid(hit[1]) if hit else None))
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 5))
    for ax, (title, kind, data) in zip(axes, panels):
        _panel(ax, title, kind, data, T, robot, region)
    fig.tight_layout()
    fig.savefig(out / "overview.png", dpi=90)
    plt.close(fig)
    for title, kind, data in panels:
        fig, ax = plt.subplots(figsize=(6, 6))
        _panel(ax, title, kind, data, T, robot, region)
        fig.tight_layout()
        slug = "".join(c if c.isalnum() else "_" for c in title.lower()).strip("_").replace("___", "_")
        fig.savefig(out / f"{slug}.png", dpi=90)
        plt.close(fig)


def _panel(ax, title, kind, data, T, robot: RobotConfig, region: FrontRegion) -> None:
    ax.set_title(title)
    if data is None or (kind == "image" and data[0] is None):
        ax.text(0.5, 0.5, "not received", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return
    if kind == "image":
        rgb, cost = data
        ax.imshow(rgb)
        if cost is not None and cost.shape[:2] == rgb.shape[:2]:
            im = ax.imshow(np.ma.masked_invalid(cost), cmap="RdYlGn_r", vmin=0, vmax=1, alpha=0.55)
            ax.figure.colorbar(im, ax=ax, fraction=0.046, label="traversability cost (NaN: clear)")
        ax.set_axis_off()
        return
    g: Grid2D = data
    r = g.resolution / 2
    extent = (g.origin[0] - r, g.xs()[-1] + r, g.origin[1] - r, g.ys()[-1] + r)
    if kind == "esdf":
        cmap = plt_cmap("turbo_r")
        im = ax.imshow(np.ma.masked_invalid(np.clip(g.data, -0.5, 3.0)), origin="lower", extent=extent, cmap=cmap, vmin=-0.5, vmax=3.0)
        ax.figure.colorbar(im, ax=ax, fraction=0.046, label="distance [m]")
    else:
        vals = np.ma.masked_less(g.data.astype(float), 0)
        im = ax.imshow(vals, origin="lower", extent=extent, cmap="magma_r", vmin=0, vmax=100)
        ax.figure.colorbar(im, ax=ax, fraction=0.046, label="occupancy (Nav2 costs)")
    if T is not None:
        c = region.corners(T)
        ax.plot(*np.vstack([c, c[:1]]).T, "c-", lw=1.5, label="front region")
        fp = robot.footprint_polygon() @ T[:2, :2].T + T[:2, 3]
        ax.plot(*np.vstack([fp, fp[:1]]).T, "w-", lw=2.0, label="footprint")
        ax.legend(loc="lower right", fontsize=7)
    ax.set_xlabel("x [m] (odom)")
    ax.set_ylabel("y [m]")


def plt_cmap(name: str):
    import matplotlib  # noqa: PLC0415 - matplotlib only when a figure is drawn

    cmap = matplotlib.colormaps[name].copy()
    cmap.set_bad("0.6")
    return cmap
