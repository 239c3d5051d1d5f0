"""Both backends on real KITTI camera frames (1224x370 and 1242x375, RGB): sizes, types, NaN <-> 255.

There is no per-pixel ground truth for these images, so this checks that real, wide,
non-square frames pass through the whole path at their own resolution, not the quality of the
classes (the colour rules are tuned on the simulator, see docs/segmentation.md).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from splatblox_ros.core.segmentation import UNKNOWN_CLASS, CostTable, SegmentationConfig, make_segmenter, testing
from splatblox_ros.core.segmentation.clipseg import ClipSegSegmenter
from test.conftest import shared_data

pytestmark = pytest.mark.data


def _kitti_rgb(name: str) -> np.ndarray:
    bgr = cv2.imread(str(shared_data("kitti_object", "image_2", f"{name}.png")), cv2.IMREAD_COLOR)
    assert bgr is not None
    return bgr[:, :, ::-1]  # a negative-stride view: the backends must cope


def _check(out, rgb, num_classes):
    h, w = rgb.shape[:2]
    assert out.class_image.shape == (h, w) and out.class_image.dtype == np.uint8
    assert out.cost_image.shape == (h, w) and out.cost_image.dtype == np.float32
    unknown = out.class_image == UNKNOWN_CLASS
    np.testing.assert_array_equal(np.isnan(out.cost_image), unknown)
    assert np.all(out.class_image[~unknown] < num_classes)
    assert np.all((out.cost_image[~unknown] >= 0) & (out.cost_image[~unknown] <= 1))


@pytest.mark.parametrize("name", ["000000", "000001"])
def test_colour_backend_on_kitti(name):
    rgb = _kitti_rgb(name)
    seg = make_segmenter(SegmentationConfig(backend="color"))
    out = seg.segment(rgb)
    _check(out, rgb, 5)
    assert len(np.unique(out.class_image)) >= 3  # a real scene is not one colour


def test_tiny_clipseg_on_kitti():
    rgb = _kitti_rgb("000000")
    cfg = SegmentationConfig(backend="clipseg", min_score=0.5)
    cop = np.array([cfg.classes.index(c) for c in cfg.prompts.classes])
    model = testing.random_model(testing.tiny_config(image_size=64))
    seg = ClipSegSegmenter(model, testing.byte_level_tokenizer(), cfg.prompts, CostTable(cfg.classes), cop,
                           min_score=0.5, input_size=64)  # fmt: skip
    _check(seg.segment(rgb), rgb, 5)
    assert seg.encoder_calls == 1
