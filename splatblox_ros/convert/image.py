"""sensor_msgs/Image and CompressedImage <-> numpy (no cv_bridge).

Arrays are ``[H, W]`` for one-channel encodings and ``[H, W, C]`` otherwise, in the message's channel
order (``bgr8`` stays BGR); :func:`rgb_from_image` gives RGB for any colour or mono encoding.
Row padding (``step`` > ``width * bytes_per_pixel``) is handled; big-endian 16/32-bit data is swapped.
"""

from __future__ import annotations

import cv2
import numpy as np
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from splatblox_ros.convert import ConversionError

#: encoding -> (numpy base dtype, channels)
ENCODINGS: dict[str, tuple[np.dtype, int]] = {
    "rgb8": (np.dtype("u1"), 3),
    "bgr8": (np.dtype("u1"), 3),
    "rgba8": (np.dtype("u1"), 4),
    "bgra8": (np.dtype("u1"), 4),
    "mono8": (np.dtype("u1"), 1),
    "8UC1": (np.dtype("u1"), 1),
    "8UC3": (np.dtype("u1"), 3),
    "mono16": (np.dtype("u2"), 1),
    "16UC1": (np.dtype("u2"), 1),
    "32FC1": (np.dtype("f4"), 1),
}


def image_to_array(msg: Image) -> np.ndarray:
    """[H, W] or [H, W, C] array (a copy) of an Image, in its own channel order."""
    enc = msg.encoding
    if enc not in ENCODINGS:
        raise ConversionError(f"Image encoding '{enc}' not supported (supported: {sorted(ENCODINGS)})")
    base, ch = ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h == 0 or w == 0:
        raise ConversionError(f"Image has zero size ({w}x{h})")
    row_bytes = w * ch * base.itemsize
    if step < row_bytes:
        raise ConversionError(f"Image step {step} is smaller than width*channels*bytes = {row_bytes} ({enc})")
    if len(msg.data) != step * h:
        raise ConversionError(f"Image data has {len(msg.data)} bytes, expected step*height = {step}*{h} = {step * h}")
    buf = np.frombuffer(msg.data, dtype=np.uint8).reshape(h, step)[:, :row_bytes]
    dt = base.newbyteorder(">" if msg.is_bigendian else "<") if base.itemsize > 1 else base
    arr = buf.copy().view(dt).reshape((h, w, ch) if ch > 1 else (h, w))  # own, writable, unpadded
    return arr.astype(base) if dt.byteorder == ">" else arr


def rgb_from_image(msg: Image) -> np.ndarray:
    """[H, W, 3] uint8 RGB from any 8-bit colour or mono Image encoding."""
    arr = image_to_array(msg)
    enc = msg.encoding
    if enc in ("rgb8", "8UC3"):
        return arr
    if enc == "bgr8":
        return arr[:, :, ::-1].copy()
    if enc == "rgba8":
        return arr[:, :, :3].copy()
    if enc == "bgra8":
        return arr[:, :, 2::-1].copy()
    if enc in ("mono8", "8UC1"):
        return np.repeat(arr[:, :, None], 3, axis=2)
    raise ConversionError(f"Image encoding '{enc}' is not a colour image")


def array_to_image(arr: np.ndarray, encoding: str, header: Header) -> Image:
    """Image from an array [H, W] / [H, W, C] whose dtype and channels match ``encoding``."""
    if encoding not in ENCODINGS:
        raise ConversionError(f"Image encoding '{encoding}' not supported (supported: {sorted(ENCODINGS)})")
    base, ch = ENCODINGS[encoding]
    arr = np.asarray(arr)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[2] != ch:
        raise ConversionError(f"array of shape {arr.shape} does not fit encoding '{encoding}' ({ch} channel(s))")
    if arr.dtype != base:
        raise ConversionError(f"array dtype {arr.dtype} does not fit encoding '{encoding}' ({base})")
    h, w = arr.shape[:2]
    msg = Image()
    msg.header = header
    msg.height, msg.width = int(h), int(w)
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(w * ch * base.itemsize)
    msg.data = np.ascontiguousarray(arr.astype(base.newbyteorder("<"), copy=False)).tobytes()
    return msg


def compressed_to_rgb(msg: CompressedImage) -> np.ndarray:
    """Decode a jpeg/png CompressedImage to [H, W, 3] uint8 RGB."""
    if len(msg.data) == 0:
        raise ConversionError("CompressedImage has no data")
    img = cv2.imdecode(np.frombuffer(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ConversionError(f"CompressedImage (format '{msg.format}') could not be decoded")
    return img[:, :, ::-1].copy()


def rgb_to_compressed(rgb: np.ndarray, header: Header, fmt: str = "jpeg", quality: int = 90) -> CompressedImage:
    """Encode [H, W, 3] uint8 RGB as a jpeg or png CompressedImage."""
    if fmt not in ("jpeg", "png"):
        raise ConversionError(f"CompressedImage format '{fmt}' not supported (jpeg, png)")
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if fmt == "jpeg" else []
    ok, buf = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", np.ascontiguousarray(rgb[:, :, ::-1]), params)
    if not ok:
        raise ConversionError(f"could not encode a {rgb.shape} image as {fmt}")
    msg = CompressedImage()
    msg.header = header
    msg.format = fmt
    msg.data = buf.tobytes()
    return msg
