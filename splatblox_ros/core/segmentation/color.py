"""Weight-free colour backend: HSV ranges, excess-green and local texture, first matching rule wins.

This is a degraded mode for demos and CI where CLIPSeg weights are absent: it knows colours,
not objects. Per pixel it computes

- hue [deg, 0..360), saturation and value [0, 1] (OpenCV's HSV of float RGB);
- the excess-green index ``ExG = 2g - r - b`` on chromaticity (``r = R / (R + G + B)``, ...),
  in [-1, 2], the classical vegetation index (Woebbecke et al. 1995);
- texture: the standard deviation of the value channel over a ``texture_window`` box, [0, 1],
  from two box filters (``E[v^2] - E[v]^2``).

Each rule is a box in that feature space (see :class:`ColorConfig`); rules are tested in order
and the first one that holds gives the pixel its class.
"""

from __future__ import annotations

import cv2
import numpy as np

from splatblox_ros.core.segmentation.base import CostTable, Segmentation, check_rgb
from splatblox_ros.core.segmentation.config import SegmentationConfig

#: Bits per channel of the colour look-up table (64^3 cells; colours are judged at cell centres).
LUT_BITS = 6
_SHIFT = 8 - LUT_BITS


def colour_features(rgb: np.ndarray) -> np.ndarray:
    """[..., 4] float32 (hue [deg], saturation, value, excess-green) of [..., 3] uint8 or [0, 1] float RGB."""
    f = np.asarray(rgb)
    f = f.astype(np.float32) * np.float32(1.0 / 255.0) if f.dtype == np.uint8 else f.astype(np.float32)
    shape = f.shape[:-1]
    f2 = np.ascontiguousarray(f.reshape(-1, 1, 3))
    hsv = cv2.cvtColor(f2, cv2.COLOR_RGB2HSV)  # H in [0, 360), S, V in [0, 1]
    r, g, b = f2[..., 0], f2[..., 1], f2[..., 2]
    total = r + g + b
    exg = np.divide(2.0 * g - r - b, total, out=np.zeros_like(total), where=total > 0)  # black: 0
    return np.concatenate([hsv, exg[..., None]], axis=-1).reshape(*shape, 4)


class ColorSegmenter:
    """The colour-rule backend (see the module docstring).

    The hue/saturation/value/ExG tests depend on the colour alone, so they are evaluated once,
    at start-up, for the centre of every cell of a 6-bit-per-channel RGB cube, and stored as a
    bit code per cell (bit r: rule r's colour test holds). A frame then costs one table look-up
    per pixel, two box filters for texture, and one look-up from bit code to class.
    :meth:`rule_masks_exact` evaluates the same rules on the exact colours (the reference twin).
    """

    def __init__(self, cfg: SegmentationConfig) -> None:
        c = cfg.color
        n = len(c.rule_names)
        if n > 16:
            raise ValueError(f"color.rule_names must hold at most 16 rules, got {n}")
        self.table = CostTable(cfg.classes)
        self.rule_names = c.rule_names
        self._window = int(c.texture_window)
        self._lo = np.stack([c.hue_min, c.sat_min, c.val_min, c.exg_min], axis=1).astype(np.float32)  # [R, 4]
        self._hi = np.stack([c.hue_max, c.sat_max, c.val_max, c.exg_max], axis=1).astype(np.float32)  # [R, 4]
        tex = np.stack([c.texture_min, c.texture_max], axis=1).astype(np.float32)  # [R, 2]
        # Rules whose texture range is not the whole [0, 1] domain: (bit, lo, hi).
        self._texture_rules = [
            (1 << r, float(tex[r, 0]), float(tex[r, 1])) for r in range(n) if tex[r, 0] > 0 or tex[r, 1] < 1
        ]

        # Bit code of the rules that hold -> class of the first one (lowest set bit); none -> default.
        rule_class = np.array([cfg.classes.index(name) for name in c.rule_classes], dtype=np.uint8)
        codes = np.arange(1 << n, dtype=np.int64)
        first = np.log2(np.maximum(codes & -codes, 1)).astype(np.int64)
        self._first_rule = np.where(codes > 0, first, -1).astype(np.int16)  # [2^R]
        self._code_class = np.where(codes > 0, rule_class[first], cfg.classes.index(c.default_class)).astype(np.uint8)

        levels = (np.arange(1 << LUT_BITS, dtype=np.int64) << _SHIFT) + (1 << _SHIFT) // 2  # cell centres
        cube = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.uint8)
        self._code_lut = self._colour_bits(colour_features(cube))  # [64^3] uint16

    def _colour_bits(self, feats: np.ndarray) -> np.ndarray:
        """[...] uint16 bit code of the rules whose colour tests hold for features [..., 4]."""
        x = feats[..., None, :]  # [..., 1, 4] against [R, 4]
        inside = (x >= self._lo) & (x <= self._hi)  # [..., R, 4]
        wraps = self._lo[:, 0] > self._hi[:, 0]  # [R] hue ranges that wrap around 360
        hue_ok = np.where(wraps, (x[..., 0] >= self._lo[:, 0]) | (x[..., 0] <= self._hi[:, 0]), inside[..., 0])
        ok = hue_ok & inside[..., 1:].all(axis=-1)  # [..., R]
        weights = (1 << np.arange(ok.shape[-1], dtype=np.int64)).astype(np.uint16)
        return (ok.astype(np.uint16) * weights).sum(axis=-1, dtype=np.uint16)

    def texture(self, rgb: np.ndarray) -> np.ndarray:
        """[H, W] float32 standard deviation of the value channel (max of R, G, B, in [0, 1]) over the window."""
        r, g, b = cv2.split(rgb)
        v = cv2.max(cv2.max(r, g), b).astype(np.float32) * np.float32(1.0 / 255.0)
        k = (self._window, self._window)
        mean = cv2.blur(v, k, borderType=cv2.BORDER_REFLECT)
        mean_sq = cv2.blur(v * v, k, borderType=cv2.BORDER_REFLECT)
        return np.sqrt(np.maximum(mean_sq - mean * mean, 0.0))

    def _apply_texture(self, code: np.ndarray, rgb: np.ndarray) -> np.ndarray:
        if self._texture_rules:
            tex = self.texture(rgb)
            for bit, lo, hi in self._texture_rules:  # a loop over the few texture rules, each vectorised
                keep = cv2.inRange(tex, lo, hi).astype(np.uint16) & np.uint16(bit)  # bit where it holds
                code &= keep | np.uint16(0xFFFF ^ bit)
        return code

    def rule_masks(self, rgb: np.ndarray) -> np.ndarray:
        """[H, W] uint16 bit code per pixel (bit r: rule r holds), colours judged at their LUT cell centre."""
        rgb = check_rgb(rgb)
        q = rgb >> np.uint8(_SHIFT)
        idx = (q[..., 0].astype(np.int32) << (2 * LUT_BITS)) | (q[..., 1].astype(np.int32) << LUT_BITS) | q[..., 2]
        return self._apply_texture(self._code_lut[idx], rgb)

    def rule_masks_exact(self, rgb: np.ndarray) -> np.ndarray:
        """:meth:`rule_masks` on the exact pixel colours (slower; the reference in tests)."""
        rgb = check_rgb(rgb)
        return self._apply_texture(self._colour_bits(colour_features(rgb)), rgb)

    def rule_index(self, rgb: np.ndarray) -> np.ndarray:
        """[H, W] int16 index of the first rule that holds per pixel, -1 where none does."""
        return self._first_rule[self.rule_masks(rgb)]

    def segment(self, rgb: np.ndarray) -> Segmentation:
        """Classes and costs ([H, W]) of an RGB frame ([H, W, 3] uint8)."""
        code = self.rule_masks(rgb)
        class_image = self._code_class[code]
        score = (code > 0).astype(np.float32)
        return self.table.result(class_image, score)
