"""The weight-free colour backend: rules, order, hue wrap-around, LUT against exact colours, overlay."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from splatblox_ros.core.segmentation import (
    UNKNOWN_CLASS,
    ColorConfig,
    SegmentationConfig,
    make_segmenter,
    overlay,
)
from splatblox_ros.core.segmentation.color import LUT_BITS, ColorSegmenter, colour_features


def _rules(*rules, default="unknown"):
    """ColorConfig from (name, class, hue, sat, val, exg, texture) tuples of (lo, hi) ranges."""
    kw = {"rule_names": tuple(r[0] for r in rules), "rule_classes": tuple(r[1] for r in rules),
          "rule_confidence": (1.0,) * len(rules)}
    for i, k in enumerate(("hue", "sat", "val", "exg", "texture")):
        kw[f"{k}_min"] = tuple(float(r[2 + i][0]) for r in rules)
        kw[f"{k}_max"] = tuple(float(r[2 + i][1]) for r in rules)
    return SegmentationConfig(backend="color", color=ColorConfig(**kw, default_class=default))


ANY_H, ANY, ANY_E = (0, 360), (0, 1), (-1, 2)


def _patches(*colours, size=16):
    """A 1-row strip of uniform square patches, [size, size * n, 3] uint8."""
    return np.concatenate([np.full((size, size, 3), c, np.uint8) for c in colours], axis=1)


def test_default_rules_on_typical_colours():
    seg = make_segmenter(SegmentationConfig(backend="color"))
    names = seg.table.names
    sky, bush, lawn, tall_grass, dirt, pavement = (
        (158, 194, 237), (28, 69, 43), (107, 148, 69), (140, 158, 71), (128, 102, 74), (148, 148, 145),
    )  # fmt: skip
    out = seg.segment(_patches(sky, bush, lawn, tall_grass, dirt, pavement))
    got = [out.class_image[8, 8 + 16 * i] for i in range(6)]
    assert got[0] == UNKNOWN_CLASS and np.isnan(out.cost_image[8, 8])
    assert [names[g] for g in got[1:]] == ["obstacle", "granular", "high_resistance", "granular", "stable"]
    assert out.cost_image[8, 8 + 16] == 1.0
    assert out.class_image.shape == (16, 96) and out.cost_image.dtype == np.float32


def test_texture_separates_smooth_from_rough_grey():
    seg = make_segmenter(SegmentationConfig(backend="color"))
    rng = np.random.default_rng(0)
    smooth = np.full((40, 40, 3), 140, np.uint8)
    rough = np.clip(140 + rng.normal(0, 30, (40, 40, 1)), 0, 255).astype(np.uint8).repeat(3, axis=2)
    names = seg.table.names
    c_smooth = np.bincount(seg.segment(smooth).class_image.ravel()).argmax()
    c_rough = np.bincount(seg.segment(rough).class_image[5:-5, 5:-5].ravel()).argmax()
    assert names[c_smooth] == "stable" and names[c_rough] == "poor_foothold"


def test_first_matching_rule_wins_and_default_class():
    cfg = _rules(
        ("green", "high_resistance", (90, 150), ANY, ANY, ANY_E, ANY),
        ("anything", "obstacle", ANY_H, ANY, ANY, ANY_E, ANY),
    )
    seg = ColorSegmenter(cfg)
    out = seg.segment(_patches((20, 200, 20), (200, 20, 20)))
    names = seg.table.names
    assert names[out.class_image[0, 0]] == "high_resistance"  # both rules hold: the first wins
    assert names[out.class_image[0, 20]] == "obstacle"
    only_green = ColorSegmenter(_rules(("green", "high_resistance", (90, 150), ANY, ANY, ANY_E, ANY), default="stable"))
    assert names[only_green.segment(_patches((200, 20, 20))).class_image[0, 0]] == "stable"


def test_hue_range_wraps_around_360():
    seg = ColorSegmenter(_rules(("red", "obstacle", (330, 30), (0.5, 1), ANY, ANY_E, ANY)))
    out = seg.segment(_patches((230, 20, 60), (230, 60, 20), (20, 230, 20), (20, 20, 230)))  # hue ~349, ~11, 120, 240
    row = out.class_image[0, ::16]
    assert list(row[:2]) == [4, 4] and list(row[2:]) == [UNKNOWN_CLASS, UNKNOWN_CLASS]


def test_lut_matches_exact_colours():
    seg = make_segmenter(SegmentationConfig(backend="color"))
    # exact at LUT cell centres
    step = 1 << (8 - LUT_BITS)
    rng = np.random.default_rng(1)
    centres = (rng.integers(0, 1 << LUT_BITS, (64, 64, 3)) * step + step // 2).astype(np.uint8)
    np.testing.assert_array_equal(seg.rule_masks(centres), seg.rule_masks_exact(centres))
    # elsewhere only colours within half a cell of a rule boundary may differ
    smooth = np.clip(
        np.cumsum(rng.normal(0, 3, (96, 128, 3)), axis=1) + rng.integers(40, 200, (96, 1, 3)), 0, 255
    ).astype(np.uint8)
    agree = (seg.rule_index(smooth) == seg._first_rule[seg.rule_masks_exact(smooth)]).mean()
    assert agree > 0.97, agree


def test_colour_features_known_values():
    f = colour_features(np.array([[255, 0, 0], [0, 255, 0], [0, 0, 0], [128, 128, 128]], np.uint8))
    np.testing.assert_allclose(f[:, 0], [0.0, 120.0, 0.0, 0.0], atol=1e-3)  # hue
    np.testing.assert_allclose(f[:, 1], [1.0, 1.0, 0.0, 0.0], atol=1e-6)  # saturation
    np.testing.assert_allclose(f[:, 3], [-1.0, 2.0, 0.0, 0.0], atol=1e-6)  # excess green on chromaticity


def test_too_many_rules_rejected():
    rules = [(f"r{i}", "stable", ANY_H, ANY, ANY, ANY_E, ANY) for i in range(17)]
    with pytest.raises(ValueError, match="at most 16"):
        ColorSegmenter(_rules(*rules))


def test_overlay_tints_known_pixels_only():
    rgb = np.full((4, 4, 3), 100, np.uint8)
    cls = np.full((4, 4), UNKNOWN_CLASS, np.uint8)
    cls[:2] = 4
    out = overlay(rgb, cls, 5, alpha=1.0)
    np.testing.assert_array_equal(out[2:], rgb[2:])
    np.testing.assert_array_equal(out[:2].reshape(-1, 3), np.tile([220, 30, 30], (8, 1)))
    half = overlay(rgb, cls, 5, alpha=0.5)
    np.testing.assert_array_equal(half[0, 0], [160, 65, 65])


def _grey(v: int) -> np.ndarray:
    return np.full((8, 8, 3), v, np.uint8)


def test_confidence_grows_with_the_distance_to_the_nearest_class_change():
    # one rule, "bright", on value [0.5, 1]: its only face is at 0.5 (1 is the domain's edge).
    cfg = _rules(("bright", "stable", ANY_H, ANY, (0.5, 1.0), ANY_E, ANY))
    seg = ColorSegmenter(cfg)
    m = cfg.color.margin_val
    for v in (130, 134, 138, 142):  # LUT cell centres (4k + 2), where the table is exact
        expect = min(1.0, (v / 255.0 - 0.5) / m)
        assert float(seg.confidence(_grey(v))[4, 4]) == pytest.approx(expect, abs=0.02), v
    assert seg.confidence(_grey(200))[4, 4] == pytest.approx(1.0)  # deep inside: fully sure
    assert seg.confidence(_grey(255))[4, 4] == pytest.approx(1.0)  # the domain's edge is no face
    # monotonic in the depth
    conf = [float(seg.confidence(_grey(v))[4, 4]) for v in range(128, 160, 4)]
    assert conf == sorted(conf) and conf[0] < 0.3 and conf[-1] == pytest.approx(1.0)


def test_an_earlier_rule_of_another_class_nearby_lowers_confidence_one_of_the_same_class_does_not():
    rival = ColorSegmenter(_rules(("dark", "obstacle", ANY_H, ANY, (0.0, 0.4), ANY_E, ANY),
                                  ("grey", "stable", ANY_H, ANY, ANY, ANY_E, ANY)))
    friend = ColorSegmenter(_rules(("dark", "stable", ANY_H, ANY, (0.0, 0.4), ANY_E, ANY),
                                   ("grey", "stable", ANY_H, ANY, ANY, ANY_E, ANY)))
    just_above = _grey(int(255 * 0.41) + 1)  # "grey", just past the "dark" box
    assert rival.confidence(just_above)[4, 4] < 0.5
    assert friend.confidence(just_above)[4, 4] == pytest.approx(1.0)
    assert rival.confidence(_grey(220))[4, 4] == pytest.approx(1.0)  # far from the rival


def test_unsure_pixels_are_unknown_with_nan_cost_and_rule_confidence_caps():
    cfg = _rules(("dark", "obstacle", ANY_H, ANY, (0.0, 0.4), ANY_E, ANY),
                 ("grey", "stable", ANY_H, ANY, ANY, ANY_E, ANY))
    seg = ColorSegmenter(cfg)
    out = seg.segment(np.concatenate([_grey(int(255 * 0.41) + 1), _grey(220), _grey(20)], axis=1))
    assert out.class_image[4, 4] == UNKNOWN_CLASS and np.isnan(out.cost_image[4, 4]) and out.score[4, 4] == 0
    names = seg.table.names
    assert names[out.class_image[4, 12]] == "stable" and out.score[4, 12] == pytest.approx(1.0)
    assert names[out.class_image[4, 20]] == "obstacle"
    capped = ColorSegmenter(SegmentationConfig(backend="color", color=replace(cfg.color, rule_confidence=(0.4, 1.0))))
    out = capped.segment(np.concatenate([_grey(220), _grey(20)], axis=1))
    assert names[out.class_image[4, 4]] == "stable"
    assert out.class_image[4, 12] == UNKNOWN_CLASS  # "dark" never reaches min_confidence 0.5
    assert capped.confidence(_grey(20))[4, 4] == pytest.approx(0.4)
    with pytest.raises(ValueError, match="rule_confidence"):
        replace(cfg.color, rule_confidence=(1.0,))
    with pytest.raises(ValueError, match="margin_val"):
        replace(cfg.color, margin_val=0.0)
    with pytest.raises(ValueError, match="min_confidence"):
        replace(cfg.color, min_confidence=1.5)


def test_fast_confidence_matches_the_full_depth_table():
    # the per-winner tables (float16) against the full [H, W, R] depth evaluation, default rules
    # (two of them with texture ranges), on smooth colour ramps with noise that cross many boundaries
    seg = make_segmenter(SegmentationConfig(backend="color"))
    rng = np.random.default_rng(3)
    base = np.cumsum(rng.normal(0, 4, (120, 160, 3)), axis=1) + rng.integers(30, 220, (120, 1, 3))
    rgb = np.clip(base + rng.normal(0, 6, base.shape), 0, 255).astype(np.uint8)
    fast, ref = seg.confidence(rgb), seg.confidence_reference(rgb)
    assert 0.05 < np.mean(ref > 0) and np.mean((ref > 0) & (ref < 1)) > 0.05  # boundaries are crossed
    np.testing.assert_allclose(fast, ref, atol=1e-3)
    out = seg.segment(rgb)
    unsure = ref < SegmentationConfig().color.min_confidence - 1e-3  # (float16 tables: within 1e-3)
    assert (out.class_image[unsure] == UNKNOWN_CLASS).all() and np.isnan(out.cost_image[unsure]).all()
