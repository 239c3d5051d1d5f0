"""What every segmentation backend returns, the class -> cost table and the RViz overlay."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from splatblox_ros.core.segmentation.config import UNKNOWN_CLASS, CostClassConfig

#: Overlay colours (RGB) for the first classes, cheapest first: grey, sand, orange, green, red.
_PALETTE = np.array([[160, 160, 160], [230, 200, 120], [240, 140, 40], [40, 200, 60], [220, 30, 30]], dtype=np.uint8)


@dataclass(frozen=True)
class Segmentation:
    """One segmented frame, all arrays the input image's size.

    Attributes:
        class_image: [H, W] uint8 class id (index into the cost classes), 255 unknown.
        cost_image: [H, W] float32 cost in [0, 1], NaN where the class is unknown.
        score: [H, W] float32 confidence of the chosen class in [0, 1] (CLIPSeg: the winning
            prompt's probability; color: the winning rule's confidence against its rivals,
            ``ColorSegmenter.confidence``, 0 where it is below ``min_confidence`` and the class unknown).
    """

    class_image: np.ndarray
    cost_image: np.ndarray
    score: np.ndarray


class CostTable:
    """Maps class ids to costs with one table look-up per pixel."""

    def __init__(self, classes: CostClassConfig) -> None:
        self.names: tuple[str, ...] = classes.names
        self.costs = np.asarray(classes.costs, dtype=np.float32)  # [K]
        self._lut = np.full(256, np.nan, dtype=np.float32)  # id -> cost, NaN for unknown / unused ids
        self._lut[: len(self.costs)] = self.costs

    def cost_of(self, class_image: np.ndarray) -> np.ndarray:
        """[H, W] float32 costs (NaN unknown) of a [H, W] uint8 class image."""
        return self._lut[np.asarray(class_image, dtype=np.uint8)]

    def result(self, class_image: np.ndarray, score: np.ndarray) -> Segmentation:
        """A :class:`Segmentation` from a class image and its confidence."""
        return Segmentation(class_image=class_image, cost_image=self.cost_of(class_image), score=score)


class Segmenter(Protocol):
    """A segmentation backend: RGB frame in, classes and costs out (same size)."""

    table: CostTable

    def segment(self, rgb: np.ndarray) -> Segmentation:
        """Segment ``rgb`` ([H, W, 3] uint8, RGB order, camera frame)."""
        ...


def check_rgb(rgb: np.ndarray) -> np.ndarray:
    """``rgb`` as a contiguous [H, W, 3] uint8 array; ValueError naming the problem otherwise."""
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"rgb must be [H, W, 3], got shape {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"rgb must not be empty, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got {arr.dtype}")
    return np.ascontiguousarray(arr)


def class_colors(num_classes: int) -> np.ndarray:
    """[num_classes, 3] uint8 RGB overlay colours (the fixed palette, then a deterministic spread)."""
    n = max(num_classes, 0)
    extra = np.arange(max(n - len(_PALETTE), 0))
    spread = np.stack([(extra * 97 + 50) % 256, (extra * 57 + 120) % 256, (extra * 31 + 200) % 256], axis=1)
    return np.concatenate([_PALETTE, spread.astype(np.uint8)])[:n]


def overlay(rgb: np.ndarray, class_image: np.ndarray, num_classes: int, alpha: float = 0.5) -> np.ndarray:
    """[H, W, 3] uint8 RGB: the class colours blended over ``rgb``; unknown pixels keep the image.

    Args:
        rgb: [H, W, 3] uint8 camera image.
        class_image: [H, W] uint8 class ids, 255 unknown.
        num_classes: number of cost classes (ids 0..num_classes-1).
        alpha: [-] weight of the class colour in [0, 1].
    """
    lut = np.zeros((256, 3), dtype=np.float32)
    lut[:num_classes] = class_colors(num_classes)
    known = (class_image != UNKNOWN_CLASS) & (class_image < num_classes)
    colour = lut[class_image]  # [H, W, 3]
    a = np.where(known, np.float32(alpha), np.float32(0.0))[..., None]
    out = rgb.astype(np.float32) * (1.0 - a) + colour * a
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
