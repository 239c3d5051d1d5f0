"""``splatblox-demo``: the whole graph on a bundled bag, recorded, summarised and drawn.

    splatblox-demo [--bag BAG] [--out DIR] [--robot ghost] [--rate 1.0] [--clipseg-model DIR]

Starts segmentation, lidar_esdf, gsplat_mapper and esdf_fusion as separate processes (as
``splatblox-launch`` does), records their outputs with ``splatblox-record`` while the bag replays
with ``/clock``, then writes into DIR: ``overview.png`` (camera + cost overlay, GSplat ESDF, LiDAR
ESDF, fused ESDF, fused costmap with the footprint and front region, side by side), one PNG per
panel, ``summary.txt`` (messages per topic, rates, scan-to-/fused_esdf latency, where the fused
costmap is traversable but the LiDAR one is not) and the recorded bag ``recorded/``.

CLIPSeg weights: ``--clipseg-model DIR`` or ``SPLATBLOX_CLIPSEG_MODEL=DIR`` (a local folder of
``CIDAS/clipseg-rd64-refined``); without them the colour backend runs (a degraded mode).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from splatblox_ros.bag.reader import bag_info
from splatblox_ros.core.robot import config_dir, load_robot
from splatblox_ros.ros.graph import Graph, bag_node_params, node_command
from splatblox_ros.tools.demo_report import Recording, write_report

NODES = ["segmentation", "lidar_esdf", "gsplat_mapper", "esdf_fusion"]
RECORD_TOPICS = [
    "/ouster/points", "/camera/image_raw", "/camera/image_raw/compressed", "/lio_sam/mapping/odometry",
    "/traversability/cost_image", "/gsplat/esdf", "/lidar_esdf/esdf", "/lidar_esdf/costmap",
    "/fused_esdf", "/fused_costmap",
]
CLIPSEG_ENV = "SPLATBLOX_CLIPSEG_MODEL"


def bags_dir() -> Path:
    return config_dir().parent / "bags"


def default_bag() -> Path:
    """The bundled demo bag (see bags/README.md)."""
    root = bags_dir()
    cands = sorted(p.parent for p in root.glob("*/metadata.yaml"))
    if not cands:
        raise FileNotFoundError(f"no bundled bag found under {root} (expected <name>/metadata.yaml)")
    demo = [c for c in cands if "demo" in c.name]
    return (demo or cands)[0]


def _bag_duration_s(bag: Path) -> float:
    info = bag_info(bag)
    return max(0.0, (info.end_ns - info.start_ns) / 1e9)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="splatblox-demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--bag", type=Path, default=None, help="bag to replay (default: the bundled demo bag)")
    ap.add_argument("--out", type=Path, default=Path("demo_output"), help="output folder")
    ap.add_argument("--robot", default="ghost", help="robot preset")
    ap.add_argument("--rate", type=float, default=1.0, help="replay rate (lower it on a slow machine)")
    ap.add_argument("--clipseg-model", type=Path, default=os.environ.get(CLIPSEG_ENV) or None,
                    help=f"local CLIPSeg model folder (or ${CLIPSEG_ENV})")
    a = ap.parse_args(argv)
    try:
        bag = a.bag or default_bag()
        robot = load_robot(a.robot)
    except (FileNotFoundError, ValueError) as exc:
        print(f"splatblox-demo: {exc}", file=sys.stderr)
        return 2
    out = a.out
    out.mkdir(parents=True, exist_ok=True)
    extra = bag_node_params(bag)
    seg_params = extra.pop("segmentation", [])
    if a.clipseg_model and Path(a.clipseg_model).is_dir():
        seg_params += ["backend:=clipseg", f"clipseg.model_path:={a.clipseg_model}"]
        print(f"[demo] segmentation: CLIPSeg from {a.clipseg_model}")
    else:
        why = f"{a.clipseg_model} is not a folder" if a.clipseg_model else f"no weights (${CLIPSEG_ENV} unset)"
        print(f"[demo] segmentation: colour backend, a DEGRADED mode ({why}); for CLIPSeg set ${CLIPSEG_ENV}=<folder of CIDAS/clipseg-rd64-refined>")
    duration = _bag_duration_s(bag)
    print(f"[demo] bag {bag} ({duration:.1f} s), robot {robot.name}, rate {a.rate}, output {out}/", flush=True)
    graph = Graph(out / "logs")
    rec_dir = out / "recorded"
    cfg = config_dir()
    for n in NODES:
        graph.start(n, node_command(n, robot.name, cfg, True, seg_params if n == "segmentation" else extra.get(n, [])))
    graph.start("record", [sys.executable, "-m", "splatblox_ros.tools.record", str(rec_dir), "--overwrite", "--topics", *RECORD_TOPICS,
                           "--ros-args", "-p", "use_sim_time:=true"])
    replay = graph.start("replay", [sys.executable, "-m", "splatblox_ros.tools.replay", str(bag), "--rate", str(a.rate), "--clock",
                                    "--wait-subscribers", "20", "--delay", "3"])
    t0 = time.monotonic()
    rc = 0
    try:
        while True:
            time.sleep(1.0)
            dead = graph.dead()
            if replay in dead:
                if replay.proc.returncode != 0:
                    print(graph.report(replay), file=sys.stderr)
                    rc = 1
                break
            failed = [c for c in dead if c is not replay]
            if failed:
                for c in failed:
                    print(graph.report(c), file=sys.stderr)
                rc = 1
                break
            el = time.monotonic() - t0
            print(f"[demo] {el:5.1f} s elapsed, bag {duration / a.rate:.0f} s at rate {a.rate} (+ start-up)", flush=True)
        time.sleep(3.0)  # let the last updates through the graph into the recorder
    except KeyboardInterrupt:
        rc = 130
    finally:
        graph.stop()
    if rc:
        return rc
    recording = Recording.load(rec_dir)
    summary = write_report(recording, robot, out, rate=a.rate, bag=bag)
    print(summary)
    print(f"[demo] wrote {out}/overview.png, {out}/summary.txt and the recorded bag {rec_dir}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
