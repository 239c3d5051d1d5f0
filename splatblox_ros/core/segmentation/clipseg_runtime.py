"""Fast CPU runtimes for the CLIPSeg backend: the per-frame graph exported to ONNX Runtime.

The per-frame work of :class:`~splatblox_ros.core.segmentation.clipseg.ClipSegSegmenter` (the
vision encoder cut after its deepest extracted layer, then the decoder on all prompts as one
batch) is one function ``(pixel_values [1, 3, S, S], text [P, projection_dim]) -> logits
[P, S, S]``. This module exports that function from the loaded transformers model with
``torch.onnx.export`` and runs it with ONNX Runtime's CPU provider:

- ``onnx``: the exported float32 graph (:func:`_fused_logits`). The export writes every attention
  block as ORT's fused ``com.microsoft.MultiHeadAttention`` (one kernel for scores, softmax and
  the weighted sum) and the decoder's linear layers on [P * T, C] rows, so that ORT fuses their
  bias adds and ReLU into the GEMM (``FusedGemm``); the decoder MLP runs on blocks of
  :data:`MLP_TOKENS` tokens (its 2048-wide intermediate stays in the cache); the deepest
  extracted layer's MLP output projection is folded into the decoder's first reduction; the
  upsampler's transposed convolutions (stride = kernel) run as GEMMs. ORT itself fuses
  LayerNorm, GELU and the vision encoder's bias adds;
- ``onnx_int8``: that float32 graph with the weight matrices of the ViT's attention projections
  (q, k, v, out; every layer) and of its MLPs in the deepest 30 % of the layers run quantised to
  int8 (one scale per matrix; activations quantised per tensor at run time, ORT
  ``quantize_dynamic``), see :func:`_int8_nodes`: those are the matrices whose rounding moves the
  arg-max class least. The other MLPs, the decoder (prompt-conditioned, 64 wide), attention
  products, softmax, norms and convolutions stay float32. Int8 in every ViT linear layer (the
  recipe before ``EXPORT_VERSION`` 3) changed the class of about 4 % of the pixels on random
  weights; per-channel scales and 7-bit ranges (``reduce_range``) agreed less (AVX2's
  ``vpmaddubsw`` saturates more with per-channel scales).

The text embeddings are a graph input: they are computed once at start-up by the torch text model
and never re-run per frame, and a change of prompts needs no new export.

Exports are cached as ``<runtime>-<fingerprint>.onnx`` in a cache folder (next to the weights
folder when it is writable). The fingerprint is a SHA-256 of the exported modules' weights and
buffers (bytes, names, shapes), the input size, the runtime, the quantisation settings and the
torch / transformers / onnxruntime versions, so changed weights (or a changed export recipe)
never reuse a stale graph; older exports of the same runtime in that folder are removed. Nothing
is downloaded.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import re
import tempfile
import types
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from splatblox_ros.core.checks import check_choice

#: Bump when the export or quantisation recipe changes: old cached graphs are then re-exported.
EXPORT_VERSION = 3
#: Tokens per block of the decoder MLP in the ``onnx`` export (:func:`_export_mlp`).
MLP_TOKENS = 6
ONNX_OPSET = 17
#: The ONNX runtimes (``clipseg.runtime`` values that use this module).
ONNX_RUNTIMES = ("onnx", "onnx_int8")
#: ``quantize_dynamic`` settings of ``onnx_int8`` (part of the fingerprint): which MatMuls of the
#: fused export are int8 (:func:`_int8_nodes`): the vision encoder's attention projections (q, k,
#: v, out) in every layer, and its MLPs (fc1, fc2) in the layers from ``mlp_from`` x the layers
#: run (rounded) on; the other MLPs, the decoder and everything else stay float32.
INT8_SETTINGS = {
    "weight_type": "QInt8", "per_channel": False, "reduce_range": False, "op_types": ["MatMul"],
    "attention": True, "mlp_from": 0.7,
}  # fmt: skip


#: The agreement a fast runtime must reach against the eager float32 model (per-prompt logits).
MIN_CORRELATION = 0.99
MIN_CLASS_AGREEMENT = 0.98


def agreement(fast: torch.Tensor, eager: torch.Tensor, class_of_prompt) -> tuple[float, float]:
    """(lowest per-prompt Pearson correlation of the logits, share of pixels whose arg-max prompt
    has the same cost class) of ``fast`` against ``eager``, both [P, S, S]."""
    a = fast.detach().double().flatten(1)
    b = eager.detach().double().flatten(1)
    a = a - a.mean(dim=1, keepdim=True)
    b = b - b.mean(dim=1, keepdim=True)
    corr = (a * b).sum(1) / (a.norm(dim=1) * b.norm(dim=1)).clamp_min(1e-300)
    cop = torch.as_tensor(np.asarray(class_of_prompt), dtype=torch.long)
    same = cop[fast.argmax(dim=0)] == cop[eager.argmax(dim=0)]
    return float(corr.min()), float(same.double().mean())


def agrees(fast: torch.Tensor, eager: torch.Tensor, class_of_prompt) -> bool:
    """Whether ``fast`` passes the agreement test (:data:`MIN_CORRELATION`, :data:`MIN_CLASS_AGREEMENT`)."""
    corr, same = agreement(fast, eager, class_of_prompt)
    return corr >= MIN_CORRELATION and same >= MIN_CLASS_AGREEMENT


class _FrameGraph(torch.nn.Module):
    """``(pixel_values, text) -> logits [P, S, S]``: the cut vision encoder, then the decoder, as
    :func:`_fused_logits` (traced inside :func:`_export_forwards` by :func:`_export_fp32`)."""

    def __init__(self, vision, decoder, extract: list[int], input_size: int) -> None:
        super().__init__()
        self.vision = vision
        self.decoder = decoder
        self.extract = list(extract)
        self.input_size = int(input_size)
        self.constants: dict | None = None  # _export_constants, set while exporting

    def forward(self, pixel_values: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        logits = _fused_logits(self.vision, self.decoder, self.extract, self.constants, pixel_values, text)
        return logits.reshape(-1, self.input_size, self.input_size)


def _fused_logits(vision, decoder, extract: list[int], constants: dict, pixel_values, text) -> torch.Tensor:
    """The same function as transformers' vision encoder and ``CLIPSegDecoder.forward``, written for
    the export (the attention and MLP forwards are :func:`_export_forwards`'s):

    - the deepest extracted layer's output feeds only the decoder's first reduction (a linear map
      to ``reduce_dim``), so that layer's MLP output projection is folded into it: ``reduces[0](h +
      fc2(a)) = reduces[0](h) + (W_r W_fc2) a + W_r b_fc2``, a [intermediate, reduce_dim] matrix
      (64 wide) instead of [intermediate, hidden] (768) (the product in float64, then float32);
    - the FiLM conditioning on [P, T, C] directly (transformers permutes to [T, P, C] and back);
    - the upsampler as :func:`_upsample`.

    ``constants`` (:func:`_export_constants`) holds the matrices derived from the weights, computed
    before tracing so that they enter the graph as constants.
    """
    layers = vision.encoder.layers
    fold = "fold" in constants
    if fold:
        last = layers[-1]
        vision.encoder.layers = layers[:-1]
        try:
            hidden = vision(pixel_values=pixel_values, output_hidden_states=True).hidden_states
        finally:
            vision.encoder.layers = layers
        h = hidden[-1]
        h = h + last.self_attn(hidden_states=last.layer_norm1(h))[0]
        a = last.mlp.activation_fn(last.mlp.fc1(last.layer_norm2(h)))
        w, b = constants["fold"]
        activations = [hidden[i] for i in extract[:-1]] + [F.linear(h, decoder.reduces[0].weight) + F.linear(a, w, b)]
    else:
        hidden = vision(pixel_values=pixel_values, output_hidden_states=True).hidden_states
        activations = [hidden[i] for i in extract]

    out = None
    for i, (activation, layer) in enumerate(zip(activations[::-1], decoder.layers, strict=True)):
        reduced = activation if fold and i == 0 else decoder.reduces[i](activation)
        out = reduced if out is None else reduced + out
        if i == decoder.conditional_layer:  # FiLM: [P, 1, C] against [1, T, C]
            out = decoder.film_mul(text)[:, None, :] * out + decoder.film_add(text)[:, None, :]
        out = layer(out, attention_mask=None)
    out = out[:, 1:, :].transpose(1, 2)  # drop the class token -> [P, C, T - 1]
    side = math.isqrt(int(out.shape[2]))
    out = out.reshape(-1, int(out.shape[1]), side, side)
    return _upsample(decoder.transposed_convolution, constants["upsample"], out).squeeze(1)


def _export_constants(graph: _FrameGraph) -> dict:
    """The matrices :func:`_fused_logits` derives from the weights (float64 products, stored float32):
    ``fold``: (W_r W_fc2, W_r b_fc2 + b_r) when the deepest extracted layer is the last one run and
    only ``reduces[0]`` reads it; ``upsample``: :func:`_upsample_blocks` of the upsampler."""
    extract, decoder = graph.extract, graph.decoder
    layers = graph.vision.encoder.layers
    out = {"upsample": _upsample_blocks(decoder.transposed_convolution)}
    if extract[-1] == len(layers) and len(layers) not in extract[:-1]:  # reduces[0] reads extract[-1]
        r, fc2 = decoder.reduces[0], layers[-1].mlp.fc2
        with torch.no_grad():
            w = r.weight.double() @ fc2.weight.double()
            b = r.weight.double() @ fc2.bias.double() + r.bias.double()
        out["fold"] = (w.float(), b.float())
    return out


def _upsample_blocks(module: torch.nn.Module):
    """(index of the first block-wise layer, [(kh, kw, weight [(kh, kw, out), C], bias) or None for a
    ReLU]) when ``module``'s trailing layers are transposed convolutions whose stride equals their
    kernel and ReLUs; None otherwise (see :func:`_upsample`)."""
    mods = list(module) if isinstance(module, torch.nn.Sequential) else [module]
    first = next((i for i, m in enumerate(mods) if isinstance(m, torch.nn.ConvTranspose2d)), len(mods))

    def blockwise(m):
        return isinstance(m, torch.nn.ReLU) or (
            isinstance(m, torch.nn.ConvTranspose2d) and tuple(m.stride) == tuple(m.kernel_size)
            and tuple(m.padding) == (0, 0) and tuple(m.output_padding) == (0, 0)
            and tuple(m.dilation) == (1, 1) and m.groups == 1 and m.bias is not None
        )  # fmt: skip

    if first == len(mods) or not all(blockwise(m) for m in mods[first:]):
        return None
    blocks = []
    with torch.no_grad():
        for m in mods[first:]:
            if isinstance(m, torch.nn.ReLU):
                blocks.append(None)
                continue
            kh, kw = m.kernel_size
            weight = m.weight.permute(2, 3, 1, 0).reshape(-1, m.in_channels).clone()  # rows (kh, kw, out)
            blocks.append((kh, kw, weight, m.bias.repeat(kh * kw)))
    return first, blocks


def _upsample(module: torch.nn.Module, plan, x: torch.Tensor) -> torch.Tensor:
    """``module(x)`` for the decoder's upsampler (a ``ConvTranspose2d``, or a ``Sequential`` of
    convolutions and ReLUs), x [P, C, h, w], with ``plan`` = :func:`_upsample_blocks` of it. The
    trailing transposed convolutions whose stride equals their kernel (each input pixel writes its
    own output block: a linear map per pixel) run as GEMMs on [pixels, C] rows with the ReLUs fused
    in, and one transpose at the end puts the blocks in place; without a plan it runs as it is."""
    if plan is None:
        return module(x)
    first, blocks = plan
    mods = list(module) if isinstance(module, torch.nn.Sequential) else [module]
    for m in mods[:first]:
        x = m(x)
    _, c, h, w = (int(d) for d in x.shape)
    rows = x.permute(0, 2, 3, 1).reshape(-1, c)  # [P * h * w, C]
    kernels = []
    for block in blocks:
        if block is None:
            rows = torch.relu(rows)
            continue
        kh, kw, weight, bias = block
        rows = F.linear(rows.reshape(-1, c), weight, bias)
        c = weight.shape[0] // (kh * kw)
        kernels.append((kh, kw))
    n = len(kernels)
    # rows are (p, i, j, kh1, kw1, ..., khn, kwn, out): out first, each khk after i, each kwk after j
    out = rows.reshape([-1, h, w, *[k for kk in kernels for k in kk], c])
    perm = [0, 3 + 2 * n, 1, *range(3, 3 + 2 * n, 2), 2, *range(4, 4 + 2 * n, 2)]
    sh = h * math.prod(k[0] for k in kernels)
    sw = w * math.prod(k[1] for k in kernels)
    return out.permute(perm).reshape(-1, c, sh, sw)


def available() -> str | None:
    """None when ONNX Runtime and ``onnx`` import, else why not (the message to show)."""
    try:
        import onnx  # noqa: F401, PLC0415 - probes the optional onnx packages
        import onnxruntime  # noqa: F401, PLC0415 - probes the optional onnx packages
    except ImportError as exc:
        return f"the onnx runtimes need the onnxruntime and onnx packages (requirements.txt): {exc}"
    return None


def fingerprint(graph: torch.nn.Module, runtime: str) -> str:
    """SHA-256 (hex) of everything an exported graph depends on (see the module doc)."""
    import onnxruntime  # noqa: PLC0415 - optional onnxruntime / transformers, only for the export fingerprint
    import transformers  # noqa: PLC0415 - optional onnxruntime / transformers, only for the export fingerprint

    h = hashlib.sha256()
    meta = {
        "export_version": EXPORT_VERSION,
        "opset": ONNX_OPSET,
        "runtime": runtime,
        "int8": INT8_SETTINGS if runtime == "onnx_int8" else None,
        "input_size": graph.input_size,
        "extract": graph.extract,
        "layers": len(graph.vision.encoder.layers),
        "torch": torch.__version__,
        "transformers": transformers.__version__,
        "onnxruntime": onnxruntime.__version__,
    }
    h.update(json.dumps(meta, sort_keys=True).encode())
    state = graph.state_dict()
    for name in sorted(state):
        t = state[name].detach().to("cpu").contiguous()
        h.update(f"{name}:{tuple(t.shape)}:{t.dtype}".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def default_cache_dir(model_folder: str | None) -> Path:
    """``<model_folder>/.splatblox_runtime`` when that folder is writable, else
    ``~/.cache/splatblox_ros/clipseg_runtime`` (a hub id or a read-only weights folder)."""
    if model_folder and os.path.isdir(model_folder) and os.access(model_folder, os.W_OK):
        return Path(model_folder) / ".splatblox_runtime"
    return Path(os.path.expanduser("~/.cache/splatblox_ros/clipseg_runtime"))


class _MultiHeadAttention(torch.autograd.Function):
    """softmax(q k^T / sqrt(head_dim)) v over ``num_heads`` heads, q, k, v [B, T, C] -> [B, T, C];
    exported as one ORT ``com.microsoft.MultiHeadAttention`` node (same default scale)."""

    @staticmethod
    def forward(ctx, q, k, v, num_heads: int):  # noqa: ARG004 - torch.autograd.Function signature
        b, t, c = q.shape

        def heads(x):
            return x.reshape(b, t, num_heads, c // num_heads).transpose(1, 2)

        out = torch.nn.functional.scaled_dot_product_attention(heads(q), heads(k), heads(v))
        return out.transpose(1, 2).reshape(b, t, c)

    @staticmethod
    def symbolic(g, q, k, v, num_heads: int):
        return g.op("com.microsoft::MultiHeadAttention", q, k, v, num_heads_i=num_heads)


def _rows(linear: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    """``linear`` on ``x`` [B, T, C] as one [B * T, C] matrix (an ONNX Gemm: ORT fuses bias and ReLU)."""
    b, t, c = x.shape
    return linear(x.reshape(b * t, c)).reshape(b, t, -1)


def _export_attention(self, hidden_states, attention_mask=None, **kwargs):
    """``CLIPSegAttention.forward`` (no mask: vision and decoder) with the fused attention node."""
    if attention_mask is not None:
        raise ValueError("the export's attention takes no mask (the vision encoder and decoder use none)")
    proj = _rows if self._splatblox_rows else (lambda linear, x: linear(x))
    q, k, v = (proj(m, hidden_states) for m in (self.q_proj, self.k_proj, self.v_proj))
    return proj(self.out_proj, _MultiHeadAttention.apply(q, k, v, self.num_heads)), None


def _export_mlp(self, hidden_states):
    """``CLIPSegMLP.forward`` (decoder) on blocks of :data:`MLP_TOKENS` tokens of all prompts, each
    one [P * MLP_TOKENS, C] matrix: fc1 and its ReLU fuse into one ORT ``FusedGemm``, and the
    [rows, intermediate] block between fc1 and fc2 stays in the cache (the whole [P * T, 2048]
    intermediate of 14 prompts is 56 MB; measured: 0.6-0.7x the time of one [P * T, C] block)."""
    t, c = int(hidden_states.shape[1]), int(hidden_states.shape[2])  # fixed by the input size
    sizes = [MLP_TOKENS] * (t // MLP_TOKENS) + ([t % MLP_TOKENS] if t % MLP_TOKENS else [])

    def mlp(x):  # x [P, n, C] (n and C constants: no shape arithmetic in the graph)
        n = int(x.shape[1])
        return self.fc2(self.activation_fn(self.fc1(x.reshape(-1, c)))).reshape(-1, n, c)

    return torch.cat([mlp(x) for x in hidden_states.split(sizes, dim=1)], dim=1)


@contextlib.contextmanager
def _export_forwards(graph: _FrameGraph):
    """Swap the attention (both parts) and MLP (decoder) forwards for their export forms while
    exporting. The vision encoder's linear layers stay MatMuls on [1, T, C]: ORT fuses those
    itself, and ``onnx_int8`` quantises MatMul nodes."""
    from transformers.models.clipseg.modeling_clipseg import CLIPSegAttention, CLIPSegMLP  # noqa: PLC0415 - optional transformers, only when exporting

    patched = []
    for part, rows in ((graph.vision, False), (graph.decoder, True)):
        for m in part.modules():
            if isinstance(m, CLIPSegAttention):
                m._splatblox_rows = rows
                m.forward = types.MethodType(_export_attention, m)
                patched.append(m)
            elif isinstance(m, CLIPSegMLP) and rows:
                m.forward = types.MethodType(_export_mlp, m)
                patched.append(m)
    try:
        yield
    finally:
        for m in patched:
            del m.forward
            m.__dict__.pop("_splatblox_rows", None)


def _export_fp32(graph: _FrameGraph, path: Path, projection_dim: int) -> None:
    """The float32 graph (``onnx``, and ``onnx_int8`` before quantisation)."""
    s = graph.input_size
    px = torch.zeros(1, 3, s, s)
    text = torch.zeros(2, projection_dim)
    graph.constants = _export_constants(graph)
    with warnings.catch_warnings(), torch.no_grad(), _export_forwards(graph):
        warnings.simplefilter("ignore")  # tracer warnings about shape-derived Python ints (fixed S here)
        torch.onnx.export(
            graph, (px, text), str(path), dynamo=False, opset_version=ONNX_OPSET,
            input_names=["pixel_values", "text"], output_names=["logits"],
            dynamic_axes={"text": {0: "prompts"}, "logits": {0: "prompts"}}, custom_opsets={"com.microsoft": 1},
        )  # fmt: skip


_VISION_LINEAR = re.compile(r"^/vision/encoder/layers\.(\d+)/(?:self_attn/(\w+)_proj|mlp/(fc\d))/MatMul$")
_LAST_LINEAR = re.compile(r"^/(?:self_attn/(\w+)_proj|(fc1))/MatMul$")  # the folded last layer (_fused_logits)


def _int8_nodes(names: list[str], layers: int) -> list[str]:
    """The MatMul nodes of the fused export that ``onnx_int8`` quantises (see :data:`INT8_SETTINGS`);
    ``layers``: vision layers run. Measured (fake int8 in torch, random rd64-refined, one layer
    kind at a time): q and k move the arg-max class of 0.04 % of the pixels, v and out 0.5 %,
    fc1 and fc2 1.7-1.9 %, and each layer's six matrices 1.0 % in layers 0-3 but 0.5 % in 7-9."""
    first_mlp = round(INT8_SETTINGS["mlp_from"] * layers)
    out = []
    for name in names:
        m, last = _VISION_LINEAR.match(name), _LAST_LINEAR.match(name)
        if m:
            layer, attn = int(m.group(1)), m.group(2)
        elif last:
            layer, attn = layers - 1, last.group(1)
        else:
            continue
        if (INT8_SETTINGS["attention"] and attn is not None) or (attn is None and layer >= first_mlp):
            out.append(name)
    return out


def _quantize_int8(src: Path, dst: Path, layers: int) -> None:
    import onnx  # noqa: PLC0415 - optional onnx, only when exporting
    from onnxruntime.quantization import QuantType, quantize_dynamic  # noqa: PLC0415 - optional onnx, only when exporting

    names = [n.name for n in onnx.load(str(src), load_external_data=False).graph.node if n.op_type == "MatMul"]
    nodes = _int8_nodes(names, layers)
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)  # ORT logs a "consider pre-processing" hint at WARNING on every call
    try:
        quantize_dynamic(
            str(src), str(dst), weight_type=getattr(QuantType, INT8_SETTINGS["weight_type"]),
            per_channel=INT8_SETTINGS["per_channel"], reduce_range=INT8_SETTINGS["reduce_range"],
            op_types_to_quantize=INT8_SETTINGS["op_types"], nodes_to_quantize=nodes,
            extra_options={"DefaultTensorType": onnx.TensorProto.FLOAT},
        )  # fmt: skip
    finally:
        root.setLevel(level)


def export(graph: _FrameGraph, runtime: str, cache_dir: Path, projection_dim: int) -> Path:
    """The cached graph for ``runtime`` (exported, and quantised, on first use; atomic writes)."""
    check_choice("runtime", runtime, ONNX_RUNTIMES)
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    key = fingerprint(graph, runtime)
    path = cache_dir / f"{runtime}-{key[:24]}.onnx"
    if path.is_file():
        return path
    with tempfile.TemporaryDirectory(dir=cache_dir, prefix=".export-") as tmp:
        fp32 = Path(tmp) / "fp32.onnx"
        _export_fp32(graph, fp32, projection_dim)
        out = fp32
        if runtime == "onnx_int8":
            out = Path(tmp) / "int8.onnx"
            _quantize_int8(fp32, out, len(graph.vision.encoder.layers))
        os.replace(out, path)
    for stale in cache_dir.glob(f"{runtime}-*.onnx"):  # exports of other weights / recipes
        if stale != path:
            stale.unlink(missing_ok=True)
    return path


class OnnxFrameRunner:
    """Runs a cached graph: ``__call__(pixel_values [1, 3, S, S], text [P, D]) -> logits [P, S, S]``."""

    def __init__(self, path: Path, num_threads: int = 0) -> None:
        import onnxruntime as ort  # noqa: PLC0415 - optional onnxruntime, only for an ONNX runtime

        so = ort.SessionOptions()
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        if num_threads > 0:
            so.intra_op_num_threads = num_threads
        # no spin-waiting between the graph's parallel sections: on 2 cores shared with the other
        # nodes, spinning threads take the CPU from the thread doing the work (measured: 0.46 ->
        # 0.40x the eager forward at load 13-15)
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        so.log_severity_level = 3
        self.path = Path(path)
        self.session = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])

    def __call__(self, pixel_values: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        feeds = {
            "pixel_values": np.ascontiguousarray(pixel_values.detach().cpu().numpy(), dtype=np.float32),
            "text": np.ascontiguousarray(text.detach().cpu().numpy(), dtype=np.float32),
        }
        return torch.from_numpy(self.session.run(["logits"], feeds)[0])


def build(
    vision,
    decoder,
    extract: list[int],
    input_size: int,
    runtime: str,
    cache_dir: Path | None,
    projection_dim: int,
    num_threads: int = 0,
) -> OnnxFrameRunner:
    """Export (or reuse) the graph for ``runtime`` and open it. ``cache_dir`` None: a temporary
    folder, removed once the session is open (tests, benchmarks)."""
    why = available()
    if why:
        raise ImportError(why)
    graph = _FrameGraph(vision, decoder, extract, input_size).eval()
    if cache_dir is not None:
        return OnnxFrameRunner(export(graph, runtime, Path(cache_dir), projection_dim), num_threads)
    with tempfile.TemporaryDirectory(prefix="splatblox-clipseg-") as tmp:
        return OnnxFrameRunner(export(graph, runtime, Path(tmp), projection_dim), num_threads)
