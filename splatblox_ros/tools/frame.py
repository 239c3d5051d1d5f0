"""``splatblox-frame``: one LiDAR scan + one image through the whole mapping pipeline, offline, no ROS.

::

    splatblox-frame --points SCAN --image IMAGE --calib CALIB
                    [--labels LABEL_IMAGE --label-costs COSTS.yaml | --backend color|clipseg]
                    [--robot ghost|jackal] [--config FILE.yaml] [--front-depth M] [--front-width M]
                    --out DIR

Stages (each timed): read the inputs, the cost image (a segmentation backend, or an "oracle"
label image mapped through a label -> cost table), projection of the scan into the image (with
the inverted-extrinsic check), the LiDAR ESDF (``core.esdf``), the cost volume (Gaussian splats
by default, ``core.traversability.volume``) and its front-region ESDF
(``core.traversability.cost_esdf``), the fusion (``core.fusion``) and the Nav2 costmap
(``core.costmap``): the steps of ``core.pipeline.LocalMapPipeline``, which the nodes and navbench
run too, so the fused ESDF and the costmap are what the graph publishes on ``/fused_esdf`` and
``/fused_costmap`` for the same input (``test/core/test_pipeline.py``). In particular the costmap
has no separate semantic layer: the costs reach it through the GSplat ESDF's distances, as in the
``esdf_fusion`` node.

With ``--backend`` the backend's per-pixel confidence weighs each pixel's cost as evidence in the
cost volume, as the gsplat_mapper node does with ``traversability/confidence_image``. The fusion
window and the LiDAR ESDF's map grow to cover the front region (``--front-depth`` beyond half their
side would be cut otherwise).

Frames: for one offline frame the ``odom`` frame of the cores is the robot base at the frame's
time (identity pose). The base frame comes from the calibration's ``T_base_lidar`` (the LiDAR
frame when it has none): x forward, z up. Every output grid is in that frame; row index follows
y, column index follows x; ``origin`` is the (x, y) of cell (0, 0)'s centre.

Outputs in DIR: ``point_costs.npy`` (N x 5 float32: x, y, z in the base frame, cost (NaN unknown),
in-image flag 0/1), ``point_uv.npy`` (N x 2 float32 pixel of each point, NaN behind the camera),
``gsplat_esdf.npz``, ``lidar_esdf.npz``, ``fused_esdf.npz`` (``distance`` rows x cols float32 [m],
NaN unknown, ``origin``, ``resolution``), ``costmap.npz`` (``data`` rows x cols int8 OccupancyGrid
values, ``origin``, ``resolution``), ``projection.png`` and ``grids.png``, ``summary.json``; a
one-line summary on stdout. Errors (missing file, unreadable format, inverted extrinsic, size
mismatch) print one line on stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from splatblox_ros.core.robot import load_robot
from splatblox_ros.datasets.calib import CalibrationError, read_frame_calib
from splatblox_ros.datasets.frame import (
    FrameError,
    FrameResult,
    _Timer,
    label_cost_image,
    load_pipeline_config,
    read_image,
    read_label_costs,
    read_label_image,
    run_frame,
    segment,
    summary_line,
    write_outputs,
)
from splatblox_ros.datasets.pointfiles import PointFile, PointFileError, read_points


# ------------------------------------------------------------------------------------------ CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="splatblox-frame", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--points", required=True, help="scan: KITTI .bin, .ply, .pcd or .npy (N x 3+)")
    p.add_argument("--image", required=True, help="camera image (png or jpg)")
    p.add_argument("--calib", required=True, help="KITTI calib .txt or calibration .yaml (see docs/frame.md)")
    p.add_argument("--labels", help="label-id image (one-channel png, the image's size): oracle costs")
    p.add_argument("--label-costs", help="YAML {label id: cost in [0, 1]}; unknown ids get NaN")
    p.add_argument("--backend", choices=("color", "clipseg"), help="segmentation backend for the costs")
    p.add_argument("--robot", default="ghost", help="robot preset (ghost, jackal) or a preset YAML path")
    p.add_argument("--config", help="YAML overriding core parameters by section (see docs/frame.md)")
    p.add_argument("--front-depth", type=float, help="[m] depth of the front region (default the mapper's)")
    p.add_argument("--front-width", type=float, help="[m] width of the front region (default the mapper's)")
    p.add_argument("--out", required=True, help="output folder (created)")
    return p


def run_cli(args: argparse.Namespace) -> tuple[FrameResult, float]:
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    tick = _Timer(timings)
    if (args.labels is None) != (args.label_costs is None):
        raise FrameError("--labels and --label-costs go together")
    if args.labels and args.backend:
        raise FrameError("give either --labels/--label-costs or --backend, not both")
    with tick("config"):  # the gsplat sections import torch: that is most of this stage
        robot = load_robot(args.robot)
        cfg = load_pipeline_config(args.config, args.front_depth, args.front_width,
                                   inscribed_radius=robot.inscribed_radius, front_region=robot.front_region)
        if args.backend:
            cfg = dataclasses.replace(cfg, segmentation=dataclasses.replace(cfg.segmentation, backend=args.backend))
    with tick("read"):
        points: PointFile = read_points(args.points)
        if len(points) == 0:
            raise FrameError(f"{args.points}: no points left after dropping no-returns at (0, 0, 0)")
        rgb = read_image(args.image)
        calib = read_frame_calib(args.calib, (rgb.shape[1], rgb.shape[0]))
        label_ids = read_label_image(args.labels, (rgb.shape[1], rgb.shape[0])) if args.labels else None
        label_costs = read_label_costs(args.label_costs) if args.label_costs else None
    confidence = None  # oracle labels: every pixel fully trusted
    with tick("costs"):
        if label_ids is not None:
            cost_image = label_cost_image(label_ids, label_costs)
        else:
            cost_image, confidence = segment(rgb, cfg.segmentation)
    result = run_frame(points.xyz, cost_image, calib, robot, cfg, timings, confidence_image=confidence)
    with tick("write"):
        write_outputs(args.out, result, rgb, cfg)
    total = time.perf_counter() - t0
    timings["total"] = total * 1e3
    (Path(args.out) / "summary.json").write_text(json.dumps({"stats": result.stats, "timings_ms": timings}, indent=2))
    return result, total


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result, total = run_cli(args)
    except (FileNotFoundError, PointFileError, CalibrationError, FrameError) as exc:
        print(f"splatblox-frame: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # a core configuration the YAML made invalid, a robot preset, ...
        print(f"splatblox-frame: error: {exc}", file=sys.stderr)
        return 2
    print(summary_line(result, args.out, total))
    return 0


if __name__ == "__main__":
    sys.exit(main())
