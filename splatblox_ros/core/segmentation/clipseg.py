"""CLIPSeg backend: one vision-encoder pass per frame, the light decoder once per prompt.

HuggingFace's ``CLIPSegForImageSegmentation.forward`` takes one image per prompt, so N prompts
cost N passes of the ViT-B/16 encoder (the paper: 309 ms for 4 prompts, 479 ms for 14). The
decoder only needs the encoder's hidden states at ``config.extract_layers`` and the prompt's
text embedding, so this backend

1. computes the prompt text embeddings once, at start-up ([P, projection_dim]);
2. runs ``model.clip.vision_model`` once per frame, with the encoder cut after the deepest
   extracted layer (later layers only feed the pooled CLIP output, which segmentation never
   uses);
3. runs ``model.decoder`` on the P prompts as one batch -> logits [P, S, S]. The extracted hidden
   states go in once ([1, T, D]), not once per prompt: the decoder's linear reductions of them do
   not depend on the prompt, and its FiLM conditioning broadcasts the P text embeddings
   against them, so they are computed once instead of P times;
4. upsamples the logits bilinearly to the input resolution, takes the arg-max prompt per pixel
   and marks pixels whose best probability is below ``min_score`` as unknown (on the CPU in one
   pass over the [P, H, W] logits, :func:`_best_prompt_class`).

The result equals ``model(pixel_values=image repeated P times, conditional_embeddings=...)``
(the tests check it against the unmodified model).

Steps 2 and 3 run in the runtime ``clipseg.runtime`` names (``ClipSegConfig.resolved_runtime``):
``eager`` (the torch modules, any device), or on the CPU the graph exported to ONNX Runtime
(``onnx``: float32; ``onnx_int8``: the same graph with the ViT's attention projections and
deepest MLPs in int8), see ``clipseg_runtime.py``.
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from numba import njit

from splatblox_ros.core.checks import check_choice
from splatblox_ros.core.segmentation import clipseg_runtime
from splatblox_ros.core.segmentation.base import CostTable, Segmentation, check_rgb
from splatblox_ros.core.segmentation.clipseg_runtime import default_cache_dir
from splatblox_ros.core.segmentation.config import (
    RUNTIMES,
    UNKNOWN_CLASS,
    ClipSegConfig,
    PromptSet,
    SegmentationConfig,
    resolve_runtime,
)

#: How to get the weights, in every "model not found" message.
WEIGHTS_HINT = (
    "download them where a network is reachable, e.g. "
    "`huggingface-cli download CIDAS/clipseg-rd64-refined --local-dir {path}`, "
    "or run the weight-free colour backend with `-p backend:=color`"
)
#: ImageNet statistics, used when a model folder carries no image processor.
_DEFAULT_MEAN = (0.485, 0.456, 0.406)
_DEFAULT_STD = (0.229, 0.224, 0.225)


@njit(cache=True, nogil=True)
def _best_prompt_class_kernel(up, class_of_prompt, min_logit, class_image, best):
    """Per pixel of ``up`` [P, H, W] float32: the largest logit into ``best`` [H, W] float32 and its
    prompt's class (``class_of_prompt`` [P] uint8) into ``class_image`` [H, W] uint8, or
    UNKNOWN_CLASS when that logit is not >= ``min_logit`` (float32, so NaN is unknown). The same
    values as ``up.max(dim=0)``: the first of equal maxima, and a NaN wins (the first NaN)."""
    p_count, h, w = up.shape
    for i in range(h):
        for j in range(w):
            b = up[0, i, j]
            k = 0
            if b == b:
                for p in range(1, p_count):
                    v = up[p, i, j]
                    if v != v:
                        b = v
                        k = p
                        break
                    if v > b:
                        b = v
                        k = p
            best[i, j] = b
            class_image[i, j] = class_of_prompt[k] if b >= min_logit else UNKNOWN_CLASS


def _best_prompt_class(up: torch.Tensor, class_of_prompt: torch.Tensor, min_logit: float):
    """(class image [H, W] uint8, best logit [H, W] float32) of the upsampled logits ``up`` [P, H, W]:
    the arg-max prompt's class where its logit is >= ``min_logit``, else UNKNOWN_CLASS. On the CPU
    in float32 one pass of :func:`_best_prompt_class_kernel` (torch's ``up.max(dim=0)``, class
    gather and mask took 40-50 ms of CPU time per 14-prompt frame at 352x352 and 480x640, the
    kernel a few ms); elsewhere (CUDA) torch. ``class_of_prompt`` [P] int64, on ``up``'s device."""
    if up.device.type == "cpu" and up.dtype == torch.float32:
        _, h, w = up.shape
        class_image = np.empty((h, w), dtype=np.uint8)
        best = np.empty((h, w), dtype=np.float32)
        lut = class_of_prompt.to(torch.uint8).cpu().numpy()
        # float32 like torch's comparison of a float32 tensor with a Python float
        _best_prompt_class_kernel(up.contiguous().numpy(), lut, np.float32(min_logit), class_image, best)
        return class_image, torch.from_numpy(best)
    best, idx = up.max(dim=0)  # [H, W]
    cls = class_of_prompt[idx]
    cls = torch.where(best >= min_logit, cls, torch.full_like(cls, UNKNOWN_CLASS))
    return cls.to(torch.uint8).cpu().numpy(), best


def resolve_model_path(model_path: str) -> str:
    """The local folder (``~`` expanded) to load; FileNotFoundError naming the path otherwise.

    Weights are never downloaded at start-up (a robot has no network, and a node that blocks on a
    hub for minutes is worse than one that says what is missing): a hub-id-looking string such as
    ``CIDAS/clipseg-rd64-refined`` that is not a local folder is a clear error too.
    """
    expanded = os.path.expanduser(model_path)
    if os.path.isdir(expanded):
        if not os.path.isfile(os.path.join(expanded, "config.json")):
            raise FileNotFoundError(
                f"CLIPSeg model folder '{expanded}' holds no config.json: it is not a saved model; "
                + WEIGHTS_HINT.format(path=expanded)
            )
        return expanded
    looks_like_hub_id = model_path.count("/") == 1 and not model_path.startswith(("/", "~", "."))
    if looks_like_hub_id:
        raise FileNotFoundError(
            f"CLIPSeg model_path '{model_path}' is not a local folder (it looks like a hub id: weights are "
            f"loaded from a local folder only, never downloaded); "
            + WEIGHTS_HINT.format(path=f"~/.cache/splatblox_ros/{model_path.rsplit('/', 1)[1]}")
        )
    raise FileNotFoundError(f"CLIPSeg model folder '{expanded}' does not exist; " + WEIGHTS_HINT.format(path=expanded))


def load_clipseg(cfg: ClipSegConfig):
    """(model, processor) from ``cfg.model_path``; FileNotFoundError with the weights hint on failure."""
    from transformers import CLIPSegForImageSegmentation, CLIPSegProcessor  # noqa: PLC0415 - transformers only when a model loads

    path = resolve_model_path(cfg.model_path)
    try:
        model = CLIPSegForImageSegmentation.from_pretrained(path, local_files_only=True)
        processor = CLIPSegProcessor.from_pretrained(path, local_files_only=True)
    except OSError as exc:  # transformers raises OSError for missing files / unreachable hubs
        raise FileNotFoundError(
            f"could not load CLIPSeg from '{path}': {exc}; " + WEIGHTS_HINT.format(path=os.path.expanduser(path))
        ) from exc
    return model, processor


def clipseg_runtime_cache_dir(cfg: ClipSegConfig) -> Path:
    """Where the ONNX exports of ``cfg.model_path`` are cached (see ``clipseg_runtime.default_cache_dir``)."""

    path = os.path.expanduser(cfg.model_path)
    return default_cache_dir(path if os.path.isdir(path) else None)


def _resolve_runtime(runtime: str, device: torch.device, half: bool) -> str:
    """The runtime that runs: ``auto`` -> ``AUTO_CPU_RUNTIME`` on the CPU in float32 (``eager``
    without onnxruntime), else ``eager``; ValueError for an ONNX runtime on CUDA or in half."""

    check_choice("runtime", runtime, RUNTIMES)
    resolved = "eager" if runtime == "auto" and half else resolve_runtime(runtime, device.type)
    if resolved != "eager" and (device.type != "cpu" or half):
        raise ValueError(f"runtime '{runtime}' runs float32 on the CPU only; use runtime 'eager' for {device} / half")
    if resolved != "eager":
        why = clipseg_runtime.available()
        if why and runtime == "auto":
            warnings.warn(f"clipseg.runtime auto: {why}; running the eager torch model instead", stacklevel=3)
            return "eager"
        if why:
            raise ImportError(f"clipseg.runtime '{runtime}': {why}")
    return resolved


class ClipSegSegmenter:
    """The promptable backend.

    Build it with :meth:`from_config` (loads a folder) or directly from an in-memory model and
    tokenizer (tests, benchmarks). ``encoder_calls`` counts vision-encoder passes.
    """

    def __init__(
        self,
        model,
        tokenizer,
        prompts: PromptSet,
        table: CostTable,
        class_of_prompt: np.ndarray,
        min_score: float = 0.3,
        device: str = "cpu",
        half: bool = False,
        input_size: int = 352,
        image_mean: tuple[float, ...] = _DEFAULT_MEAN,
        image_std: tuple[float, ...] = _DEFAULT_STD,
        runtime: str = "auto",
        cache_dir: str | Path | None = None,
        num_threads: int = 0,
    ) -> None:
        """Args:
        model: a ``CLIPSegForImageSegmentation`` (it is cut and moved to ``device`` here).
        tokenizer: the model's CLIP tokenizer (called once, here).
        prompts: the prompt texts.
        table: class -> cost table.
        class_of_prompt: [P] int class id of each prompt.
        min_score: probability below which a pixel is unknown.
        input_size: [px] side of the square model input, a multiple of the patch size.
        image_mean, image_std: per-channel normalisation of [0, 1] RGB (the processor's).
        runtime: ``auto``, ``eager``, ``onnx`` or ``onnx_int8`` (``clipseg.runtime``); ``auto`` is
            ``onnx`` on the CPU and ``eager`` on CUDA. Without onnxruntime installed, ``auto``
            falls back to ``eager`` with a warning.
        cache_dir: where the ONNX runtimes keep their export (None: a temporary folder, export
            on every construction).
        num_threads: ONNX Runtime intra-op threads (0: its default, one per core).
        """
        patch = int(model.config.vision_config.patch_size)
        if input_size % patch:
            raise ValueError(f"input_size must be a multiple of the model's patch size {patch} px, got {input_size}")
        self.table = table
        self.prompts = prompts.prompts
        self.device = torch.device(device)
        self.dtype = torch.float16 if half else torch.float32
        self.input_size = int(input_size)
        self.min_logit = math.log(min_score / (1.0 - min_score)) if min_score > 0 else -math.inf
        self.encoder_calls = 0
        self.runtime = _resolve_runtime(runtime, self.device, half)

        model = model.eval().to(device=self.device, dtype=self.dtype)
        self._extract = [int(i) + 1 for i in model.config.extract_layers]  # hidden_states[0] = embeddings
        vision = model.clip.vision_model
        # Layers past the deepest extracted one only feed the pooled CLIP output: drop them.
        vision.encoder.layers = vision.encoder.layers[: max(self._extract)]
        self._vision = vision
        self._text_model = model.clip.text_model  # used here, at start-up, only
        self._decoder = model.decoder
        self._mean = torch.tensor(image_mean, dtype=torch.float32, device=self.device).view(1, 3, 1, 1)
        self._std = torch.tensor(image_std, dtype=torch.float32, device=self.device).view(1, 3, 1, 1)
        self._class_of_prompt = torch.as_tensor(np.asarray(class_of_prompt, dtype=np.int64), device=self.device)

        tokens = tokenizer(list(self.prompts), padding=True, return_tensors="pt")
        with torch.inference_mode():
            text = model.clip.get_text_features(
                input_ids=tokens["input_ids"].to(self.device), attention_mask=tokens["attention_mask"].to(self.device)
            )
        self.text_embeddings = text.pooler_output.to(self.dtype)  # [P, projection_dim]
        # numba's first call in a process takes ~1 s even from its cache: at start-up, not on the first frame
        _best_prompt_class(torch.zeros(len(self.prompts), 1, 1, device=self.device), self._class_of_prompt, 0.0)
        self._fast = None
        if self.runtime != "eager":
            self._fast = clipseg_runtime.build(
                vision, self._decoder, self._extract, self.input_size, self.runtime, cache_dir,
                int(model.config.projection_dim), num_threads,
            )  # fmt: skip
            # the torch copies of the per-frame modules are not used any more: free them
            self._vision = self._decoder = self._text_model = None

    @classmethod
    def from_config(cls, cfg: SegmentationConfig) -> ClipSegSegmenter:
        """Load the model folder named by ``cfg.clipseg.model_path`` and embed the active prompts."""
        c = cfg.clipseg
        if c.num_threads > 0:
            torch.set_num_threads(c.num_threads)
        if c.device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"clipseg.device is '{c.device}' but torch sees no CUDA device")
        model, processor = load_clipseg(c)
        ip = getattr(processor, "image_processor", None)
        mean = tuple(getattr(ip, "image_mean", None) or _DEFAULT_MEAN)
        std = tuple(getattr(ip, "image_std", None) or _DEFAULT_STD)
        table = CostTable(cfg.classes)
        prompts = cfg.prompts
        class_of_prompt = np.array([cfg.classes.index(name) for name in prompts.classes], dtype=np.int64)
        return cls(
            model, processor.tokenizer, prompts, table, class_of_prompt,
            min_score=cfg.min_score, device=c.device, half=c.half, input_size=c.input_size,
            image_mean=mean, image_std=std, runtime=c.runtime, num_threads=c.num_threads,
            cache_dir=clipseg_runtime_cache_dir(c) if c.resolved_runtime != "eager" else None,
        )  # fmt: skip

    def preprocess(self, rgb: np.ndarray) -> torch.Tensor:
        """[1, 3, S, S] normalised model input from [H, W, 3] uint8 RGB (bilinear, antialiased)."""
        x = torch.from_numpy(rgb).to(self.device).permute(2, 0, 1).unsqueeze(0).float()
        x = F.interpolate(
            x, size=(self.input_size, self.input_size), mode="bilinear", antialias=True, align_corners=False
        )
        return ((x / 255.0 - self._mean) / self._std).to(self.dtype)

    @torch.inference_mode()
    def logits(self, rgb: np.ndarray) -> torch.Tensor:
        """[P, S, S] float32 prompt logits at model resolution; one encoder pass for all prompts."""
        pixel_values = self.preprocess(check_rgb(rgb))
        self.encoder_calls += 1
        p = self.text_embeddings.shape[0]
        if self._fast is not None:
            return self._fast(pixel_values, self.text_embeddings)
        hidden = self._vision(pixel_values=pixel_values, output_hidden_states=True).hidden_states
        # [1, T, D] each, not expanded to P: the decoder's reduce() of them is the same for every
        # prompt, and its FiLM step broadcasts the prompt embeddings [P, ...] against [1, T, ...].
        activations = [hidden[i] for i in self._extract]
        return (
            self._decoder(activations, self.text_embeddings).logits.float().reshape(p, self.input_size, self.input_size)
        )

    @torch.inference_mode()
    def segment(self, rgb: np.ndarray) -> Segmentation:
        """Classes and costs at the input resolution ([H, W])."""
        rgb = check_rgb(rgb)
        h, w = rgb.shape[:2]
        logits = self.logits(rgb)  # [P, S, S]
        up = F.interpolate(logits.unsqueeze(0), size=(h, w), mode="bilinear", align_corners=False)[0]  # [P, H, W]
        class_image, best = _best_prompt_class(up, self._class_of_prompt, self.min_logit)  # [H, W] each
        score = torch.sigmoid(best).cpu().numpy().astype(np.float32)
        return self.table.result(class_image, score)
