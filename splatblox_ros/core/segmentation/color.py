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

Confidence, per pixel, in [0, 1]: the L-infinity distance, in units of the per-feature margins
(``margin_hue``, ``margin_sat``, ...), from the pixel's features to the nearest point where its class
would change: the faces of the winning rule's box (hue circular; faces at the edge of a feature's
domain are no faces), and the boxes of earlier rules of another class, capped at 1. A pixel deep
inside its rule and far from every rival scores 1; a pixel on a boundary scores 0. Pixels below
``min_confidence`` are unknown (class 255, cost NaN): where the rules do not clearly fire, the
backend says so, and the fusion falls back to the LiDAR there. Each rule's ``rule_confidence`` caps
(multiplies) its pixels' confidence: a rule whose evidence is weak everywhere (darkness alone) can
be kept for its class image and still never decide a cost.

A frame costs two box filters (OpenCV) and one numba kernel (:func:`_segment_pixels`): per block of
pixels, one pass reads each pixel's row of the per-cell table (bit code, colour confidences, texture
rules' colour depths) and the others do the texture tests, class, confidence and the unknown rule
from the cached rows, with the same float32 operations in the same order as the array code it
replaced (issue #22: 37.5 ms per 640x480 frame before; ``test_color_speed_equivalence`` keeps that
code and checks class, cost, score and confidence bit for bit).
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

from splatblox_ros.core.segmentation.base import CostTable, Segmentation, check_rgb
from splatblox_ros.core.segmentation.config import UNKNOWN_CLASS, SegmentationConfig

#: Bits per channel of the colour look-up table (64^3 cells; colours are judged at cell centres).
LUT_BITS = 6
_SHIFT = 8 - LUT_BITS


#: float16 bit pattern -> its float32 value (exact): the kernels read the float16 tables as uint16.
_HALF_TO_FLOAT = np.arange(1 << 16, dtype=np.uint32).astype(np.uint16).view(np.float16).astype(np.float32)

# The kernels below repeat the array code's float32 operations on each pixel, in its order, without
# branches (a pixel's rules and faces are unpredictable: a mispredicted branch costs more than the
# arithmetic). NumPy's minimum/maximum return the second operand on a tie, as ``_min``/``_max`` do
# (minss/maxss): the sign of a zero comes out the same too. Where the array code picks a value with a
# mask, the kernels take ``_min``/``_max`` against a bound looked up by the mask: +inf (no change) or
# -inf / 0 (the value itself). error_model="numpy": the divisions by a margin need no zero check.
_ZERO = np.float32(0.0)
_ONE = np.float32(1.0)
_INF = np.float32(np.inf)
_KERNEL = {"cache": True, "nogil": True, "error_model": "numpy"}
#: ``_max(x, _FLOOR[m])``: x where m, +inf where not (x is never -inf or NaN).
_FLOOR = np.array([np.inf, -np.inf], dtype=np.float32)
#: ``_min(x, _CEIL[m])``: x where m (x finite), +0.0 where not (also for x = -0.0, as ``np.where(~m, 0.0, x)``).
_CEIL = np.array([0.0, np.inf], dtype=np.float32)
#: Pixels per block: a block's table rows stay in the L1 cache between the passes over it.
_BLOCK = 256


@njit(**_KERNEL, inline="always")
def _min(a, b):
    return a if a < b else b


@njit(**_KERNEL, inline="always")
def _max(a, b):
    return a if a > b else b


@njit(**_KERNEL, inline="always")
def _cell(rgb, p):
    """The LUT cell of pixel ``p`` of [P, 3] uint8 RGB."""
    return (
        ((np.int64(rgb[p, 0]) >> _SHIFT) << (2 * LUT_BITS))
        | ((np.int64(rgb[p, 1]) >> _SHIFT) << LUT_BITS)
        | (np.int64(rgb[p, 2]) >> _SHIFT)
    )


@njit(**_KERNEL, inline="always")
def _u(i):
    """An index as uint64: numba adds no negative-index wrap-around for unsigned ones (all ours are >= 0)."""
    return np.uint64(i)


@njit(**_KERNEL)
def _block_confidence(m, rows, codes, tex, out, work, winner, cell_lut, width, half, winner_of, prior, tex_rule,
                      rival_bits, tex_lo, tex_hi, tex_margin):  # fmt: skip
    """Confidence (before ``min_confidence``) of ``m`` pixels: the offsets of their table rows in the
    flat ``cell_lut`` and their rule codes [m] int64, texture [m] float32, into ``out`` [m];
    ``work``: [(1 + T) * _BLOCK] float32, ``winner``: [_BLOCK] int64 scratch.

    A gather pass (the table rows, in cache) and one short loop per texture rule (no look-ups:
    vectorised). The texture depth is the array code's ``where(excess > 0, -excess, inner)`` without
    the select: outside the range (t < lo, so lo > 0 as t >= 0; or t > hi, so hi < 1 as t <= 1) the
    inner term is the nearer face's ``(t - lo) / m`` or ``(hi - t) / m``, which is ``-excess`` bit
    for bit (``fl(a - b) = -fl(b - a)``, ``fl(-x / m) = -fl(x / m)``)."""
    n = prior.shape[0] - 1
    n_tex = tex_lo.shape[0]
    for j in range(m):
        row = rows[j]
        col = winner_of[_u(codes[j])]  # the first rule that holds, n: none
        out[j] = half[cell_lut[_u(row + 1 + col)]]  # the winner's colour confidence against the non-texture rivals
        work[j] = prior[_u(col)]
        winner[j] = col
        for k in range(n_tex):
            work[_u((1 + k) * _BLOCK + j)] = half[cell_lut[_u(row + n + 2 + k)]]  # texture rule k's colour depth
    for k in range(n_tex):
        r, rivals = tex_rule[k], rival_bits[k]  # bit w of rivals: rule k is a rival of winner w
        lo, hi = tex_lo[k], tex_hi[k]
        lo_face, hi_face = lo > _ZERO, hi < _ONE
        colour_depth = work[(1 + k) * _BLOCK : (2 + k) * _BLOCK]
        for j in range(m):
            t = tex[j]
            col = winner[j]
            depth = _min(colour_depth[j], _min(t - lo if lo_face else _INF, hi - t if hi_face else _INF) / tex_margin)
            c = _min(out[j], _max(depth, _FLOOR[1] if col == r else _FLOOR[0]))  # the winner's own face
            out[j] = _min(c, _max(-depth, _FLOOR[1] if (rivals >> col) & 1 else _FLOOR[0]))  # a rival's box
    for j in range(m):  # np.clip(c, 0, 1), which keeps a -0.0 (c <= 1: the table is clipped, the terms lower it)
        out[j] = _max(_ZERO, out[j]) * work[j]


@njit(**_KERNEL)
def _segment_pixels(rgb, mean, mean_sq, code_class, tex_bit, min_confidence, unknown, cost_of, class_out, cost_out,
                    score_out, cell_lut, width, half, winner_of, prior, tex_rule, rival_bits, tex_lo, tex_hi,
                    tex_margin):  # fmt: skip
    """Class and score of each pixel of [P, 3] uint8 RGB, from the texture's box means [P] (unused
    without texture rules), into ``class_out`` [P] uint8, ``cost_out`` [P] float32 (``cost_of`` [256]:
    the cost table's cost per class id) and ``score_out`` [P] float32.

    Per block, a first pass reads each pixel's table row (the cache misses: a short loop, many in
    flight), the others work on the cached rows."""
    n_tex = tex_lo.shape[0]
    rows = np.empty(_BLOCK, np.int64)
    codes = np.empty(_BLOCK, np.int64)
    tex = np.zeros(_BLOCK, np.float32)
    conf = np.empty(_BLOCK, np.float32)
    work = np.empty((1 + n_tex) * _BLOCK, np.float32)
    winner = np.empty(_BLOCK, np.int64)
    for start in range(0, rgb.shape[0], _BLOCK):
        m = min(_BLOCK, rgb.shape[0] - start)
        for j in range(m):
            rows[j] = _cell(rgb, _u(start + j)) * width
            codes[j] = cell_lut[_u(rows[j])]
        if n_tex > 0:
            for j in range(m):
                p = start + j
                tex[j] = np.sqrt(_max(mean_sq[p] - mean[p] * mean[p], _ZERO))
        for k in range(n_tex):  # cv2.inRange's 255 where lo <= t <= hi, masked by the rule's bit
            lo, hi, bit = tex_lo[k], tex_hi[k], tex_bit[k]
            for j in range(m):
                keep = (255 * np.int64(_max(lo - tex[j], tex[j] - hi) <= _ZERO)) & bit
                codes[j] &= keep | (0xFFFF ^ bit)
        _block_confidence(m, rows, codes, tex, conf, work, winner, cell_lut, width, half, winner_of, prior, tex_rule,
                          rival_bits, tex_lo, tex_hi, tex_margin)  # fmt: skip
        for j in range(m):
            c = conf[j]
            cls = np.int64(code_class[_u(codes[j])])
            cls += np.int64(c < min_confidence) * (unknown - cls)
            class_out[start + j] = cls
            cost_out[start + j] = cost_of[_u(cls)]
            score_out[start + j] = _min(c, _CEIL[np.int64(cls != unknown)])


@njit(**_KERNEL)
def _confidence_pixels(rgb, code, tex, out, cell_lut, width, half, winner_of, prior, tex_rule, rival_bits, tex_lo,
                       tex_hi, tex_margin):  # fmt: skip
    """Confidence of each pixel of [P, 3] uint8 RGB with rule codes [P] int64 and texture [P] into ``out`` [P]."""
    rows = np.empty(_BLOCK, np.int64)
    work = np.empty((1 + tex_lo.shape[0]) * _BLOCK, np.float32)
    winner = np.empty(_BLOCK, np.int64)
    for start in range(0, rgb.shape[0], _BLOCK):
        stop = min(start + _BLOCK, rgb.shape[0])
        for j in range(stop - start):
            rows[j] = _cell(rgb, start + j) * width
        _block_confidence(stop - start, rows, code[start:stop], tex[start:stop], out[start:stop], work, winner,
                          cell_lut, width, half, winner_of, prior, tex_rule, rival_bits, tex_lo, tex_hi,
                          tex_margin)  # fmt: skip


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
    bit code per cell (bit r: rule r's colour test holds), with the colour part of the confidence.
    A frame then costs one table row per pixel, two box filters for texture, and small look-ups.
    :meth:`rule_masks_exact` evaluates the same rules on the exact colours (the reference twin).
    """

    def __init__(self, cfg: SegmentationConfig) -> None:
        c = cfg.color
        n = len(c.rule_names)
        if n > 16:
            raise ValueError(f"color.rule_names must hold at most 16 rules, got {n}")
        self.table = CostTable(cfg.classes)
        self._cost_of = self.table.cost_of(np.arange(256, dtype=np.uint8))  # [256] per class id, as table.result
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

        # Confidence: margins per feature, which faces bound a rule, and the rivals of each winner.
        self._margin = np.array([c.margin_hue, c.margin_sat, c.margin_val, c.margin_exg], dtype=np.float32)
        self._hue_bounded = ~((self._lo[:, 0] <= 0.0) & (self._hi[:, 0] >= 360.0))  # [R]
        domain_lo = np.array([0.0, 0.0, -1.0], dtype=np.float32)  # sat, val, exg
        domain_hi = np.array([1.0, 1.0, 2.0], dtype=np.float32)
        self._lo_face = self._lo[:, 1:] > domain_lo  # [R, 3]
        self._hi_face = self._hi[:, 1:] < domain_hi
        self._tex_margin = float(c.margin_texture)
        self._rule_confidence = np.asarray(c.rule_confidence, dtype=np.float32)  # [R]
        self._min_confidence = float(c.min_confidence)
        cls_of = np.array([cfg.classes.index(name) for name in c.rule_classes], dtype=np.int64)
        default_cls = cfg.classes.index(c.default_class)
        # rivals[r, q]: rule q is earlier than r and gives another class (row n: no rule held).
        earlier = np.tri(n, n, -1, dtype=bool)  # [r, q] q < r
        rivals = earlier & (cls_of[None, :] != cls_of[:, None])
        self._rivals = np.concatenate([rivals, (cls_of != default_cls)[None, :]], axis=0)  # [R + 1, R]

        levels = (np.arange(1 << LUT_BITS, dtype=np.int64) << _SHIFT) + (1 << _SHIFT) // 2  # cell centres
        cube = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.uint8)
        cube_features = colour_features(cube)
        self._code_lut = self._colour_bits(cube_features)  # [64^3] uint16
        self._depth_lut = self._colour_depth(cube_features)  # [64^3, R] float32
        # The fast path's table, one row per cell (a power-of-two width, 32 bytes for the default rules;
        # 64-byte aligned, so that a pixel's row lies in as few cache lines as it can): [bit code, the colour confidence per winner (column R: no rule) against the rivals
        # without a texture range, the colour depth of each texture rule], float16 values as their bits.
        tex_rules = np.array([bit.bit_length() - 1 for bit, _, _ in self._texture_rules], dtype=np.int64)  # [T]
        tex_rule = np.zeros(n, bool)
        tex_rule[tex_rules] = True
        inside = np.concatenate([self._depth_lut, np.full((len(self._depth_lut), 1), np.inf, np.float32)], axis=1)
        win = np.empty_like(inside)
        for r in range(n + 1):  # a loop over the few rules, each over the whole table
            rivals = self._rivals[r] & ~tex_rule
            rival = (-self._depth_lut[:, rivals]).min(axis=1) if rivals.any() else np.full(len(inside), np.inf, np.float32)
            win[:, r] = np.minimum(inside[:, r], rival)
        columns = [
            self._code_lut[:, None],
            np.clip(win, 0.0, 1.0).astype(np.float16).view(np.uint16),  # [64^3, R + 1]
            self._depth_lut[:, tex_rules].astype(np.float16).view(np.uint16),  # [64^3, T]
        ]
        width = 1 << int(np.ceil(np.log2(n + 2 + len(tex_rules))))  # a power of two (default rules: 16)
        store = np.zeros(len(self._code_lut) * width + 32, np.uint16)
        start = (-store.ctypes.data // 2) % 32  # 64-byte aligned
        self._cell_lut = store[start : start + len(self._code_lut) * width].reshape(-1, width)  # [64^3, width]
        self._cell_lut[:, : n + 2 + len(tex_rules)] = np.concatenate(columns, axis=1)
        self._tex_bit = np.array([bit for bit, _, _ in self._texture_rules], dtype=np.int64)  # [T]
        self._conf_tables = (
            self._cell_lut.ravel(),  # the kernels index the flat table: row offset cell * width
            width,
            _HALF_TO_FLOAT,
            np.where(self._first_rule >= 0, self._first_rule, n).astype(np.int64),  # [2^R] the winner (n: none)
            np.append(self._rule_confidence, np.float32(1.0)),  # [R + 1] the cap per winner (none: 1)
            tex_rules,
            (self._rivals[:, tex_rules].astype(np.int64) << np.arange(n + 1)[:, None]).sum(axis=0),  # [T] bit masks
            np.array([lo for _, lo, _ in self._texture_rules], dtype=np.float32),  # [T] (cv2.inRange: float32)
            np.array([hi for _, _, hi in self._texture_rules], dtype=np.float32),
            np.float32(self._tex_margin),  # NumPy divides float32 by the Python float in float32
        )

    def _colour_bits(self, feats: np.ndarray) -> np.ndarray:
        """[...] uint16 bit code of the rules whose colour tests hold for features [..., 4]."""
        x = feats[..., None, :]  # [..., 1, 4] against [R, 4]
        inside = (x >= self._lo) & (x <= self._hi)  # [..., R, 4]
        wraps = self._lo[:, 0] > self._hi[:, 0]  # [R] hue ranges that wrap around 360
        hue_ok = np.where(wraps, (x[..., 0] >= self._lo[:, 0]) | (x[..., 0] <= self._hi[:, 0]), inside[..., 0])
        ok = hue_ok & inside[..., 1:].all(axis=-1)  # [..., R]
        weights = (1 << np.arange(ok.shape[-1], dtype=np.int64)).astype(np.uint16)
        return (ok.astype(np.uint16) * weights).sum(axis=-1, dtype=np.uint16)

    def _colour_depth(self, feats: np.ndarray) -> np.ndarray:
        """[..., R] float32 signed depth of features [..., 4] in each rule's colour box, in margins:
        >= 0 inside (the distance to the nearest face), < 0 outside (minus the L-inf distance to the box)."""
        x = feats[..., None, :].astype(np.float32)  # [..., 1, 4]
        big = np.float32(np.inf)
        # hue: circular distance to the nearer end of the range; inside or outside from the rule test
        h = x[..., 0]
        def circ(a, b):
            d = np.abs(a - b) % np.float32(360.0)
            return np.minimum(d, np.float32(360.0) - d)
        d_end = np.minimum(circ(h, self._lo[:, 0]), circ(h, self._hi[:, 0])) / self._margin[0]  # [..., R]
        wraps = self._lo[:, 0] > self._hi[:, 0]
        h_in = np.where(wraps, (h >= self._lo[:, 0]) | (h <= self._hi[:, 0]), (h >= self._lo[:, 0]) & (h <= self._hi[:, 0]))
        hue_depth = np.where(self._hue_bounded, np.where(h_in, d_end, -d_end), big)
        # sat, val, exg: distance to each face (a face at the domain's edge does not count when inside)
        y = x[..., 1:]  # [..., 1, 3]
        m = self._margin[1:]
        below = (self._lo[:, 1:] - y) / m  # > 0: below the range
        above = (y - self._hi[:, 1:]) / m  # > 0: above it
        excess = np.maximum(np.maximum(below, above), 0.0).max(axis=-1)  # [..., R]
        inner = np.minimum(np.where(self._lo_face, -below, big), np.where(self._hi_face, -above, big)).min(axis=-1)
        box_depth = np.where(excess > 0, -excess, inner)
        return np.minimum(hue_depth, box_depth).astype(np.float32)

    def texture(self, rgb: np.ndarray) -> np.ndarray:
        """[H, W] float32 standard deviation of the value channel (max of R, G, B, in [0, 1]) over the window."""
        mean, mean_sq = self._texture_moments(rgb)
        return np.sqrt(np.maximum(mean_sq - mean * mean, 0.0))

    def _texture_moments(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[H, W] float32 box means of the value channel and of its square (``texture``'s two filters)."""
        r, g, b = cv2.split(rgb)
        v = cv2.max(cv2.max(r, g), b).astype(np.float32) * np.float32(1.0 / 255.0)
        k = (self._window, self._window)
        return cv2.blur(v, k, borderType=cv2.BORDER_REFLECT), cv2.blur(v * v, k, borderType=cv2.BORDER_REFLECT)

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
        return self._apply_texture(self._code_lut[self._lut_index(rgb)], rgb)

    def rule_masks_exact(self, rgb: np.ndarray) -> np.ndarray:
        """:meth:`rule_masks` on the exact pixel colours (slower; the reference in tests)."""
        rgb = check_rgb(rgb)
        return self._apply_texture(self._colour_bits(colour_features(rgb)), rgb)

    def rule_index(self, rgb: np.ndarray) -> np.ndarray:
        """[H, W] int16 index of the first rule that holds per pixel, -1 where none does."""
        return self._first_rule[self.rule_masks(rgb)]

    def _lut_index(self, rgb: np.ndarray) -> np.ndarray:
        q = rgb >> np.uint8(_SHIFT)
        return (q[..., 0].astype(np.int32) << (2 * LUT_BITS)) | (q[..., 1].astype(np.int32) << LUT_BITS) | q[..., 2]

    def confidence(self, rgb: np.ndarray, code: np.ndarray | None = None, tex: np.ndarray | None = None) -> np.ndarray:
        """[H, W] float32 confidence in [0, 1] of each pixel's class (module docstring), before ``min_confidence``.

        Per pixel: one table look-up for the winner's colour confidence against the rivals without
        a texture range, then, for each texture rule the pixel's winner is or that is a rival of it,
        that rule's colour depth (a look-up) against its texture terms. ``code``, ``tex``: the rule
        masks and texture of ``rgb`` when the caller has them."""
        rgb = check_rgb(rgb)
        h, w = rgb.shape[:2]
        code = (self.rule_masks(rgb) if code is None else np.asarray(code)).astype(np.int64).ravel()
        if self._texture_rules:
            tex = (self.texture(rgb) if tex is None else np.asarray(tex)).astype(np.float32).ravel()
        else:
            tex = np.zeros(h * w, np.float32)
        if code.size != h * w or tex.size != h * w:  # the kernel does not check its indices
            raise ValueError(f"code and tex must be [{h}, {w}] like rgb, got {code.size} and {tex.size} values")
        if code.min() < 0 or code.max() >= len(self._first_rule):
            raise ValueError(f"code must hold rule bit codes in [0, {len(self._first_rule)})")
        out = np.empty(h * w, np.float32)
        _confidence_pixels(rgb.reshape(-1, 3), code, tex, out, *self._conf_tables)
        return out.reshape(h, w)

    def confidence_reference(self, rgb: np.ndarray, code: np.ndarray | None = None) -> np.ndarray:
        """:meth:`confidence` from the full [H, W, R] depth table (slower; the reference in tests)."""
        rgb = check_rgb(rgb)
        if code is None:
            code = self.rule_masks(rgb)
        depth = self._depth_lut[self._lut_index(rgb)]  # [H, W, R]
        if self._texture_rules:
            tex = self.texture(rgb)
            for bit, lo, hi in self._texture_rules:
                r = bit.bit_length() - 1
                t_excess = np.maximum(np.maximum(lo - tex, tex - hi), 0.0) / self._tex_margin
                t_inner = np.minimum(tex - lo if lo > 0 else np.inf, hi - tex if hi < 1 else np.inf) / self._tex_margin
                depth[..., r] = np.minimum(depth[..., r], np.where(t_excess > 0, -t_excess, t_inner))
        first = self._first_rule[code].astype(np.int64)  # [H, W], -1: no rule
        n = depth.shape[-1]
        inside = np.where(first >= 0, np.take_along_axis(depth, np.maximum(first, 0)[..., None], axis=-1)[..., 0], np.inf)
        rivals = self._rivals[np.where(first >= 0, first, n)]  # [H, W, R]
        rival = np.where(rivals, -depth, np.inf).min(axis=-1)
        prior = np.where(first >= 0, self._rule_confidence[np.maximum(first, 0)], np.float32(1.0))
        return (np.clip(np.minimum(inside, rival), 0.0, 1.0) * prior).astype(np.float32)

    def segment(self, rgb: np.ndarray) -> Segmentation:
        """Classes, costs and confidence ([H, W]) of an RGB frame ([H, W, 3] uint8); unknown where the
        confidence is below ``min_confidence`` (score 0 there). One kernel after the texture filters."""
        rgb = check_rgb(rgb)
        h, w = rgb.shape[:2]
        if self._texture_rules:
            mean, mean_sq = (m.ravel() for m in self._texture_moments(rgb))
        else:
            mean = mean_sq = np.zeros(0, np.float32)
        class_image = np.empty((h, w), np.uint8)
        cost_image = np.empty((h, w), np.float32)
        score = np.empty((h, w), np.float32)
        _segment_pixels(rgb.reshape(-1, 3), mean, mean_sq, self._code_class, self._tex_bit,
                        np.float32(self._min_confidence), UNKNOWN_CLASS, self._cost_of, class_image.ravel(),
                        cost_image.ravel(), score.ravel(), *self._conf_tables)  # fmt: skip
        return Segmentation(class_image=class_image, cost_image=cost_image, score=score)
