"""Corrupted segmentation for the robustness table: flipped classes and smeared class boundaries.

Both act on the class image (ids ``0..K-1``, 255 unknown) and the cost image follows from the
cost table, so a corrupted frame is still a valid segmentation, only a wrong one.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from splatblox_ros.navbench.config import CorruptionConfig

UNKNOWN_CLASS = 255


def corrupt_classes(class_image: np.ndarray, num_classes: int, cfg: CorruptionConfig, rng: np.random.Generator) -> np.ndarray:
    """A corrupted copy of ``class_image``.

    Args:
        class_image: [H, W] uint8 class ids (255 unknown).
        num_classes: K, the number of cost classes (ids 0..K-1).
        cfg: what to corrupt.
        rng: random stream (the caller seeds it per frame for reproducibility).
    Returns:
        [H, W] uint8: boundaries smeared first (``blur_px``), then ``flip_fraction`` of the pixels
        given a uniformly random *other* class (unknown pixels may become known and vice versa is
        not done: a flipped unknown pixel gets a random class).
    """
    out = np.asarray(class_image, dtype=np.uint8).copy()
    h, w = out.shape
    if cfg.blur_px > 0:
        r = int(cfg.blur_px)
        edge = ndimage.maximum_filter(out, size=3) != ndimage.minimum_filter(out, size=3)
        near = ndimage.binary_dilation(edge, iterations=r)
        vv, uu = np.nonzero(near)
        dv = rng.integers(-r, r + 1, vv.size)
        du = rng.integers(-r, r + 1, uu.size)
        out[vv, uu] = class_image[np.clip(vv + dv, 0, h - 1), np.clip(uu + du, 0, w - 1)]
    if cfg.flip_fraction > 0 and num_classes > 1:
        flip = rng.random((h, w)) < cfg.flip_fraction
        cur = out[flip].astype(np.int64)
        known = cur < num_classes
        new = rng.integers(0, num_classes - 1, cur.size)
        new = np.where(known & (new >= cur), new + 1, new)  # a different class for known pixels
        out[flip] = new.astype(np.uint8)
    return out
