"""Traversability segmentation: RGB frame -> per-pixel cost class and cost (ROS-free).

``make_segmenter(cfg)`` builds the backend ``cfg.backend`` names behind one interface
(:class:`Segmenter`): ``clipseg`` (CLIPSeg prompts, the paper's method) or ``color`` (weight-free
colour rules, a degraded mode). ``transformers`` is imported only when the clipseg backend is built.
"""

from __future__ import annotations

from splatblox_ros.core.checks import check_choice
from splatblox_ros.core.segmentation.base import CostTable, Segmentation, Segmenter, check_rgb, class_colors, overlay
from splatblox_ros.core.segmentation.config import (
    BACKENDS,
    DEFAULT_PROMPTS,
    FAST_PROMPTS,
    UNKNOWN_CLASS,
    UNKNOWN_NAME,
    ClipSegConfig,
    ColorConfig,
    CostClassConfig,
    DefaultPromptSet,
    FastPromptSet,
    PromptSet,
    SegmentationConfig,
)


def make_segmenter(cfg: SegmentationConfig) -> Segmenter:
    """The backend ``cfg.backend`` names, ready to segment.

    Raises FileNotFoundError (naming the folder and how to get the weights) when the clipseg
    model folder is missing, ValueError for a configuration the backend rejects.
    """
    check_choice("backend", cfg.backend, BACKENDS)
    if cfg.backend == "clipseg":
        from splatblox_ros.core.segmentation.clipseg import ClipSegSegmenter  # noqa: PLC0415 - each backend's dependencies (torch, transformers) load only when it is chosen

        return ClipSegSegmenter.from_config(cfg)
    from splatblox_ros.core.segmentation.color import ColorSegmenter  # noqa: PLC0415 - each backend's dependencies (cv2) load only when it is chosen

    return ColorSegmenter(cfg)


__all__ = [
    "DEFAULT_PROMPTS",
    "FAST_PROMPTS",
    "UNKNOWN_CLASS",
    "UNKNOWN_NAME",
    "ClipSegConfig",
    "ColorConfig",
    "CostClassConfig",
    "CostTable",
    "DefaultPromptSet",
    "FastPromptSet",
    "PromptSet",
    "Segmentation",
    "SegmentationConfig",
    "Segmenter",
    "check_rgb",
    "class_colors",
    "make_segmenter",
    "overlay",
]
