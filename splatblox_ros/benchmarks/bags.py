"""Bag I/O benchmarks (issue: foundation, bag replay and record). Reference: plain file I/O of the same bytes.

The clouds are 10 simulated OS1-32 scans (32 x 1024 x 48 B = 1.5 MB each, scenario S3, the robot
stepping 0.1 m per scan), so the compressors see realistic range noise, not constant fields.
MCAP bags are written with each chunk compression (zstd is the bag writer's default).
"""

from __future__ import annotations

import itertools
import shutil
import tempfile
from functools import cache
from pathlib import Path

from splatblox_ros.benchmarks import benchmark

N_CLOUDS = 10  # OS1-32 clouds, 32 x 1024 x 48 B = 1.5 MB each
TOPIC, TYPE = "/ouster/points", "sensor_msgs/msg/PointCloud2"


@cache
def _clouds() -> tuple[bytes, ...]:
    """[N_CLOUDS] CDR PointCloud2 bytes of simulated OS1-32 1024-column scans, 0.1 s apart."""
    from splatblox_ros.bag.messages import serialize
    from splatblox_ros.convert.pointcloud import array_to_cloud
    from splatblox_ros.convert.time import make_header
    from splatblox_ros.core.robot import load_robot
    from splatblox_ros.sim import make_scenario

    world = make_scenario("S3", 0, load_robot("ghost")).world
    out = []
    for i in range(N_CLOUDS):
        T = world.T_odom_lidar.copy()
        T[0, 3] += 0.1 * i
        stamp = i * 100_000_000
        arr = world.lidar_scan(T, stamp)  # [32, 1024] OS1_DTYPE, sensor frame
        out.append(serialize(array_to_cloud(arr.reshape(-1), make_header("os_sensor", stamp), height=arr.shape[0])))
    return tuple(out)


def _items() -> list[tuple]:
    return [(TOPIC, b, i * 100_000_000, TYPE) for i, b in enumerate(_clouds())]


def _write_plain(path: Path, blobs: tuple[bytes, ...]) -> None:
    with path.open("wb") as f:
        for b in blobs:
            f.write(b)


def _write_setup(compression: str):
    from splatblox_ros.bag.writer import write_bag

    items = _items()
    tmp = Path(tempfile.mkdtemp(prefix="bench_bags_"))
    counter = itertools.count()

    def run():
        d = tmp / f"bag{next(counter)}"
        write_bag(d, items, compression=compression)
        shutil.rmtree(d)

    def ref():
        p = tmp / f"plain{next(counter)}"
        _write_plain(p, _clouds())
        p.unlink()

    return run, ref


@benchmark("bags.write_mcap_10_os1_clouds", reference="writing the same bytes to one plain file", repeats=8)
def _write():
    return _write_setup("zstd")


@benchmark("bags.write_mcap_10_os1_clouds_lz4", reference="writing the same bytes to one plain file", repeats=8)
def _write_lz4():
    return _write_setup("lz4")


@benchmark(
    "bags.write_mcap_10_os1_clouds_uncompressed", reference="writing the same bytes to one plain file", repeats=8
)
def _write_none():
    return _write_setup("none")


def _read_setup(compression: str):
    from splatblox_ros.bag.reader import read_bag
    from splatblox_ros.bag.writer import write_bag

    tmp = Path(tempfile.mkdtemp(prefix="bench_bags_"))
    write_bag(tmp / "bag", _items(), compression=compression)
    _write_plain(tmp / "plain", _clouds())
    return (lambda: sum(len(m.data) for m in read_bag(tmp / "bag"))), (lambda: len((tmp / "plain").read_bytes()))


@benchmark("bags.read_mcap_10_os1_clouds", reference="reading the same bytes from one plain file", repeats=8)
def _read():
    return _read_setup("zstd")


@benchmark("bags.read_mcap_10_os1_clouds_lz4", reference="reading the same bytes from one plain file", repeats=8)
def _read_lz4():
    return _read_setup("lz4")


@benchmark(
    "bags.read_mcap_10_os1_clouds_uncompressed", reference="reading the same bytes from one plain file", repeats=8
)
def _read_none():
    return _read_setup("none")


@benchmark(
    "bags.read_truncated_mcap_10_os1_clouds",
    reference="reading the same bytes from one plain file",
    repeats=8,
)
def _read_truncated():
    from splatblox_ros.bag.model import BagError
    from splatblox_ros.bag.reader import read_bag
    from splatblox_ros.bag.writer import write_bag

    tmp = Path(tempfile.mkdtemp(prefix="bench_bags_"))
    write_bag(tmp / "bag", _items())  # zstd chunks
    data = (tmp / "bag" / "bag.mcap").read_bytes()
    (tmp / "cut").mkdir()
    (tmp / "cut" / "cut.mcap").write_bytes(data[: len(data) - 4096])  # footer, summary and indexes lost
    _write_plain(tmp / "plain", _clouds())

    def run():
        n = 0
        try:
            for m in read_bag(tmp / "cut"):
                n += len(m.data)
        except BagError as err:  # expected: the file is cut; the messages before the cut were read
            return n, err.offset
        raise AssertionError("the cut bag read without an error")

    return run, (lambda: len((tmp / "plain").read_bytes()))
