"""Image / CompressedImage / CameraInfo conversions: random sizes and padding (hypothesis), malformed input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import Image

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.camera_info import camera_from_info, info_from_camera
from splatblox_ros.convert.image import (
    ENCODINGS,
    array_to_image,
    compressed_to_rgb,
    image_to_array,
    rgb_from_image,
    rgb_to_compressed,
)
from splatblox_ros.convert.time import make_header
from splatblox_ros.core.camera import CameraModel

ENCS = ["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "mono16", "16UC1", "32FC1"]


def _random(enc, h, w, rng):
    base, ch = ENCODINGS[enc]
    shape = (h, w, ch) if ch > 1 else (h, w)
    if base.kind == "f":
        return rng.normal(size=shape).astype(base)
    return rng.integers(0, np.iinfo(base).max, size=shape, endpoint=True).astype(base)


@settings(max_examples=120, deadline=None)
@given(st.sampled_from(ENCS), st.integers(1, 40), st.integers(1, 40), st.integers(0, 13), st.booleans(), st.integers(0, 2**31))
def test_padded_rows_and_endianness_read_back(enc, h, w, pad, big, seed):
    rng = np.random.default_rng(seed)
    arr = _random(enc, h, w, rng)
    base, ch = ENCODINGS[enc]
    big = big and base.itemsize > 1
    row = arr.astype(base.newbyteorder(">" if big else "<")).reshape(h, -1).view(np.uint8).reshape(h, -1)
    padded = np.concatenate([row, np.full((h, pad), 0xCD, np.uint8)], axis=1)
    msg = Image(height=h, width=w, encoding=enc, is_bigendian=int(big), step=row.shape[1] + pad)
    msg.data = padded.tobytes()
    out = image_to_array(msg)
    assert out.dtype == base and out.shape == arr.shape
    np.testing.assert_array_equal(out, arr)
    out[...] = 0  # a copy: never a view on the message buffer
    np.testing.assert_array_equal(image_to_array(msg), arr)
    again = image_to_array(array_to_image(arr, enc, make_header("cam", 3)))
    np.testing.assert_array_equal(again, arr)


@pytest.mark.parametrize("enc", ["rgb8", "bgr8", "rgba8", "bgra8", "mono8"])
def test_rgb_from_any_colour_encoding(enc):
    rgb = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    if enc == "mono8":
        rgb = np.repeat(rgb[:, :, :1], 3, axis=2)
    stored = {"rgb8": rgb, "bgr8": rgb[:, :, ::-1], "rgba8": np.dstack([rgb, np.full((5, 7), 9, np.uint8)]),
              "bgra8": np.dstack([rgb[:, :, ::-1], np.full((5, 7), 9, np.uint8)]), "mono8": rgb[:, :, 0]}[enc]
    msg = array_to_image(np.ascontiguousarray(stored), enc, make_header("cam", 0))
    np.testing.assert_array_equal(rgb_from_image(msg), rgb)


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"encoding": "yuv422"}, "encoding 'yuv422' not supported"),
        ({"height": 0}, "zero size"),
        ({"step": 5}, "step 5 is smaller"),
        ({"data": bytes(10)}, "data has 10 bytes"),
    ],
)
def test_malformed_images_raise_naming_the_field(kw, words):
    msg = array_to_image(np.zeros((4, 6, 3), np.uint8), "rgb8", make_header("cam", 0))
    for k, v in kw.items():
        setattr(msg, k, v)
    with pytest.raises(ConversionError, match=words):
        image_to_array(msg)


def test_array_must_fit_the_encoding():
    with pytest.raises(ConversionError, match="does not fit encoding"):
        array_to_image(np.zeros((4, 6), np.float64), "32FC1", make_header("c", 0))
    with pytest.raises(ConversionError, match="channel"):
        array_to_image(np.zeros((4, 6, 3), np.uint8), "mono8", make_header("c", 0))


@pytest.mark.parametrize("fmt", ["png", "jpeg"])
def test_compressed_round_trip(fmt):
    y, x = np.mgrid[0:48, 0:64]
    rgb = np.dstack([x * 4, y * 5, (x + y) * 2]).astype(np.uint8)
    msg = rgb_to_compressed(rgb, make_header("cam", 0), fmt)
    out = compressed_to_rgb(msg)
    if fmt == "png":
        np.testing.assert_array_equal(out, rgb)
    else:
        assert np.abs(out.astype(int) - rgb).mean() < 3.0
    msg.data = b"not an image"
    with pytest.raises(ConversionError, match="could not be decoded"):
        compressed_to_rgb(msg)


def test_camera_info_round_trip_and_errors():
    cam = CameraModel(640, 480, np.array([[400.0, 0, 320], [0, 410, 240], [0, 0, 1]]), np.array([-0.1, 0.02, 0.001, -0.002, 0.0]))
    msg = info_from_camera(cam, make_header("camera_optical_frame", 0))
    back = camera_from_info(msg)
    np.testing.assert_array_equal(back.K, cam.K)
    np.testing.assert_array_equal(back.D, cam.D)
    assert back.distortion_model == "plumb_bob"
    msg.distortion_model = "fisheye9"
    with pytest.raises(ConversionError, match="distortion_model 'fisheye9'"):
        camera_from_info(msg)
    msg.distortion_model = "rational_polynomial"
    with pytest.raises(ConversionError, match="needs 8"):
        camera_from_info(msg)
    msg.distortion_model, msg.width = "plumb_bob", 0
    with pytest.raises(ConversionError, match="zero size"):
        camera_from_info(msg)
    msg.width = 640
    msg.k = [400.0, 0.0, 320.0, 0.0, float("inf"), 240.0, 0.0, 0.0, 1.0]  # test_fuzz found it: a ValueError escaped
    with pytest.raises(ConversionError, match="finite"):
        camera_from_info(msg)
    msg.k = [float(x) for x in cam.K.ravel()]
    msg.d = [float("nan"), 0.0, 0.0, 0.0, 0.0]
    with pytest.raises(ConversionError, match="CameraInfo rejected"):
        camera_from_info(msg)
