"""The colour backend's kernels (issue #22) against the array code they replaced, bit for bit.

``ArrayColorSegmenter`` keeps that array code (``confidence``, ``segment``, ``texture`` and the
per-winner tables as of bc3c874) on the same rule tables; the tests compare class image, cost image,
score and confidence by their bits (float32 viewed as uint32: the sign of a zero and NaN cost
included) on inputs the code did not make: simulator renders of several scenarios, the real KITTI
frames when ../shared/data is there, noise, and configurations that reach the kernels' corner
cases (no texture rule, a texture rule at bit 8 or above, ``min_confidence`` 0, a wrapping hue).
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.segmentation import ColorConfig, Segmentation, SegmentationConfig, check_rgb
from splatblox_ros.core.segmentation.color import ColorSegmenter
from splatblox_ros.core.segmentation.config import UNKNOWN_CLASS
from splatblox_ros.sim.scenarios import make_scenario
from test.conftest import shared_data


class ArrayColorSegmenter(ColorSegmenter):
    """The array formulation of ``confidence`` and ``segment`` (the reference; slow)."""

    def __init__(self, cfg: SegmentationConfig) -> None:
        super().__init__(cfg)
        n = len(self._rule_confidence)
        tex_rule = np.zeros(n, bool)
        tex_rule[[bit.bit_length() - 1 for bit, _, _ in self._texture_rules]] = True
        inside = np.concatenate([self._depth_lut, np.full((len(self._depth_lut), 1), np.inf, np.float32)], axis=1)
        win = np.empty_like(inside)
        for r in range(n + 1):
            rivals = self._rivals[r] & ~tex_rule
            rival = (-self._depth_lut[:, rivals]).min(axis=1) if rivals.any() else np.full(len(inside), np.inf, np.float32)
            win[:, r] = np.minimum(inside[:, r], rival)
        self._win_lut = np.clip(win, 0.0, 1.0).astype(np.float16).ravel()  # [64^3 * (R + 1)]
        self._tex_depth_lut = {r: self._depth_lut[:, r].astype(np.float16) for r in np.flatnonzero(tex_rule)}

    def texture(self, rgb: np.ndarray) -> np.ndarray:
        r, g, b = cv2.split(rgb)
        v = cv2.max(cv2.max(r, g), b).astype(np.float32) * np.float32(1.0 / 255.0)
        k = (self._window, self._window)
        mean = cv2.blur(v, k, borderType=cv2.BORDER_REFLECT)
        mean_sq = cv2.blur(v * v, k, borderType=cv2.BORDER_REFLECT)
        return np.sqrt(np.maximum(mean_sq - mean * mean, 0.0))

    def _apply_texture(self, code: np.ndarray, rgb: np.ndarray, tex: np.ndarray | None = None) -> np.ndarray:
        if self._texture_rules:
            tex = self.texture(rgb) if tex is None else tex
            for bit, lo, hi in self._texture_rules:
                keep = cv2.inRange(tex, lo, hi).astype(np.uint16) & np.uint16(bit)
                code &= keep | np.uint16(0xFFFF ^ bit)
        return code

    def confidence(self, rgb, code=None, tex=None, idx=None):
        rgb = check_rgb(rgb)
        if code is None:
            code = self.rule_masks(rgb)
        idx = (self._lut_index(rgb) if idx is None else idx).ravel()
        n = len(self._rule_confidence)
        first = self._first_rule[code.ravel()]
        col = np.where(first >= 0, first, n)
        conf = self._win_lut[idx * (n + 1) + col].astype(np.float32)
        if self._texture_rules:
            tex = (self.texture(rgb) if tex is None else tex).ravel()
            for bit, lo, hi in self._texture_rules:
                r = bit.bit_length() - 1
                own = first == r
                rival = self._rivals[:, r][col]
                sel = np.flatnonzero(own | rival)
                t = tex[sel]
                t_excess = np.maximum(np.maximum(lo - t, t - hi), 0.0) / self._tex_margin
                t_inner = np.minimum(t - lo if lo > 0 else np.inf, hi - t if hi < 1 else np.inf) / self._tex_margin
                depth = np.minimum(self._tex_depth_lut[r][idx[sel]].astype(np.float32), np.where(t_excess > 0, -t_excess, t_inner))
                c = conf[sel]
                c = np.where(own[sel], np.minimum(c, depth), c)
                conf[sel] = np.where(rival[sel], np.minimum(c, -depth), c)
        prior = np.where(first >= 0, self._rule_confidence[np.maximum(first, 0)], np.float32(1.0))
        return (np.clip(conf, 0.0, 1.0) * prior).astype(np.float32).reshape(rgb.shape[:2])

    def segment(self, rgb: np.ndarray) -> Segmentation:
        rgb = check_rgb(rgb)
        tex = self.texture(rgb) if self._texture_rules else None
        idx = self._lut_index(rgb)
        code = self._apply_texture(self._code_lut[idx], rgb, tex)
        class_image = self._code_class[code]
        score = self.confidence(rgb, code, tex, idx)
        unsure = score < self._min_confidence
        class_image = np.where(unsure, np.uint8(UNKNOWN_CLASS), class_image).astype(np.uint8)
        score = np.where(class_image == UNKNOWN_CLASS, np.float32(0.0), score).astype(np.float32)
        return self.table.result(class_image, score)


def _bits(a: np.ndarray) -> np.ndarray:
    return a.view(np.uint32) if a.dtype == np.float32 else a


def assert_same(new: ColorSegmenter, ref: ArrayColorSegmenter, rgb: np.ndarray) -> None:
    a, b = new.segment(rgb), ref.segment(rgb)
    for name in ("class_image", "cost_image", "score"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert np.array_equal(_bits(x), _bits(y)), f"{name}: {np.count_nonzero(_bits(x) != _bits(y))} pixels differ"
    c_new, c_ref = new.confidence(rgb), ref.confidence(rgb)
    assert np.array_equal(_bits(c_new), _bits(c_ref)), f"confidence: {np.count_nonzero(_bits(c_new) != _bits(c_ref))}"
    # the caller's rule codes and texture (here the exact-colour codes, which the LUT path never makes)
    code, tex = ref.rule_masks_exact(rgb), ref.texture(rgb)
    assert np.array_equal(_bits(new.confidence(rgb, code, tex)), _bits(ref.confidence(rgb, code, tex)))


def _pair(cfg: SegmentationConfig) -> tuple[ColorSegmenter, ArrayColorSegmenter]:
    return ColorSegmenter(cfg), ArrayColorSegmenter(cfg)


@pytest.fixture(scope="module")
def default_pair():
    return _pair(SegmentationConfig(backend="color"))


SIM_CASES = [("S1", 21, 0.2), ("S3", 22, 0.5), ("L1", 23, 0.3), ("T1", 24, 0.6)]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "seed", "frac"), SIM_CASES)
def test_sim_renders_bit_identical(default_pair, name, seed, frac):
    robot = load_robot("ghost")
    sc = make_scenario(name, seed, robot)
    (sx, sy, yaw), (gx, gy) = sc.start, sc.goal[:2]
    sc.world.place_robot(robot, sx + frac * (gx - sx), sy + frac * (gy - sy), yaw)
    rgb = sc.world.render(robot.camera_model(), sc.world.T_odom_camera, stamp_ns=seed).rgb
    new, ref = default_pair
    out = new.segment(rgb)
    assert len(np.unique(out.class_image)) >= 3 and 0.05 < (out.class_image == UNKNOWN_CLASS).mean() < 0.95
    assert_same(new, ref, rgb)


@pytest.mark.data
@pytest.mark.parametrize("image", ["000000", "000001"])
def test_kitti_bit_identical(default_pair, image):
    path = shared_data("kitti_object", "image_2", f"{image}.png")  # skips with the reason when absent
    rgb = cv2.imread(str(path), cv2.IMREAD_COLOR)[:, :, ::-1]  # a negative-stride view, as the node may get
    assert_same(*default_pair, rgb)


def _noise(seed: int, shape=(97, 131)) -> np.ndarray:
    """Smooth colour ramps plus noise: crosses many rule faces; odd sizes (partial kernel blocks)."""
    rng = np.random.default_rng(seed)
    base = np.cumsum(rng.normal(0, 5, (*shape, 3)), axis=1) + rng.integers(20, 235, (shape[0], 1, 3))
    return np.clip(base + rng.normal(0, 8, base.shape), 0, 255).astype(np.uint8)


def test_noise_and_edge_images_bit_identical(default_pair):
    new, ref = default_pair
    rng = np.random.default_rng(5)
    for rgb in (_noise(1), _noise(2, (480, 640)), rng.integers(0, 256, (64, 80, 3), dtype=np.uint8),
                np.zeros((3, 5, 3), np.uint8), np.full((1, 1, 3), 255, np.uint8), np.full((9, 300, 3), 140, np.uint8)):  # fmt: skip
        assert_same(new, ref, rgb)


_C = ColorConfig()
_N = len(_C.rule_names)
CONFIG_CASES = {
    "no texture rule": {"texture_min": (0.0,) * _N, "texture_max": (1.0,) * _N},
    "min_confidence 0 (every zero kept)": {"min_confidence": 0.0},
    "a high threshold, no caps": {"min_confidence": 0.9, "rule_confidence": (1.0,) * _N},
    "texture ranges on sky and pavement too, wider margins": {
        "texture_min": (0.01, *_C.texture_min[1:8], 0.002), "texture_max": (0.3, *_C.texture_max[1:]),
        "margin_texture": 0.02, "margin_hue": 12.0},  # fmt: skip
    "a wrapping hue, obstacle by default": {
        "hue_min": (300.0, *_C.hue_min[1:]), "hue_max": (40.0, *_C.hue_max[1:]), "default_class": "obstacle"},  # fmt: skip
}


@pytest.mark.parametrize("case", list(CONFIG_CASES))
def test_configurations_reaching_the_corner_cases_bit_identical(case):
    cfg = SegmentationConfig(backend="color", color=replace(_C, **CONFIG_CASES[case]))
    assert_same(*_pair(cfg), np.concatenate([_noise(3), _noise(4)], axis=0))


def test_a_texture_rule_at_bit_8_or_above_bit_identical():
    # cv2.inRange's 255 masked by a bit >= 256 is 0: such a rule never holds (as before; kept, not fixed here)
    names = tuple(f"r{i}" for i in range(10))
    cfg = SegmentationConfig(backend="color", color=ColorConfig(
        rule_names=names, rule_classes=("obstacle", "stable") * 5, hue_min=tuple(36.0 * i for i in range(10)),
        hue_max=tuple(36.0 * i + 40.0 for i in range(9)) + (359.0,), sat_min=(0.1,) * 10, sat_max=(1.0,) * 10,
        val_min=(0.1,) * 10, val_max=(1.0,) * 10, exg_min=(-1.0,) * 10, exg_max=(2.0,) * 10,
        texture_min=(0.0,) * 8 + (0.01, 0.0), texture_max=(1.0,) * 9 + (0.05,), rule_confidence=(1.0,) * 10,
        default_class="stable"))  # fmt: skip
    assert_same(*_pair(cfg), _noise(6))


def test_confidence_rejects_codes_and_textures_that_do_not_fit(default_pair):
    new, _ = default_pair
    rgb = _noise(7, (8, 10))
    with pytest.raises(ValueError, match="like rgb"):
        new.confidence(rgb, np.zeros((8, 9), np.uint16))
    with pytest.raises(ValueError, match="like rgb"):
        new.confidence(rgb, tex=np.zeros((4, 10), np.float32))
    with pytest.raises(ValueError, match="rule bit codes"):
        new.confidence(rgb, np.full((8, 10), 1 << len(new.rule_names), np.int64))
