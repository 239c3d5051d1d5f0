"""The README's two-machine split, on one host: two network namespaces joined by a veth pair.

    sudo .venv/bin/python -m test.tools.netns_split [--bag bags/sim_s3_seed0] [--out DIR] [--json FILE]

"robot" runs ``splatblox-launch --robot ghost --bag BAG --nodes lidar_esdf,esdf_fusion --follower``
(the README's robot command with a bag as the sensors), "laptop" runs ``splatblox-launch --robot ghost
--nodes segmentation,gsplat_mapper`` (the README's laptop command without the CUDA / CLIPSeg
parameters: no GPU or weights here), each command as written, nothing else added. Each namespace has
its own network stack, so everything between them crosses the veth link over UDP (Fast DDS finds
the other side by multicast, as on two wired machines). A recorder on each side counts what
arrived: the laptop's cost images and GSplat ESDFs, and on the robot the GSplat ESDFs that crossed
the link, the fused ESDFs and esdf_fusion's diagnostics. The link's byte counters say how much
crossed. Needs root and ``ip netns`` (exit code 2 otherwise, with the reason); the namespaces and
the link are deleted at the end, whatever happens. Measured figures: docs/dds.md.

Exit code 0 when the split worked: the laptop found the bag's camera stream and segmented it, every
GSplat ESDF it published reached the robot, and the robot published fused ESDFs. The peak input
rates that each node's /diagnostics reported (received on the robot side) are in the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from splatblox_ros.bag.reader import bag_info, read_bag
from splatblox_ros.ros.dds import dds_env

REPO = Path(__file__).resolve().parents[2]
SUBNET = "10.213.7"


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


def unavailable() -> str:
    """Why this host cannot run the split ('' when it can)."""
    if os.geteuid() != 0:
        return "needs root (network namespaces)"
    if shutil.which("ip") is None:
        return "needs the ip tool (iproute2)"
    probe = f"sbxprobe{os.getpid()}"
    r = _ip("netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"ip netns add failed: {r.stderr.strip()}"
    _ip("netns", "delete", probe, check=False)
    return ""


class Split:
    """Two namespaces ``robot`` and ``laptop`` (unique names) joined by a veth pair, deleted on exit."""

    def __init__(self) -> None:
        tag = str(os.getpid() % 100000)
        self.robot, self.laptop = f"sbx_robot_{tag}", f"sbx_laptop_{tag}"
        self.veth_r, self.veth_l = f"sbxr{tag}", f"sbxl{tag}"
        self._made = (self.robot, self.laptop)

    def __enter__(self) -> Split:
        try:
            for ns in (self.robot, self.laptop):
                _ip("netns", "add", ns)
            _ip("link", "add", self.veth_r, "type", "veth", "peer", "name", self.veth_l)
            for ns, dev, host in ((self.robot, self.veth_r, 1), (self.laptop, self.veth_l, 2)):
                _ip("link", "set", dev, "netns", ns)
                _ip("-n", ns, "addr", "add", f"{SUBNET}.{host}/24", "dev", dev)
                _ip("-n", ns, "link", "set", "lo", "up")
                _ip("-n", ns, "link", "set", dev, "up")
                _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)  # multicast discovery over the link
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *_exc) -> None:
        for ns in self._made:
            _ip("netns", "delete", ns, check=False)  # deletes the veth pair with it

    def link_bytes(self) -> dict[str, int]:
        """Bytes sent by each side over the link (kernel counters of the veth ends)."""
        out = {}
        for side, ns, dev in (("robot", self.robot, self.veth_r), ("laptop", self.laptop, self.veth_l)):
            stats = json.loads(_ip("-n", ns, "-s", "-j", "link", "show", dev).stdout)[0]["stats64"]
            out[f"{side}_tx_bytes"] = int(stats["tx"]["bytes"])
        return out

    def start(self, ns: str, cmd: list[str], log: Path, env: dict) -> subprocess.Popen:
        f = open(log, "w")  # noqa: SIM115 - the child owns it
        p = subprocess.Popen(["ip", "netns", "exec", ns, *cmd], stdout=f, stderr=subprocess.STDOUT, env=env,
                             cwd=REPO, start_new_session=True)
        f.close()
        return p


def _stop(p: subprocess.Popen, grace_s: float = 20.0) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)
        try:
            p.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _counts(bag: Path) -> dict[str, int]:
    if not bag.exists():
        return {}
    return {t: i.count for t, i in bag_info(bag).topics.items()}


def _peak_rates(bag: Path) -> dict[str, float]:
    """Per node and input, the highest ``rate/<input> [Hz]`` its /diagnostics reported during the run,
    as the robot-side recorder received them (the laptop's nodes' diagnostics cross the link too)."""
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415 - rclpy only in the role that reads the robot's topics
    from rclpy.serialization import deserialize_message  # noqa: PLC0415 - rclpy only in the role that reads the robot's topics

    peak: dict[str, float] = {}
    if bag.exists():
        for m in read_bag(bag, topics=["/diagnostics"]):
            for st in deserialize_message(bytes(m.data), DiagnosticArray).status:
                node = st.name.removeprefix("splatblox/")
                for kv in st.values:
                    if kv.key.startswith("rate/"):
                        key = f"{node} {kv.key.removeprefix('rate/').removesuffix(' [Hz]')} [Hz]"
                        peak[key] = max(peak.get(key, 0.0), float(kv.value))
    return peak


def run(bag: Path, out: Path, domain: int = 42, record_s: float = 75.0, together: bool = False) -> dict:
    """Run the split once; the figures (counts, link bytes, wall time) as a dict. ``together``: the
    laptop's processes run in the robot's namespace too (one host: the reference for the figures)."""

    out.mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k != "ROS_AUTOMATIC_DISCOVERY_RANGE"}  # LOCALHOST would stay in each ns
    env.update(ROS_DOMAIN_ID=str(domain), RMW_IMPLEMENTATION="rmw_fastrtps_cpp")

    env = dds_env(env)  # the recorders get the launcher's large-data profile too
    bin_ = Path(sys.executable).parent
    launch = str(bin_ / "splatblox-launch")
    record = [str(bin_ / "splatblox-record")]
    info = bag_info(bag)
    t0 = time.monotonic()
    with Split() as net:
        if together:
            net.laptop = net.robot
        laptop_rec = net.start(net.laptop, [*record, str(out / "laptop_bag"), "--overwrite", "--duration", str(record_s),
                                            "--topics", "/traversability/cost_image", "/gsplat/esdf"], out / "laptop_record.log", env)
        robot_rec = net.start(net.robot, [*record, str(out / "robot_bag"), "--overwrite", "--duration", str(record_s),
                                          "--topics", "/gsplat/esdf", "/fused_esdf", "/diagnostics"], out / "robot_record.log", env)
        laptop = net.start(net.laptop, [launch, "--robot", "ghost", "--nodes", "segmentation,gsplat_mapper",
                                        "--log-dir", str(out / "laptop")], out / "laptop_launch.log", env)
        robot = net.start(net.robot, [launch, "--robot", "ghost", "--bag", str(bag), "--nodes", "lidar_esdf,esdf_fusion",
                                      "--follower", "--log-dir", str(out / "robot")], out / "robot_launch.log", env)
        try:
            robot_rc = robot.wait(timeout=record_s + 60)
            time.sleep(3.0)  # the last mapper update crosses the link
        finally:
            for p in (robot, laptop, robot_rec, laptop_rec):
                _stop(p)
        link = {} if together else net.link_bytes()
    lap, rob = _counts(out / "laptop_bag"), _counts(out / "robot_bag")
    camera = next((t for t in ("/camera/image_raw/compressed", "/camera/image_raw") if t in info.topics), None)
    fig = {
        "bag": str(bag), "bag_camera_frames": info.topics[camera].count if camera else 0,
        "bag_clouds": info.topics["/ouster/points"].count if "/ouster/points" in info.topics else 0,
        "laptop_cost_images": lap.get("/traversability/cost_image", 0), "laptop_gsplat_esdf": lap.get("/gsplat/esdf", 0),
        "robot_gsplat_esdf": rob.get("/gsplat/esdf", 0), "robot_fused_esdf": rob.get("/fused_esdf", 0),
        "robot_launch_rc": robot_rc, "together": together, "wall_s": round(time.monotonic() - t0, 1), **link,
    }
    fig["peak_rates"] = _peak_rates(out / "robot_bag")
    seg_log = (out / "laptop" / "segmentation.log")
    fig["segmentation_says"] = next((ln.split("]: ", 1)[-1] for ln in seg_log.read_text().splitlines() if "using " in ln), "")\
        if seg_log.exists() else ""
    return fig


def ok(fig: dict) -> list[str]:
    """What did not work (empty: the split worked)."""
    bad = []
    if fig["robot_launch_rc"] != 0:
        bad.append(f"robot-side splatblox-launch exited {fig['robot_launch_rc']}")
    if fig["laptop_cost_images"] == 0:  # keep-last-1 input: a busy segmenter skips frames, it must not get none
        bad.append(f"the laptop segmented none of the {fig['bag_camera_frames']} camera frames")
    if fig["robot_gsplat_esdf"] == 0:
        bad.append("no GSplat ESDF reached the robot")
    if fig["robot_gsplat_esdf"] < fig["laptop_gsplat_esdf"] - 1:
        bad.append(f"{fig['laptop_gsplat_esdf']} GSplat ESDFs published, {fig['robot_gsplat_esdf']} reached the robot")
    if not fig["robot_fused_esdf"]:
        bad.append("no fused ESDF on the robot")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="netns_split", description=__doc__.split("\n\n")[0])
    ap.add_argument("--bag", type=Path, default=REPO / "bags" / "sim_s3_seed0")
    ap.add_argument("--out", type=Path, default=None, help="logs and recorded bags (default: a temporary folder)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--domain", type=int, default=42, help="ROS_DOMAIN_ID inside the namespaces")
    ap.add_argument("--together", action="store_true", help="reference: both sides in one namespace (one host)")
    a = ap.parse_args(argv)
    why = unavailable()
    if why:
        print(f"netns_split: cannot run here: {why}", file=sys.stderr)
        return 2
    out = a.out or Path(tempfile.mkdtemp(prefix="splatblox_split_"))
    fig = run(a.bag, out, a.domain, together=a.together)
    print(json.dumps(fig, indent=1))
    if a.json:
        a.json.write_text(json.dumps(fig, indent=1) + "\n")
    bad = ok(fig)
    for b in bad:
        print(f"netns_split: {b} (logs: {out})", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
