"""The fast CLIPSeg runtimes (ONNX Runtime float32 and int8) against the eager float32 model.

Agreement (the acceptance of issue #22): per-prompt logits of a fast runtime against the eager
float32 transformers model on the same frame, Pearson correlation >= 0.99 for every prompt and the
arg-max prompt's cost class equal on >= 98 % of the pixels. On random weights (a ViT-B/16-wide
model, see :func:`_agreement_model`) always; on real weights when ``SPLATBLOX_CLIPSEG_MODEL``
names a local folder of ``CIDAS/clipseg-rd64-refined``. A deliberately broken export must fail it.
"""

from __future__ import annotations

import copy
import dataclasses
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from splatblox_ros.benchmarks import data_root
from splatblox_ros.core.segmentation import ClipSegConfig, CostTable, SegmentationConfig, make_segmenter, testing
from splatblox_ros.core.segmentation import clipseg_runtime as rt
from splatblox_ros.core.segmentation.clipseg import ClipSegSegmenter, load_clipseg
from splatblox_ros.core.segmentation.config import AUTO_CPU_RUNTIME, RUNTIMES

pytestmark = pytest.mark.skipif(rt.available() is not None, reason=str(rt.available()))

#: The real-weights folder the agreement test also runs on (the demo reads the same variable).
WEIGHTS_ENV = "SPLATBLOX_CLIPSEG_MODEL"
TINY = 64  # the tiny model's input side [px]


def _frame(h: int, w: int, seed: int = 1) -> np.ndarray:
    """[h, w, 3] uint8: smooth structure plus noise (the model sees something other than noise)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack([np.sin(xx / 23.0), np.cos(yy / 17.0), np.sin((xx + yy) / 31.0)], axis=-1)
    return np.clip(127 + 90 * base + rng.normal(0, 12, (h, w, 3)), 0, 255).astype(np.uint8)


def _kitti_frame() -> np.ndarray | None:
    """A real camera frame (KITTI object 000000) from the shared data, if it is there."""

    bgr = cv2.imread(str(data_root() / "kitti_object" / "image_2" / "000000.png"), cv2.IMREAD_COLOR)
    return None if bgr is None else bgr[:, :, ::-1].copy()


def _build(model, runtime, input_size, prompts=None, cache_dir=None):
    cfg = SegmentationConfig(min_score=0.0)
    prompts = prompts or cfg.prompts
    cop = np.array([cfg.classes.index(c) for c in prompts.classes])
    seg = ClipSegSegmenter(
        model, testing.byte_level_tokenizer(), prompts, CostTable(cfg.classes), cop,
        input_size=input_size, runtime=runtime, cache_dir=cache_dir,
    )  # fmt: skip
    return seg, cop


def _agreement_model(seed: int = 0):
    """ViT-B/16 width and heads (768, 12, MLP 3072) and the rd64 decoder (64 wide, MLP 2048, the
    refined transposed convolution) at 352 px: the quantised matrices have the published model's
    shapes. Three vision layers (extract 0, 1, 2) instead of 12 keep the export short. The decoder
    is re-initialised so that the prompt drives the logits (``testing.prompt_sensitive``)."""
    from transformers import CLIPSegConfig  # noqa: PLC0415 - transformers only for this test

    cfg = testing.full_config(refined=True)
    cfg = CLIPSegConfig(
        text_config=dict(cfg.text_config.to_dict(), num_hidden_layers=2),
        vision_config=dict(cfg.vision_config.to_dict(), num_hidden_layers=3),
        extract_layers=[0, 1, 2], use_complex_transposed_convolution=True,
    )  # fmt: skip
    return testing.prompt_sensitive(testing.random_model(cfg, seed=seed), seed=seed)


@pytest.fixture(scope="module")
def eager_and_fast(tmp_path_factory):
    """(eager, {onnx, onnx_int8} segmenters) of one random ViT-B/16-wide model, and the class of each prompt."""
    model = _agreement_model()
    cache = tmp_path_factory.mktemp("clipseg-runtime")
    eager, cop = _build(copy.deepcopy(model), "eager", 352)
    fast = {r: _build(copy.deepcopy(model), r, 352, cache_dir=cache)[0] for r in ("onnx", "onnx_int8")}
    return eager, fast, cop


@pytest.mark.slow
def test_default_cpu_runtime_agrees_with_eager_float32_on_random_weights(eager_and_fast):
    eager, fast, cop = eager_and_fast
    assert AUTO_CPU_RUNTIME in rt.ONNX_RUNTIMES  # both pass the agreement test (onnx_int8: below)
    rgb = _frame(375, 1242, 1)  # a KITTI-sized frame
    ref, out = eager.logits(rgb), fast["onnx"].logits(rgb)
    assert out.shape == ref.shape == (14, 352, 352) and out.dtype == torch.float32
    corr, same = rt.agreement(out, ref, cop)
    assert corr >= rt.MIN_CORRELATION and same >= rt.MIN_CLASS_AGREEMENT, (corr, same)
    # the model is prompt-driven (else the arg-max comparison would measure nothing)
    assert len(np.unique(cop[ref.argmax(0).numpy()])) == 5
    # float32 all the way: the same numbers up to summation order
    torch.testing.assert_close(out, ref, rtol=1e-3, atol=1e-3 * float(ref.abs().max()))
    # and the full segmentation (upsampling, classes, costs) follows
    a, b = fast["onnx"].segment(rgb), eager.segment(rgb)
    assert (a.class_image == b.class_image).mean() >= rt.MIN_CLASS_AGREEMENT


@pytest.mark.slow
def test_int8_runtime_agrees_with_eager_float32_on_random_weights(eager_and_fast):
    """``onnx_int8`` (int8 only where the measured sensitivity is low, ``clipseg_runtime._int8_nodes``)
    passes the same bar as ``onnx`` on the fixture's model; more seeds below."""
    eager, fast, cop = eager_and_fast
    rgb = _frame(375, 1242, 1)
    corr, same = rt.agreement(fast["onnx_int8"].logits(rgb), eager.logits(rgb), cop)
    print(f"onnx_int8 on random weights: lowest per-prompt correlation {corr:.5f}, class agreement {same:.4f}")
    assert corr >= rt.MIN_CORRELATION and same >= rt.MIN_CLASS_AGREEMENT, (corr, same)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_int8_runtime_agrees_at_other_seeds_and_frames(seed, tmp_path):
    """Not one lucky model: other random models (weights and prompt-sensitive decoder) and frames."""
    model = _agreement_model(seed)
    eager, cop = _build(copy.deepcopy(model), "eager", 352)
    int8, _ = _build(copy.deepcopy(model), "onnx_int8", 352, cache_dir=tmp_path)
    for rgb in (_frame(375, 1242, seed), _frame(480, 640, 10 + seed)):
        corr, same = rt.agreement(int8.logits(rgb), eager.logits(rgb), cop)
        print(f"onnx_int8, seed {seed}: lowest per-prompt correlation {corr:.5f}, class agreement {same:.4f}")
        assert corr >= rt.MIN_CORRELATION and same >= rt.MIN_CLASS_AGREEMENT, (seed, corr, same)


def test_int8_quantises_the_attention_projections_and_the_deepest_mlps():
    """Which MatMuls of the fused export ``onnx_int8`` quantises, for the 10 layers rd64-refined runs."""
    names = [f"/vision/encoder/layers.{i}/{k}/MatMul" for i in range(9)
             for k in ("self_attn/q_proj", "self_attn/k_proj", "self_attn/v_proj", "self_attn/out_proj", "mlp/fc1", "mlp/fc2")]  # fmt: skip
    last = ["/self_attn/q_proj/MatMul", "/self_attn/k_proj/MatMul", "/self_attn/v_proj/MatMul",
            "/self_attn/out_proj/MatMul", "/fc1/MatMul"]  # fmt: skip
    decoder = ["/MatMul", "/MatMul_1", "/layers.0/self_attn/q_proj/Gemm"]  # the folded reduction, the decoder
    picked = rt._int8_nodes(names + last + decoder, 10)
    assert len(picked) == 9 * 4 + 4 + 4 + 1
    assert set(last) <= set(picked) and not set(decoder) & set(picked)
    assert {n for n in picked if "mlp" in n} == {
        f"/vision/encoder/layers.{i}/mlp/{f}/MatMul" for i in (7, 8) for f in ("fc1", "fc2")
    }


@pytest.mark.slow
@pytest.mark.parametrize(
    "node, scale",
    [
        ("/vision/encoder/layers.1/mlp/fc2/MatMul", 0.3),
        ("/film_add/Gemm", 0.1),
    ],
)
def test_a_broken_export_fails_the_agreement_test(eager_and_fast, tmp_path, node, scale):
    """The default runtime's exported graph with one weight matrix perturbed (Gaussian noise of
    ``scale`` times that matrix's spread: in one ViT layer's MLP output projection, or in the
    decoder's FiLM shift) fails the criteria the unbroken graph passes."""
    import onnx  # noqa: PLC0415 - optional onnx only for this test
    from onnx import numpy_helper  # noqa: PLC0415 - optional onnx only for this test

    eager, fast, cop = eager_and_fast
    graph = onnx.load(str(fast["onnx"]._fast.path))
    init = {i.name: i for i in graph.graph.initializer}
    (target,) = [n for n in graph.graph.node if n.name.endswith(node)]
    w = numpy_helper.to_array(init[target.input[1]])
    noise = np.random.default_rng(7).normal(0.0, scale * w.std(), w.shape).astype(np.float32)
    init[target.input[1]].CopyFrom(numpy_helper.from_array(w + noise, target.input[1]))
    onnx.save(graph, str(tmp_path / "broken.onnx"))
    broken = rt.OnnxFrameRunner(tmp_path / "broken.onnx")
    rgb = _frame(375, 1242, 1)
    ref = eager.logits(rgb)
    px, text = fast["onnx"].preprocess(rgb), fast["onnx"].text_embeddings
    assert rt.agrees(fast["onnx"]._fast(px, text), ref, cop)  # the unbroken graph passes on this frame
    out = broken(px, text)
    corr, same = rt.agreement(out, ref, cop)
    assert not rt.agrees(out, ref, cop), (node, scale, corr, same)


@pytest.mark.skipif(not os.environ.get(WEIGHTS_ENV), reason=f"${WEIGHTS_ENV} names no real CLIPSeg weights folder")
@pytest.mark.parametrize("runtime", ["onnx", "onnx_int8"])
def test_fast_runtime_agrees_with_eager_float32_on_real_weights(runtime, tmp_path):
    folder = os.path.expanduser(os.environ[WEIGHTS_ENV])
    cfg = SegmentationConfig(backend="clipseg", min_score=0.0)
    eager = make_segmenter(dataclasses.replace(cfg, clipseg=ClipSegConfig(model_path=folder, runtime="eager")))

    model, processor = load_clipseg(ClipSegConfig(model_path=folder))
    cop = np.array([cfg.classes.index(c) for c in cfg.prompts.classes])
    fast = ClipSegSegmenter(
        model, processor.tokenizer, cfg.prompts, CostTable(cfg.classes), cop, runtime=runtime, cache_dir=tmp_path,
        image_mean=tuple(processor.image_processor.image_mean), image_std=tuple(processor.image_processor.image_std),
    )  # fmt: skip
    frames = [f for f in (_kitti_frame(), _frame(375, 1242)) if f is not None]
    for rgb in frames:
        corr, same = rt.agreement(fast.logits(rgb), eager.logits(rgb), cop)
        print(f"{runtime} on real weights: lowest per-prompt correlation {corr:.5f}, class agreement {same:.4f}")
        assert corr >= rt.MIN_CORRELATION and same >= rt.MIN_CLASS_AGREEMENT, (corr, same)


def test_runtime_parameter_values_and_what_auto_runs():
    assert RUNTIMES == ("auto", "eager", "onnx", "onnx_int8")
    assert ClipSegConfig().runtime == "auto"
    assert ClipSegConfig().resolved_runtime == AUTO_CPU_RUNTIME in rt.ONNX_RUNTIMES
    assert ClipSegConfig(device="cuda").resolved_runtime == "eager"
    assert ClipSegConfig(device="cuda:1", half=True).resolved_runtime == "eager"
    with pytest.raises(ValueError, match="runtime must be one of"):
        ClipSegConfig(runtime="tensorrt")
    for r in ("onnx", "onnx_int8"):
        with pytest.raises(ValueError, match=f"runtime '{r}' runs on the CPU only"):
            ClipSegConfig(device="cuda", runtime=r)


def test_export_is_cached_next_to_the_weights_and_redone_when_they_change(tmp_path, monkeypatch):
    folder = testing.save_model_folder(tmp_path / "clipseg-tiny", testing.tiny_config(image_size=TINY), seed=3)
    cfg = SegmentationConfig(
        backend="clipseg", prompt_set="fast",
        clipseg=ClipSegConfig(model_path=str(folder), input_size=TINY, runtime="onnx_int8"),
    )  # fmt: skip
    seg = make_segmenter(cfg)
    assert seg.runtime == "onnx_int8" and seg._vision is None  # the torch per-frame modules are gone
    cache = folder / ".splatblox_runtime"
    files = sorted(cache.glob("onnx_int8-*.onnx"))
    assert len(files) == 1 and seg._fast.path == files[0]
    rgb = _frame(33, 50)
    first = seg.logits(rgb)

    # second start-up: the cached graph is used, nothing is exported
    exports = []
    real_export = rt._export_fp32
    monkeypatch.setattr(rt, "_export_fp32", lambda *a: (exports.append(1), real_export(*a))[1])
    again = make_segmenter(cfg)
    assert exports == [] and again._fast.path == files[0]
    torch.testing.assert_close(again.logits(rgb), first)

    # changed weights (same file names, same sizes): re-exported, the stale graph removed
    testing.save_model_folder(folder, testing.tiny_config(image_size=TINY), seed=4)
    changed = make_segmenter(cfg)
    assert exports == [1]
    new_files = sorted(cache.glob("onnx_int8-*.onnx"))
    assert len(new_files) == 1 and new_files[0] != files[0] and changed._fast.path == new_files[0]
    eager = make_segmenter(dataclasses.replace(cfg, clipseg=dataclasses.replace(cfg.clipseg, runtime="eager")))
    ref = eager.logits(rgb)
    assert rt.agreement(changed.logits(rgb), ref, np.zeros(4, int))[0] > 0.99
    assert not torch.allclose(first, ref, rtol=0.05, atol=0.05 * float(ref.abs().max()))


def test_read_only_weights_folder_caches_under_the_home_cache(tmp_path, monkeypatch):
    folder = testing.save_model_folder(tmp_path / "ro", testing.tiny_config(image_size=TINY))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setattr(os, "access", lambda p, mode: Path(p) != folder and os.path.exists(p))
    assert rt.default_cache_dir(str(folder)) == tmp_path / "home" / ".cache" / "splatblox_ros" / "clipseg_runtime"
    assert rt.default_cache_dir(None) == tmp_path / "home" / ".cache" / "splatblox_ros" / "clipseg_runtime"


def test_tiny_model_fast_runtimes_match_eager_and_prompts_change_without_export(tmp_path):
    model = testing.prompt_sensitive(testing.random_model(testing.tiny_config(image_size=TINY), seed=2), seed=2)
    eager, cop = _build(copy.deepcopy(model), "eager", TINY)
    onnx, _ = _build(copy.deepcopy(model), "onnx", TINY, cache_dir=tmp_path)
    rgb = _frame(48, 80)
    torch.testing.assert_close(onnx.logits(rgb), eager.logits(rgb), rtol=1e-4, atol=1e-4)
    # another prompt set (4 prompts): the text embeddings are a graph input, the same export serves
    fast_set = SegmentationConfig().fast
    onnx4, _ = _build(copy.deepcopy(model), "onnx", TINY, prompts=fast_set, cache_dir=tmp_path)
    eager4, _ = _build(copy.deepcopy(model), "eager", TINY, prompts=fast_set)
    assert onnx4._fast.path == onnx._fast.path
    torch.testing.assert_close(onnx4.logits(rgb), eager4.logits(rgb), rtol=1e-4, atol=1e-4)
    assert onnx4.logits(rgb).shape == (4, TINY, TINY)


@pytest.mark.parametrize(
    "module",
    [
        torch.nn.Sequential(
            torch.nn.Conv2d(8, 8, 3, padding=1),
            torch.nn.ReLU(),
            torch.nn.ConvTranspose2d(8, 4, 4, stride=4),
            torch.nn.ReLU(),
            torch.nn.ConvTranspose2d(4, 1, 4, stride=4),
        ),  # the rd64-refined upsampler's layout
        torch.nn.ConvTranspose2d(8, 1, 16, stride=16),  # rd64's
        torch.nn.ConvTranspose2d(8, 3, (4, 2), stride=(4, 2)),
        torch.nn.ConvTranspose2d(8, 1, 8, stride=4),  # overlapping blocks: not block-wise, runs as it is
    ],
)
def test_export_upsampler_as_gemms_equals_the_modules(module):
    """The export's upsampler (transposed convolutions with stride = kernel as per-pixel GEMMs)
    gives the modules' output on random inputs (float32; same products, summation order may differ)."""
    torch.manual_seed(0)
    x = torch.randn(3, 8, 5, 7)
    plan = rt._upsample_blocks(module)
    assert (plan is None) == (
        module.stride != module.kernel_size if isinstance(module, torch.nn.ConvTranspose2d) else False
    )
    with torch.no_grad():
        ref, out = module(x), rt._upsample(module, plan, x)
    assert out.shape == ref.shape
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-6)


def test_onnx_runtimes_refuse_cuda_and_half():
    model = testing.random_model(testing.tiny_config(image_size=TINY))
    for kw in ({"device": "cuda"}, {"half": True}):
        with pytest.raises(ValueError, match="CPU only"):
            cfg = SegmentationConfig()
            ClipSegSegmenter(
                model, testing.byte_level_tokenizer(), cfg.prompts, CostTable(cfg.classes), np.zeros(14, int),
                input_size=TINY, runtime="onnx_int8", **kw,
            )  # fmt: skip
