"""splatblox-frame benchmarks (issue: single-frame inspection tool), on the real KITTI object frame
000001 (120,268 points, 1242 x 375 image) with oracle label costs (the labelled 2D boxes cost 1,
everything else 0), the whole pipeline in-process: projection, LiDAR ESDF, cost volume (spawn,
optimisation within the gsplat budget, points), front-region ESDF, fusion, costmap, and the
output files (npz, npy, PNGs).

- ``frame.kitti_gsplat``: the default configuration (Gaussian-splat cost volume). Target 5 s.
- ``frame.kitti_projected``: the ``projected`` cost volume (LiDAR points painted with the costs).

Reference: reading the three input files and projecting the scan into the image, i.e. the I/O and
projection floor every configuration pays. Run ``python -m splatblox_ros.benchmarks.frame`` for
the wall time of every stage (one cold run, then the median of warm runs).

The data come from ``splatblox-bench --data DIR`` (a folder holding ``kitti_object/``, or a KITTI
object folder itself: ``velodyne/``, ``image_2/``, ``calib/``, ``label_2/``), ``$SPLATBLOX_SHARED_DATA``
or ``../shared/data`` next to the repository; where they are absent both benchmarks are skipped.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

from splatblox_ros.benchmarks import Skipped, benchmark, data_root

FRAME = "000001"


def _data_root() -> Path:
    """The KITTI object folder holding frame ``FRAME``; raises ``Skipped`` naming what is missing."""
    root = data_root()
    kitti = root / "kitti_object" if (root / "kitti_object").is_dir() else root
    if not (kitti / "velodyne").is_dir():
        raise Skipped(f"no KITTI object data at {root} (neither kitti_object/ nor velodyne/ there; "
                      "point splatblox-bench --data DIR at KITTI object data)")
    need = [kitti / "velodyne" / f"{FRAME}.bin", kitti / "image_2" / f"{FRAME}.png", kitti / "calib" / f"{FRAME}.txt",
            kitti / "label_2" / f"{FRAME}.txt"]
    missing = [p for p in need if not p.is_file()]
    if missing:
        raise Skipped(f"KITTI object frame {FRAME} not found ({missing[0]} is missing; "
                      "point splatblox-bench --data DIR at KITTI object data)")
    return kitti


def _inputs(backend: str):
    """Everything a run needs, read once: (paths, points, cost image, calib, robot, cfg, out dir)."""
    import cv2

    from splatblox_ros.core.robot import load_robot
    from splatblox_ros.datasets import frame as F
    from splatblox_ros.datasets.calib import read_frame_calib
    from splatblox_ros.datasets.kitti import read_labels
    from splatblox_ros.datasets.pointfiles import read_points

    root = _data_root()
    paths = {"points": root / "velodyne" / f"{FRAME}.bin", "image": root / "image_2" / f"{FRAME}.png",
             "calib": root / "calib" / f"{FRAME}.txt"}
    rgb = F.read_image(paths["image"])
    labels = np.zeros(rgb.shape[:2], np.uint8)
    for o in read_labels(root / "label_2" / f"{FRAME}.txt"):
        if o.type != "DontCare":
            x1, y1, x2, y2 = (int(round(v)) for v in o.bbox)
            labels[y1 : y2 + 1, x1 : x2 + 1] = 1
    tmp = Path(tempfile.mkdtemp(prefix="splatblox_bench_frame_"))
    cv2.imwrite(str(tmp / "labels.png"), labels)
    cost = F.label_cost_image(F.read_label_image(tmp / "labels.png", (rgb.shape[1], rgb.shape[0])), {0: 0.0, 1: 1.0})
    calib = read_frame_calib(paths["calib"], (rgb.shape[1], rgb.shape[0]))
    points = read_points(paths["points"]).xyz
    (tmp / "config.yaml").write_text(f"mapper: {{backend: {backend}}}\n")
    cfg = F.load_pipeline_config(tmp / "config.yaml")
    return paths, rgb, points, cost, calib, load_robot("ghost"), cfg, tmp


def _reference(paths):
    from splatblox_ros.datasets import frame as F
    from splatblox_ros.datasets.calib import read_frame_calib
    from splatblox_ros.datasets.pointfiles import read_points

    def ref():
        rgb = F.read_image(paths["image"])
        calib = read_frame_calib(paths["calib"], (rgb.shape[1], rgb.shape[0]))
        return F.project_points(read_points(paths["points"]).xyz, calib)

    return ref


def _setup(backend: str):
    from splatblox_ros.datasets import frame as F

    paths, rgb, points, cost, calib, robot, cfg, tmp = _inputs(backend)

    def run():
        result = F.run_frame(points, cost, calib, robot, cfg)
        F.write_outputs(tmp / "out", result, rgb, cfg)
        return result

    return run, _reference(paths)


@benchmark("frame.kitti_gsplat", reference="read scan + image + calib and project the scan (I/O floor)",
           target_ms=5000.0, repeats=3, warmup=1)
def _kitti_gsplat():
    return _setup("gsplat")


@benchmark("frame.kitti_projected", reference="read scan + image + calib and project the scan (I/O floor)",
           target_ms=5000.0, repeats=3, warmup=1)
def _kitti_projected():
    return _setup("projected")


def stage_timings(backend: str = "gsplat", warm_runs: int = 3) -> dict[str, tuple[float, float]]:
    """Per stage: (cold ms, median warm ms) of the whole frame in-process (outputs written too)."""
    import time

    from splatblox_ros.datasets import frame as F

    paths, rgb, points, cost, calib, robot, cfg, tmp = _inputs(backend)
    runs = []
    for _ in range(1 + warm_runs):
        t0 = time.perf_counter()
        tm: dict[str, float] = {}
        result = F.run_frame(points, cost, calib, robot, cfg, tm)
        t1 = time.perf_counter()
        F.write_outputs(tmp / "out", result, rgb, cfg)
        tm["write"] = (time.perf_counter() - t1) * 1e3
        tm["total"] = (time.perf_counter() - t0) * 1e3
        runs.append(tm)
    return {k: (runs[0][k], statistics.median(r[k] for r in runs[1:])) for k in runs[0]}


if __name__ == "__main__":
    for backend in sys.argv[1:] or ["gsplat", "projected"]:
        print(f"splatblox-frame on KITTI {FRAME}, {backend} cost volume: stage, cold ms, warm median ms")
        for stage, (cold, warm) in stage_timings(backend).items():
            print(f"  {stage:18s} {cold:9.1f} {warm:9.1f}")
