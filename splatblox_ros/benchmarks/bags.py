"""Bag I/O benchmarks (issue: foundation, bag replay and record). Reference: plain file I/O of the same bytes."""

from __future__ import annotations

import itertools
import shutil
import tempfile
from pathlib import Path

import numpy as np

from splatblox_ros.benchmarks import benchmark

N_CLOUDS = 10  # OS1-32 clouds, 32 x 1024 x 48 B = 1.5 MB each


def _clouds() -> list[bytes]:
    from splatblox_ros.convert.pointcloud import OS1_DTYPE, array_to_cloud  # noqa: PLC0415
    from splatblox_ros.convert.time import make_header  # noqa: PLC0415
    from splatblox_ros.tools.bagio import serialize  # noqa: PLC0415

    rng = np.random.default_rng(0)
    out = []
    for i in range(N_CLOUDS):
        arr = np.zeros(32 * 1024, OS1_DTYPE)
        arr["x"] = rng.normal(size=arr.size)
        out.append(serialize(array_to_cloud(arr, make_header("os_sensor", i * 100_000_000), height=32)))
    return out


def _write_plain(path: Path, blobs: list[bytes]) -> None:
    with path.open("wb") as f:
        for b in blobs:
            f.write(b)


@benchmark("bags.write_mcap_10_os1_clouds", reference="writing the same bytes to one plain file", repeats=8)
def _write():
    from splatblox_ros.tools.bagio import write_bag  # noqa: PLC0415

    blobs = _clouds()
    tmp = Path(tempfile.mkdtemp(prefix="bench_bags_"))
    counter = itertools.count()
    items = [("/ouster/points", b, i * 100_000_000, "sensor_msgs/msg/PointCloud2") for i, b in enumerate(blobs)]

    def run():
        d = tmp / f"bag{next(counter)}"
        write_bag(d, items)
        shutil.rmtree(d)

    def ref():
        p = tmp / f"plain{next(counter)}"
        _write_plain(p, blobs)
        p.unlink()

    return run, ref


@benchmark("bags.read_mcap_10_os1_clouds", reference="reading the same bytes from one plain file", repeats=8)
def _read():
    from splatblox_ros.tools.bagio import read_bag, write_bag  # noqa: PLC0415

    blobs = _clouds()
    tmp = Path(tempfile.mkdtemp(prefix="bench_bags_"))
    write_bag(tmp / "bag", [("/ouster/points", b, i, "sensor_msgs/msg/PointCloud2") for i, b in enumerate(blobs)])
    _write_plain(tmp / "plain", blobs)
    return (lambda: sum(len(m.data) for m in read_bag(tmp / "bag"))), (lambda: len((tmp / "plain").read_bytes()))


@benchmark(
    "bags.read_truncated_mcap_10_os1_clouds",
    reference="reading the same bytes from one plain file",
    repeats=8,
)
def _read_truncated():
    from splatblox_ros.tools.bagio import BagError, read_bag, write_bag  # noqa: PLC0415

    blobs = _clouds()
    tmp = Path(tempfile.mkdtemp(prefix="bench_bags_"))
    write_bag(tmp / "bag", [("/ouster/points", b, i, "sensor_msgs/msg/PointCloud2") for i, b in enumerate(blobs)])
    data = (tmp / "bag" / "bag.mcap").read_bytes()
    (tmp / "cut").mkdir()
    (tmp / "cut" / "cut.mcap").write_bytes(data[: len(data) - 4096])  # footer and summary lost
    _write_plain(tmp / "plain", blobs)

    def run():
        n = 0
        try:
            for m in read_bag(tmp / "cut"):
                n += len(m.data)
        except BagError as err:  # expected: the file is cut; the messages before the cut were read
            return n, err.offset
        raise AssertionError("the cut bag read without an error")

    return run, (lambda: len((tmp / "plain").read_bytes()))
