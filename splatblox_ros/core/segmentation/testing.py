"""Randomly initialised CLIPSeg models for tests and benchmarks (no weights can be downloaded here).

Compute does not depend on the weights, so a random full-size model times the real thing, and a
tiny one runs the real transformers code path in milliseconds. The tokenizer is CLIP's (byte-level
BPE with ``</w>`` word ends) over a vocabulary of single bytes and no merges: every prompt
tokenizes, into one token per character.
"""

from __future__ import annotations

from pathlib import Path

import torch


def byte_level_tokenizer():
    """A ``CLIPTokenizer`` with 514 tokens: ``<|startoftext|>`` 0, ``<|endoftext|>`` 1, then bytes."""
    from tokenizers.pre_tokenizers import ByteLevel  # noqa: PLC0415 - transformers / tokenizers only when a tiny model is built
    from transformers import CLIPTokenizer  # noqa: PLC0415 - transformers / tokenizers only when a tiny model is built

    chars = sorted(ByteLevel.alphabet())
    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    vocab.update({c: 2 + i for i, c in enumerate(chars)})
    vocab.update({c + "</w>": 2 + len(chars) + i for i, c in enumerate(chars)})
    return CLIPTokenizer(vocab=vocab, merges=[])


def _text_ids() -> dict:
    return {"vocab_size": 2 + 2 * 256, "bos_token_id": 0, "eos_token_id": 1, "pad_token_id": 1}


def tiny_config(image_size: int = 64, patch_size: int = 16, **overrides):
    """A few-layer ``CLIPSegConfig`` (hidden size 32) that builds and runs in tens of ms.

    ``overrides``: further ``CLIPSegConfig`` arguments (e.g. ``conditional_layer``)."""
    from transformers import CLIPSegConfig  # noqa: PLC0415 - transformers only when a tiny model is built

    return CLIPSegConfig(
        text_config=dict(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2,
                         max_position_embeddings=77, **_text_ids()),
        vision_config=dict(hidden_size=32, intermediate_size=64, num_hidden_layers=4, num_attention_heads=2,
                           image_size=image_size, patch_size=patch_size),
        projection_dim=16, reduce_dim=16, extract_layers=[0, 1, 2], decoder_num_attention_heads=2,
        decoder_intermediate_size=32, **overrides,
    )  # fmt: skip


def full_config(refined: bool = False):
    """The default ``CLIPSegConfig`` (rd64, ViT-B/32 vision encoder, ~150 M parameters) with our
    tokenizer's ids; ``refined``: the published ``CIDAS/clipseg-rd64-refined`` architecture
    instead (ViT-B/16 patches, i.e. 4x the tokens, and the complex transposed convolution)."""
    from transformers import CLIPSegConfig  # noqa: PLC0415 - transformers only when a tiny model is built

    cfg = (
        CLIPSegConfig(vision_config={"patch_size": 16}, use_complex_transposed_convolution=True)
        if refined
        else CLIPSegConfig()
    )
    for k, v in _text_ids().items():
        setattr(cfg.text_config, k, v)
    return cfg


def random_model(config, seed: int = 0):
    """``CLIPSegForImageSegmentation(config)`` with seeded random weights, in eval mode."""
    from transformers import CLIPSegForImageSegmentation  # noqa: PLC0415 - transformers only when a tiny model is built

    torch.manual_seed(seed)
    return CLIPSegForImageSegmentation(config).eval()


def prompt_sensitive(model, seed: int = 0):
    """``model`` with its decoder re-initialised LeCun-normal (weights ~ N(0, 1 / fan_in), FiLM
    scale bias 1), in place; returns it.

    transformers initialises the decoder's linear and convolution weights with std 1. Its logits
    then have a spread of several hundred and the prompt moves them by under 1 (the later
    ``reduces`` of the skip connections swamp the FiLM-conditioned path), so which prompt wins a
    pixel is decided by rounding. A trained CLIPSeg's logits are prompt-driven; with this
    initialisation the prompt accounts for about a quarter of the logits' spread, so an arg-max
    comparison of two runtimes measures the runtimes, not noise. The vision and text encoders keep
    transformers' initialisation."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.decoder.modules():
            if isinstance(m, torch.nn.Linear | torch.nn.Conv2d):
                fan_in = m.weight[0].numel()
            elif isinstance(m, torch.nn.ConvTranspose2d):  # each output pixel sees in_ch * (k / stride)^2 inputs
                fan_in = m.weight.shape[0] * m.weight[0, 0].numel() // (m.stride[0] * m.stride[1])
            else:
                continue
            m.weight.copy_(torch.randn(m.weight.shape, generator=g) / fan_in**0.5)
        model.decoder.film_mul.bias.fill_(1.0)
    return model


def processor(size: int = 352):
    """A ``CLIPSegProcessor`` (PIL image processor, ImageNet statistics) around :func:`byte_level_tokenizer`."""
    from transformers import CLIPSegProcessor  # noqa: PLC0415 - transformers only when a tiny model is built
    from transformers.models.vit import ViTImageProcessorPil  # noqa: PLC0415 - transformers only when a tiny model is built

    ip = ViTImageProcessorPil(
        size={"height": size, "width": size}, image_mean=[0.485, 0.456, 0.406], image_std=[0.229, 0.224, 0.225]
    )
    return CLIPSegProcessor(image_processor=ip, tokenizer=byte_level_tokenizer())


def save_model_folder(folder: str | Path, config=None, seed: int = 0) -> Path:
    """Save a random model (tiny by default) and its processor into ``folder``, as a hub download would."""
    folder = Path(folder)
    random_model(config if config is not None else tiny_config(), seed).save_pretrained(folder)
    processor().save_pretrained(folder)
    return folder
