"""The benchmark report: markdown tables in the paper's format, JSON records and figures.

Tables I/II: one row per method, per scenario the columns SR (%) up, NTL down, FR (%) down,
TRG (s) down; in each column the best value is **bold** and the second best <u>underlined</u>
(ties share the mark; NTL/TRG only over methods with a success). JSON: ``records`` as
``{scenario, method, robot, trials, sr, fr, ntl, trg}`` (sr, fr in percent), ``trials``: one record
per trial (``TrialResult.record``: scenario, method, seed, outcome, freeze reason, path length,
time, collisions, NTL, ...), plus run metadata.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from splatblox_ros.navbench.metrics import Summary, TrialResult, group, summarise

METHOD_LABELS = {
    "dwa": "DWA (laserscan)",
    "lidar_esdf": "LiDAR ESDF only (Nvblox-style)",
    "ours_means": "Ours, Gaussian means only",
    "ours_all": "Ours, all Gaussian points",
}
METHOD_COLOURS = {"dwa": "tab:orange", "lidar_esdf": "tab:blue", "ours_means": "tab:purple", "ours_all": "tab:red"}
NOT_AVAILABLE = ("The paper's learned baselines GA-Nav, MIM and VERN are not compared: their code and weights are "
                 "not available here, and they are not re-implemented or invented.")


def summaries(results: list[TrialResult]) -> list[Summary]:
    return [summarise(rs) for rs in group(results).values()]


def _fmt(v: float | None, digits: int) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _marks(values: list[float | None], higher_better: bool) -> list[str]:
    """'best' / 'second' / '' per value (None never marked)."""
    vals = sorted({v for v in values if v is not None}, reverse=higher_better)
    out = []
    for v in values:
        if v is None or not vals:
            out.append("")
        elif v == vals[0]:
            out.append("best")
        elif len(vals) > 1 and v == vals[1]:
            out.append("second")
        else:
            out.append("")
    return out


def _mark(text: str, mark: str) -> str:
    return f"**{text}**" if mark == "best" else f"<u>{text}</u>" if mark == "second" else text


def paper_table(sums: list[Summary], scenarios: list[str], methods: list[str]) -> str:
    """Markdown: methods x (scenario: SR, NTL, FR, TRG), best bold, second underlined."""
    by = {(s.scenario, s.method): s for s in sums}
    head = "| Method | " + " | ".join(f"{sc} SR (%) ↑ | {sc} NTL ↓ | {sc} FR (%) ↓ | {sc} TRG (s) ↓" for sc in scenarios) + " |"
    sep = "|---|" + "---:|" * (4 * len(scenarios))
    cells: dict[str, list[str]] = {m: [] for m in methods}
    for sc in scenarios:
        rows = [by.get((sc, m)) for m in methods]
        cols = [
            ([None if r is None else r.sr for r in rows], True, 0),
            ([None if r is None else r.ntl for r in rows], False, 2),
            ([None if r is None else r.fr for r in rows], False, 0),
            ([None if r is None else r.trg for r in rows], False, 1),
        ]
        for vals, hb, dig in cols:
            for m, v, mk in zip(methods, vals, _marks(vals, hb)):
                cells[m].append(_mark(_fmt(v, dig), mk))
    lines = [head, sep]
    for m in methods:
        lines.append(f"| {METHOD_LABELS.get(m, m)} | " + " | ".join(cells[m]) + " |")
    trials = sorted({s.trials for s in sums if s.scenario in scenarios})
    lines.append("")
    lines.append(f"Trials per cell: {', '.join(map(str, trials))}.")
    return "\n".join(lines)


def variant_table(sums: list[Summary], title: str) -> str:
    """Markdown: one row per (variant, scenario): trials, SR, FR, NTL, TRG, collisions."""
    lines = [f"| {title} | scenario | method | trials | SR (%) | FR (%) | NTL | TRG (s) | collisions |", "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for s in sums:
        lines.append(f"| {s.variant or 'clean'} | {s.scenario} | {s.method} | {s.trials} | {_fmt(s.sr, 0)} | {_fmt(s.fr, 0)} | "
                     f"{_fmt(s.ntl, 2)} | {_fmt(s.trg, 1)} | {s.collisions} |")
    return "\n".join(lines)


def outcome_list(results: list[TrialResult]) -> str:
    """Markdown list of the failed trials with their reason (what went wrong, honestly)."""
    bad = [r for r in results if not r.success]
    if not bad:
        return "Every trial reached its goal."
    def where(r: TrialResult) -> str:
        if r.outcome == "error" or not math.isfinite(r.final_distance):
            return ""
        return f" ({r.path_length:.1f} m driven in {r.time_s:.0f} s, ended {r.final_distance:.1f} m from the goal)"

    return "\n".join(f"- {r.scenario} {r.method}{' (' + r.variant + ')' if r.variant else ''} seed {r.seed}: {r.outcome}"
                     f"{' - ' + r.detail if r.detail else ''}{where(r)}" for r in bad)


def ordering_violations(sums: list[Summary], scenarios: list[str], ours: str = "ours_all",
                        baselines: tuple[str, ...] = ("dwa", "lidar_esdf")) -> list[str]:
    """Where ``ours`` is worse than a baseline in SR (or equal SR and higher FR): the acceptance ordering."""
    by = {(s.scenario, s.method, s.variant): s for s in sums}
    out = []
    for sc in scenarios:
        o = by.get((sc, ours, ""))
        for b in baselines:
            s = by.get((sc, b, ""))
            if o is None or s is None:
                continue
            if o.sr < s.sr or (o.sr == s.sr and o.fr > s.fr):
                out.append(f"{sc}: {ours} SR {o.sr:.0f}% FR {o.fr:.0f}% vs {b} SR {s.sr:.0f}% FR {s.fr:.0f}%")
    return out


def records(sums: list[Summary]) -> list[dict]:
    return [s.record() for s in sums]


def write_json(path: Path, tables: dict[str, list[Summary]], meta: dict, results: list[TrialResult]) -> None:
    doc = {"meta": meta, "records": records(tables.get("short", []) + tables.get("long", [])),
           "tables": {k: records(v) for k, v in tables.items()}, "trials": [r.record() for r in results]}
    path.write_text(json.dumps(doc, indent=1, default=float) + "\n")


# ------------------------------------------------------------------------------------------ figures


def trajectory_figure(path: Path, scenario, results: list[TrialResult], title: str = "") -> None:
    """Top view: objects by class (rigid dark, pliable light green), start, goal, each method's path."""
    import matplotlib  # noqa: PLC0415 - matplotlib only when a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - matplotlib only when a figure is drawn
    from matplotlib.colors import ListedColormap  # noqa: PLC0415 - matplotlib only when a figure is drawn
    from matplotlib.lines import Line2D  # noqa: PLC0415 - matplotlib only when a figure is drawn

    world = scenario.world
    res = scenario.grid_resolution
    trav = scenario.traversability(res)
    xmin, xmax, ymin, ymax = world.bounds
    aspect = (ymax - ymin) / (xmax - xmin)
    fig, ax = plt.subplots(figsize=(9, max(2.5, 9 * aspect)))
    cmap = ListedColormap(["#f4f1e8", "#9fd67a", "#1f4d2b"])
    ax.imshow(trav.data, origin="lower", cmap=cmap, vmin=0, vmax=2, interpolation="nearest",
              extent=(trav.origin[0] - res / 2, trav.origin[0] + res * (trav.cols - 0.5), trav.origin[1] - res / 2,
                      trav.origin[1] + res * (trav.rows - 0.5)))
    handles = [Line2D([], [], color="#1f4d2b", lw=6, label="rigid (tree, dense bush, rock, fence)"),
               Line2D([], [], color="#9fd67a", lw=6, label="pliable (grass, shrub, vines)")]
    for r in results:
        if len(r.trajectory) < 2:
            continue
        c = METHOD_COLOURS.get(r.method, "k")
        ax.plot(r.trajectory[:, 1], r.trajectory[:, 2], "-", color=c, lw=1.6)
        end = r.trajectory[-1]
        ax.plot(end[1], end[2], "o" if r.success else "x", color=c, ms=7, mew=2)
        handles.append(Line2D([], [], color=c, lw=2, label=f"{METHOD_LABELS.get(r.method, r.method)}: {r.outcome}"))
    ax.plot(*scenario.start[:2], "k^", ms=9)
    ax.plot(*scenario.goal[:2], "k*", ms=13)
    if len(scenario.waypoints) > 1:
        ax.plot(scenario.waypoints[:-1, 0], scenario.waypoints[:-1, 1], "kD", ms=5)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"{scenario.name} seed {scenario.seed}: {scenario.description}", fontsize=9)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def ablation_figure(path: Path, fraction: list[Summary], depth: list[Summary]) -> None:
    """SR vs sample fraction (left) and vs front grid depth (right), as the paper's Fig. 6."""
    import matplotlib  # noqa: PLC0415 - matplotlib only when a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - matplotlib only when a figure is drawn

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for ax, sums, xlabel, key in ((axes[0], fraction, "sample fraction per Gaussian", "sample fraction"),
                                  (axes[1], depth, "front grid depth [m]", "front depth")):
        xs = [float(s.variant.replace(key, "").replace("m", "").strip()) for s in sums]
        order = np.argsort(xs)
        ax.plot(np.asarray(xs)[order], np.asarray([s.sr for s in sums])[order], "o-", color="tab:red", label="SR")
        ax.plot(np.asarray(xs)[order], np.asarray([s.fr for s in sums])[order], "s--", color="tab:gray", label="FR")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("% of trials (S3)")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)

