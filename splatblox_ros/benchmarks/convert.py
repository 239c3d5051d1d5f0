"""Message conversion benchmarks (issue: foundation). Reference: a plain numpy.frombuffer copy."""

from __future__ import annotations

import numpy as np

from splatblox_ros.benchmarks import benchmark


@benchmark("convert.os1_cloud_to_numpy", reference="np.frombuffer(...).copy() of the same bytes", target_ms=2.0, repeats=50)
def _cloud():
    from splatblox_ros.convert.pointcloud import OS1_DTYPE, array_to_cloud, cloud_to_array
    from splatblox_ros.convert.time import make_header

    arr = np.zeros(32 * 1024, OS1_DTYPE)
    arr["x"] = np.random.default_rng(0).normal(size=arr.size)
    msg = array_to_cloud(arr, make_header("os_sensor", 1), height=32)
    return (lambda: cloud_to_array(msg)), (lambda: np.frombuffer(msg.data, np.uint8).copy())


@benchmark("convert.os1_numpy_to_cloud", reference="np.frombuffer(...).copy() of the same bytes", target_ms=2.0, repeats=50)
def _cloud_out():
    from splatblox_ros.convert.pointcloud import OS1_DTYPE, array_to_cloud
    from splatblox_ros.convert.time import make_header

    arr = np.zeros(32 * 1024, OS1_DTYPE)
    header = make_header("os_sensor", 1)
    raw = arr.tobytes()
    return (lambda: array_to_cloud(arr, header, height=32)), (lambda: np.frombuffer(raw, np.uint8).copy())


@benchmark("convert.rgb8_1280x720_to_numpy", reference="np.frombuffer(...).copy() of the same bytes", target_ms=2.0, repeats=50)
def _image():
    from splatblox_ros.convert.image import array_to_image, image_to_array
    from splatblox_ros.convert.time import make_header

    rgb = np.random.default_rng(0).integers(0, 255, (720, 1280, 3), dtype=np.uint8)
    msg = array_to_image(rgb, "rgb8", make_header("camera", 1))
    return (lambda: image_to_array(msg)), (lambda: np.frombuffer(msg.data, np.uint8).copy())


@benchmark("convert.numpy_to_rgb8_1280x720", reference="np.frombuffer(...).copy() of the same bytes", target_ms=2.0, repeats=50)
def _image_out():
    from splatblox_ros.convert.image import array_to_image
    from splatblox_ros.convert.time import make_header

    rgb = np.random.default_rng(0).integers(0, 255, (720, 1280, 3), dtype=np.uint8)
    header = make_header("camera", 1)
    raw = rgb.tobytes()
    return (lambda: array_to_image(rgb, "rgb8", header)), (lambda: np.frombuffer(raw, np.uint8).copy())
