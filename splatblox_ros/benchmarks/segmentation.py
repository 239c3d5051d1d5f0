"""Segmentation benchmarks (issue #4).

CLIPSeg: the full default ``CLIPSegConfig`` (rd64 architecture, ~150 M parameters), randomly
initialised (compute does not depend on the weights), at 352x352 on this machine's CPU threads.
The default config's vision encoder is a ViT-B/32; the published ``CIDAS/clipseg-rd64-refined``
uses ViT-B/16 patches (4x the tokens) and a deeper upsampler, timed as ``*_refined``. The
reference is the vision encoder alone (all 12 layers) on one image: the floor any method that
looks at the image at least once must pay. The paper's per-prompt batching runs that encoder
once per prompt; the backend runs it once per frame (cut after the deepest layer the decoder
reads) plus one batched decoder pass.

``*_refined_fast`` (issue #22): the shipped CPU runtime (``clipseg.runtime`` auto on the CPU,
:data:`~splatblox_ros.core.segmentation.config.AUTO_CPU_RUNTIME`) against the eager float32
transformers forward of the same model (same weights, same 352x352 input, same 14 prompts),
timed alternately in the same run (the harness: reference, then fast path, 11 rounds after 2
warm-up rounds, medians), on the same number of threads (torch's default and ONNX Runtime's
default are both one per core: 2 here). Each other ONNX runtime has one row of its own,
``*_refined_<runtime>`` (today ``*_refined_onnx``, the float32 graph), timed the same way; the
shipped runtime has no second row. The set-up first checks that the two agree
(``clipseg_runtime.agrees``) and fails the benchmark if not, so a faster but wrong runtime cannot
pass. The decoder is re-initialised prompt-sensitive (``testing.prompt_sensitive``) so that this
check means something; the compute is the same.

All CLIPSeg cases run the shipped runtime (``clipseg.runtime`` auto); their set-up includes the
one-off ONNX export (tens of seconds), which is not timed.

Colour backend: one 640x480 frame; reference: OpenCV's RGB -> HSV conversion of the same frame.
"""

from __future__ import annotations

import functools

import numpy as np

from splatblox_ros.benchmarks import benchmark
from splatblox_ros.core.segmentation.config import AUTO_CPU_RUNTIME, RUNTIMES

_SIZE = 352


def _frame(h: int, w: int) -> np.ndarray:
    """[h, w, 3] uint8 RGB with structure (smooth bands) and noise."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack([np.sin(xx / 23.0), np.cos(yy / 17.0), np.sin((xx + yy) / 31.0)], axis=-1)
    return np.clip(127 + 90 * base + rng.normal(0, 12, (h, w, 3)), 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=2)
def _vision_reference(refined: bool = False):
    """(run) the full 12-layer CLIPSeg vision encoder on one 352x352 image."""
    import torch
    from transformers.models.clipseg.modeling_clipseg import CLIPSegVisionModel

    from splatblox_ros.core.segmentation import testing

    torch.manual_seed(1)
    vision = CLIPSegVisionModel(testing.full_config(refined).vision_config).eval()
    px = torch.randn(1, 3, _SIZE, _SIZE)

    def run():
        with torch.inference_mode():
            return vision(pixel_values=px, output_hidden_states=True).hidden_states

    return run


def _segmenter(num_prompts: int, refined: bool = False, runtime: str = "auto", model=None):
    from splatblox_ros.core.segmentation import CostTable, PromptSet, SegmentationConfig, testing
    from splatblox_ros.core.segmentation.clipseg import ClipSegSegmenter

    cfg = SegmentationConfig()
    d = cfg.default
    prompts = d if num_prompts == len(d.prompts) else PromptSet(d.prompts[:num_prompts], d.classes[:num_prompts])
    cop = np.array([cfg.classes.index(c) for c in prompts.classes])
    model = model if model is not None else testing.random_model(testing.full_config(refined))
    return ClipSegSegmenter(
        model, testing.byte_level_tokenizer(), prompts, CostTable(cfg.classes), cop, input_size=_SIZE, runtime=runtime
    )


def _clipseg_case(num_prompts: int, refined: bool = False):
    seg = _segmenter(num_prompts, refined)
    rgb = _frame(_SIZE, _SIZE)
    return (lambda: seg.segment(rgb)), _vision_reference(refined)


_REF = "CLIPSeg vision encoder alone (12 layers), one 352x352 image, {}, random weights"


@benchmark(
    "segmentation.clipseg_1_prompt_352", reference=_REF.format("default CLIPSegConfig (ViT-B/32)"), repeats=7, warmup=1
)
def _clipseg_one():
    return _clipseg_case(1)


@benchmark(
    "segmentation.clipseg_14_prompts_352",
    reference=_REF.format("default CLIPSegConfig (ViT-B/32)"),
    target_ms=600.0,
    repeats=7,
    warmup=1,
)
def _clipseg_fourteen():
    return _clipseg_case(14)


@benchmark(
    "segmentation.clipseg_14_prompts_352_refined",
    reference=_REF.format("rd64-refined architecture (ViT-B/16)"),
    repeats=5,
    warmup=1,
)
def _clipseg_fourteen_refined():
    return _clipseg_case(14, refined=True)


def _fast_vs_eager(runtime: str, gate: bool):
    """(fast, eager) on one prompt-sensitive random rd64-refined model; the agreement on stderr,
    and a RuntimeError when ``gate`` and the runtime does not pass it."""
    import copy
    import sys

    from splatblox_ros.core.segmentation import clipseg_runtime as rt
    from splatblox_ros.core.segmentation import testing

    model = testing.prompt_sensitive(testing.random_model(testing.full_config(refined=True)))
    fast = _segmenter(14, runtime=runtime, model=copy.deepcopy(model))
    eager = _segmenter(14, runtime="eager", model=model)
    rgb = _frame(_SIZE, _SIZE)
    a, b, cop = fast.logits(rgb), eager.logits(rgb), fast._class_of_prompt.cpu()
    corr, same = rt.agreement(a, b, cop)
    print(f"[bench] clipseg {runtime} vs eager float32: lowest per-prompt logit correlation {corr:.5f}, "
          f"arg-max class agreement {100 * same:.2f} %", file=sys.stderr)  # fmt: skip
    if gate and not rt.agrees(a, b, cop):
        raise RuntimeError(f"runtime {runtime} disagrees with eager float32 (correlation {corr:.4f}, class {same:.4f})")
    return (lambda: fast.segment(rgb)), (lambda: eager.segment(rgb))


_REF_EAGER = "eager float32 transformers forward of the same rd64-refined model (ViT-B/16), 14 prompts, 352x352"
#: Rounds of the fast-path rows: the eager reference moves by ~20 % between runs of the same code
#: on this shared machine, so more alternating rounds than the other CLIPSeg rows.
_FAST_REPEATS, _FAST_WARMUP = 11, 2


@benchmark("segmentation.clipseg_14_prompts_352_refined_fast", reference=_REF_EAGER, repeats=_FAST_REPEATS,
           warmup=_FAST_WARMUP)  # fmt: skip
def _clipseg_fourteen_refined_fast():
    """The shipped CPU runtime (:data:`AUTO_CPU_RUNTIME`), gated by the agreement test."""
    return _fast_vs_eager(AUTO_CPU_RUNTIME, gate=True)


def _register_other_runtime(runtime: str) -> None:
    @benchmark(f"segmentation.clipseg_14_prompts_352_refined_{runtime}", reference=_REF_EAGER,
               repeats=_FAST_REPEATS, warmup=_FAST_WARMUP)  # fmt: skip
    def _clipseg_fourteen_refined_runtime():
        return _fast_vs_eager(runtime, gate=True)


for _runtime in RUNTIMES:  # one row per ONNX runtime that auto does not pick (that one is *_fast)
    if _runtime not in ("auto", "eager", AUTO_CPU_RUNTIME):
        _register_other_runtime(_runtime)


@benchmark(
    "segmentation.color_640x480",
    reference="cv2.cvtColor(RGB -> HSV, float32) of the same 640x480 frame",
    target_ms=20.0,
    repeats=30,
)
def _color():
    import cv2

    from splatblox_ros.core.segmentation import SegmentationConfig, make_segmenter

    seg = make_segmenter(SegmentationConfig(backend="color"))
    rgb = _frame(480, 640)
    f = rgb.astype(np.float32) / 255.0
    return (lambda: seg.segment(rgb)), (lambda: cv2.cvtColor(f, cv2.COLOR_RGB2HSV))
