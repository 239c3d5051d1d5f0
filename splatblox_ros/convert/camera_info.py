"""sensor_msgs/CameraInfo <-> core.camera.CameraModel."""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import Header

from splatblox_ros.convert import ConversionError
from splatblox_ros.core.camera import CameraModel

_MODELS = {"plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4, "": 0, "none": 0}


def camera_from_info(msg: CameraInfo) -> CameraModel:
    """Intrinsics and distortion of a CameraInfo (binning and ROI are not supported)."""
    if msg.width == 0 or msg.height == 0:
        raise ConversionError(f"CameraInfo has zero size ({msg.width}x{msg.height})")
    model = msg.distortion_model
    if model not in _MODELS:
        raise ConversionError(f"CameraInfo distortion_model '{model}' not supported ({sorted(m for m in _MODELS if m)})")
    K = np.asarray(msg.k, dtype=np.float64)
    if K.size != 9 or not np.all(np.isfinite(K)) or K[0] <= 0 or K[4] <= 0:
        raise ConversionError(f"CameraInfo k must be finite with positive focal lengths, got {K.tolist()}")
    D = np.asarray(msg.d, dtype=np.float64)
    if model and model != "none" and D.size < _MODELS[model]:
        raise ConversionError(f"CameraInfo d has {D.size} coefficients, '{model}' needs {_MODELS[model]}")
    if msg.binning_x > 1 or msg.binning_y > 1:
        raise ConversionError(f"CameraInfo binning {msg.binning_x}x{msg.binning_y} not supported")
    try:  # the model's own checks (e.g. distortion coefficients that are not finite)
        return CameraModel(int(msg.width), int(msg.height), K.reshape(3, 3), D, model if model else "none")
    except ValueError as e:
        raise ConversionError(f"CameraInfo rejected: {e}") from e


def info_from_camera(cam: CameraModel, header: Header) -> CameraInfo:
    """CameraInfo of a camera (P = [K | 0], R = I)."""
    msg = CameraInfo()
    msg.header = header
    msg.width, msg.height = int(cam.width), int(cam.height)
    msg.distortion_model = cam.distortion_model if cam.distortion_model != "none" else "plumb_bob"
    d = cam.D if cam.distortion_model != "none" else np.zeros(5)
    msg.d = [float(x) for x in d]
    msg.k = [float(x) for x in cam.K.ravel()]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    P = np.zeros((3, 4))
    P[:, :3] = cam.K
    msg.p = [float(x) for x in P.ravel()]
    return msg
