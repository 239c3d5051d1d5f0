"""The CLIPSeg backend on a tiny randomly initialised model: the real transformers code path."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from splatblox_ros.core.segmentation import (
    UNKNOWN_CLASS,
    ClipSegConfig,
    CostTable,
    SegmentationConfig,
    make_segmenter,
    testing,
)
from splatblox_ros.core.segmentation.clipseg import ClipSegSegmenter

SIZE = 64  # the tiny model's input side [px]


@pytest.fixture(scope="module")
def tokenizer():
    return testing.byte_level_tokenizer()


def _segmenter(tokenizer, prompt_set="default", min_score=0.3, seed=0, input_size=SIZE):
    cfg = SegmentationConfig(prompt_set=prompt_set, min_score=min_score)
    cop = np.array([cfg.classes.index(c) for c in cfg.prompts.classes])
    model = testing.random_model(testing.tiny_config(image_size=SIZE), seed=seed)
    seg = ClipSegSegmenter(
        model, tokenizer, cfg.prompts, CostTable(cfg.classes), cop, min_score=min_score, input_size=input_size,
        runtime="eager",
    )  # fmt: skip
    return seg, cfg


def _image(h, w, seed=1):
    rng = np.random.default_rng(seed)
    # smooth structure plus noise, so that logits vary across the frame
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack([np.sin(xx / 7.0), np.cos(yy / 5.0), np.sin((xx + yy) / 11.0)], axis=-1)
    img = 127 + 80 * base + rng.normal(0, 20, (h, w, 3))
    return np.clip(img, 0, 255).astype(np.uint8)


def _count_calls(module):
    calls = []
    handle = module.register_forward_hook(lambda *_: calls.append(1))
    return calls, handle


def test_one_encoder_pass_for_fourteen_prompts(tokenizer):
    seg, cfg = _segmenter(tokenizer)
    assert seg.text_embeddings.shape == (14, 16)
    vision_calls, h1 = _count_calls(seg._vision)
    text_calls, h2 = _count_calls(seg._text_model)
    decoder_calls, h3 = _count_calls(seg._decoder)
    try:
        for i in range(3):
            out = seg.segment(_image(48, 80, seed=i))
    finally:
        for h in (h1, h2, h3):
            h.remove()
    assert len(vision_calls) == 3, "the vision encoder must run once per frame, not once per prompt"
    assert len(text_calls) == 0, "prompt embeddings are computed at start-up only"
    assert len(decoder_calls) == 3, "the decoder runs once per frame on all prompts as one batch"
    assert seg.encoder_calls == 3
    assert out.class_image.shape == (48, 80) and out.class_image.dtype == np.uint8
    assert out.cost_image.shape == (48, 80) and out.cost_image.dtype == np.float32
    assert out.score.shape == (48, 80)


@pytest.mark.parametrize("input_size", [SIZE, 96])  # 96: the position embeddings get interpolated, as at 352 for rd64
def test_logits_equal_the_unmodified_model_batched_per_prompt(tokenizer, input_size):
    """The one-pass path (cut encoder, expanded hidden states) equals HF's forward with the image repeated."""
    seg, _ = _segmenter(tokenizer, input_size=input_size)
    reference = testing.random_model(testing.tiny_config(image_size=SIZE), seed=0)  # same weights, not cut
    rgb = _image(40, 72)
    px = seg.preprocess(rgb)
    with torch.no_grad():
        ref = reference(pixel_values=px.expand(14, -1, -1, -1), conditional_embeddings=seg.text_embeddings).logits
        # and the embeddings equal the model's own text path
        tok = tokenizer(list(seg.prompts), padding=True, return_tensors="pt")
        ref_text = reference.get_conditional_embeddings(
            batch_size=14, input_ids=tok["input_ids"], attention_mask=tok["attention_mask"]
        )
    assert len(seg._vision.encoder.layers) == 3 < len(reference.clip.vision_model.encoder.layers)
    torch.testing.assert_close(seg.text_embeddings, ref_text)
    assert ref.shape == (14, input_size, input_size)
    torch.testing.assert_close(seg.logits(rgb), ref, rtol=1e-5, atol=1e-5)


def test_logits_equal_hf_when_the_prompt_enters_a_deeper_decoder_layer(tokenizer):
    """conditional_layer = 1: the decoder's first layer runs before FiLM, still prompt-independent."""
    cfg = SegmentationConfig()
    cop = np.array([cfg.classes.index(c) for c in cfg.prompts.classes])
    conf = testing.tiny_config(image_size=SIZE, conditional_layer=1)
    seg = ClipSegSegmenter(
        testing.random_model(conf, seed=5), tokenizer, cfg.prompts, CostTable(cfg.classes), cop, input_size=SIZE,
        runtime="eager",
    )  # fmt: skip
    reference = testing.random_model(conf, seed=5)
    rgb = _image(30, 50)
    with torch.no_grad():
        ref = reference(
            pixel_values=seg.preprocess(rgb).expand(14, -1, -1, -1), conditional_embeddings=seg.text_embeddings
        ).logits
    torch.testing.assert_close(seg.logits(rgb), ref, rtol=1e-5, atol=1e-5)


def test_classes_costs_and_upsampling_follow_the_logits(tokenizer):
    """Per pixel: arg-max prompt of the bilinearly upsampled logits -> its class -> its cost."""
    seg, cfg = _segmenter(tokenizer, min_score=0.0)
    rgb = _image(37, 91)  # odd, non-square: the output still has the input's size
    out = seg.segment(rgb)
    logits = seg.logits(rgb)  # [P, S, S]
    up = F.interpolate(logits[None], size=(37, 91), mode="bilinear", align_corners=False)[0].numpy()
    prompt = up.argmax(axis=0)
    prompt_class = np.array([cfg.classes.index(c) for c in cfg.prompts.classes])
    np.testing.assert_array_equal(out.class_image, prompt_class[prompt])
    np.testing.assert_allclose(out.score, 1 / (1 + np.exp(-up.max(axis=0))), rtol=1e-5)
    np.testing.assert_array_equal(out.cost_image, np.asarray(cfg.classes.costs, np.float32)[prompt_class[prompt]])
    assert not np.isnan(out.cost_image).any()
    assert len(np.unique(prompt)) > 1, "a random model should still pick different prompts across the frame"


def test_no_prompt_fits_gives_nan_and_255(tokenizer):
    seg, _ = _segmenter(tokenizer, min_score=0.0)
    rgb = _image(30, 30)
    score = seg.segment(rgb).score
    threshold = float(np.median(score))  # half the pixels fall below it
    seg_t, _ = _segmenter(tokenizer, min_score=threshold)
    out = seg_t.segment(rgb)
    unknown = out.class_image == UNKNOWN_CLASS
    np.testing.assert_array_equal(unknown, out.score < threshold)
    assert 0 < unknown.sum() < unknown.size
    np.testing.assert_array_equal(np.isnan(out.cost_image), unknown)
    assert np.all((out.cost_image[~unknown] >= 0) & (out.cost_image[~unknown] <= 1))


def test_fast_set_has_four_prompts(tokenizer):
    seg, _ = _segmenter(tokenizer, prompt_set="fast")
    assert seg.prompts == ("concrete", "grass", "bush", "dirt")
    assert seg.logits(_image(20, 20)).shape == (4, SIZE, SIZE)


def test_bad_frames_raise_value_error(tokenizer):
    seg, _ = _segmenter(tokenizer)
    for bad in (np.zeros((0, 5, 3), np.uint8), np.zeros((5, 5), np.uint8), np.zeros((5, 5, 3), np.float32)):
        with pytest.raises(ValueError):
            seg.segment(bad)


def test_input_size_must_fit_the_patch(tokenizer):
    cfg = SegmentationConfig()
    cop = np.array([cfg.classes.index(c) for c in cfg.prompts.classes])
    model = testing.random_model(testing.tiny_config(image_size=SIZE))
    with pytest.raises(ValueError, match="input_size"):
        ClipSegSegmenter(model, tokenizer, cfg.prompts, CostTable(cfg.classes), cop, input_size=70)


def test_load_from_folder_through_the_config(tmp_path):
    folder = testing.save_model_folder(tmp_path / "clipseg-tiny", testing.tiny_config(image_size=SIZE), seed=3)
    cfg = SegmentationConfig(
        backend="clipseg", prompt_set="fast",
        clipseg=ClipSegConfig(model_path=str(folder), input_size=SIZE, runtime="eager"),
    )  # fmt: skip
    seg = make_segmenter(cfg)
    assert isinstance(seg, ClipSegSegmenter)
    out = seg.segment(_image(33, 50))
    assert out.class_image.shape == (33, 50)
    # the saved weights came back: the same as the in-memory model with that seed
    ref = testing.random_model(testing.tiny_config(image_size=SIZE), seed=3)
    w = ref.decoder.film_mul.weight
    torch.testing.assert_close(seg._decoder.film_mul.weight, w)


def test_missing_model_folder_fails_naming_path_and_how_to_get_weights(tmp_path):
    missing = tmp_path / "no-such-model"
    cfg = SegmentationConfig(backend="clipseg", clipseg=ClipSegConfig(model_path=str(missing)))
    with pytest.raises(FileNotFoundError) as err:
        make_segmenter(cfg)
    msg = str(err.value)
    assert str(missing) in msg and "huggingface-cli download CIDAS/clipseg-rd64-refined" in msg
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="config.json"):
        make_segmenter(dataclasses.replace(cfg, clipseg=ClipSegConfig(model_path=str(empty))))


def test_half_precision_path_matches_float32(tokenizer):
    """float16 plumbing (model, input, text embeddings, float32 logits out), run on the CPU as a
    stand-in for CUDA: the config allows half only on cuda, the segmenter itself is device-agnostic."""
    cfg = SegmentationConfig(min_score=0.0)
    cop = np.array([cfg.classes.index(c) for c in cfg.prompts.classes])
    args = (tokenizer, cfg.prompts, CostTable(cfg.classes), cop)
    s16 = ClipSegSegmenter(
        testing.random_model(testing.tiny_config(image_size=SIZE)), *args, half=True, input_size=SIZE
    )
    s32 = ClipSegSegmenter(
        testing.random_model(testing.tiny_config(image_size=SIZE)), *args, input_size=SIZE, runtime="eager"
    )
    assert s16.runtime == "eager"  # auto in half precision runs the torch model
    assert s16.text_embeddings.dtype == torch.float16
    rgb = _image(50, 70)
    a, b = s16.logits(rgb), s32.logits(rgb)
    assert a.dtype == torch.float32
    assert (a - b).abs().max() < 0.02 * b.abs().max()
    assert (s16.segment(rgb).class_image == s32.segment(rgb).class_image).mean() > 0.9


def _best_prompt_class_reference(up, class_of_prompt, min_logit):
    """``ClipSegSegmenter.segment``'s arg-max step before ``clipseg._best_prompt_class`` (torch)."""
    best, idx = up.max(dim=0)
    cls = class_of_prompt[idx]
    cls = torch.where(best >= min_logit, cls, torch.full_like(cls, UNKNOWN_CLASS))
    return cls.to(torch.uint8).numpy(), best


def _same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a.view(np.uint8), b.view(np.uint8))


@pytest.mark.parametrize("size", [(SIZE, SIZE), (37, 91), (480, 640)])
def test_best_prompt_class_equals_torch_on_model_logits(tokenizer, size):
    """The one-pass kernel against the torch code it replaced, on a random model's upsampled logits
    at three frame sizes and three thresholds: class image and best logit bit for bit."""
    from splatblox_ros.core.segmentation.clipseg import _best_prompt_class  # noqa: PLC0415 - private helper

    seg, _ = _segmenter(tokenizer, min_score=0.0)
    with torch.inference_mode():
        logits = seg.logits(_image(*size, seed=size[0]))
        up = F.interpolate(logits[None], size=size, mode="bilinear", align_corners=False)[0]
        median = float(up.max(dim=0).values.median())
        for min_logit in (-float("inf"), seg.min_logit, median):
            cls, best = _best_prompt_class(up, seg._class_of_prompt, min_logit)
            ref_cls, ref_best = _best_prompt_class_reference(up, seg._class_of_prompt, min_logit)
            assert _same_bits(cls, ref_cls) and _same_bits(best.numpy(), ref_best.numpy()), min_logit
        assert 0 < (cls == UNKNOWN_CLASS).sum() < cls.size  # the median threshold marks about half unknown


@pytest.mark.parametrize(
    "min_logit",
    [
        -0.8472978603872037,  # log(0.3 / 0.7), min_score 0.3: rounds up to its float32
        float(np.float32(-0.85)) + 1e-12,  # rounds down to its float32: a float64 comparison would differ
        -float("inf"),  # min_score 0
        0.0,
    ],
)
def test_best_prompt_class_equals_torch_on_ties_nans_zeros_and_the_threshold(min_logit):
    """Random logits with what the comparisons must get right: equal maxima (the first wins), NaN
    (it wins, the first one), -0.0 against +0.0, infinities, and logits at the float32 threshold
    and one ulp either side of it (torch compares a float32 tensor with a float in float32)."""
    from splatblox_ros.core.segmentation.clipseg import _best_prompt_class  # noqa: PLC0415 - private helper

    rng = np.random.default_rng(5)
    p, h, w = 14, 61, 77
    t = np.float32(min_logit) if np.isfinite(min_logit) else np.float32(-0.85)
    up = rng.normal(0.0, 1.0, (p, h, w)).astype(np.float32)
    coarse = np.round(up * 2) / 2  # many equal maxima
    up[:, :20] = coarse[:, :20]
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, t, np.nextafter(t, np.float32(1)),
                         np.nextafter(t, np.float32(-1))], dtype=np.float32)  # fmt: skip
    pick = rng.random((p, h, w)) < 0.05
    up[pick] = rng.choice(specials, pick.sum())
    up[:, 30, :8] = specials[:, None].T  # one pixel per special value, the same in every prompt
    up[:, 31, :] = -20.0  # a row of pixels whose best logit is at or next to the threshold
    up[rng.integers(0, p, w), 31, np.arange(w)] = rng.choice(specials[5:], w)
    up[:, 32, :] = np.where(rng.random((p, w)) < 0.5, np.float32(0.0), np.float32(-0.0))
    cop = torch.as_tensor(rng.integers(0, 5, p), dtype=torch.int64)
    x = torch.from_numpy(up)
    cls, best = _best_prompt_class(x, cop, min_logit)
    ref_cls, ref_best = _best_prompt_class_reference(x, cop, min_logit)
    assert _same_bits(cls, ref_cls) and _same_bits(best.numpy(), ref_best.numpy())
