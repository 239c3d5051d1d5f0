"""Fast CPU runtimes for the CLIPSeg backend: the per-frame graph exported to ONNX Runtime.

The per-frame work of :class:`~splatblox_ros.core.segmentation.clipseg.ClipSegSegmenter` (the
vision encoder cut after its deepest extracted layer, then the decoder on all prompts as one
batch) is one function ``(pixel_values [1, 3, S, S], text [P, projection_dim]) -> logits
[P, S, S]``. This module exports that function from the loaded transformers model with
``torch.onnx.export`` and runs it with ONNX Runtime's CPU provider:

- ``onnx``: the exported float32 graph. The export writes every attention block as ORT's fused
  ``com.microsoft.MultiHeadAttention`` (one kernel for scores, softmax and the weighted sum) and the decoder's linear layers on [P * T, C] rows, so
  that ORT fuses their bias adds and ReLU into the GEMM (``FusedGemm``); ORT itself fuses
  LayerNorm, GELU and the vision encoder's bias adds;
- ``onnx_int8``: the plain export (transformers' own forwards) with the weight matrices of the
  ViT's linear layers quantised to int8 (one scale per matrix; activations quantised per tensor at run time, ORT
  ``quantize_dynamic``); the decoder (prompt-conditioned, 64 wide), attention products, softmax,
  norms and convolutions stay float32. Per-channel scales and 7-bit ranges (``reduce_range``)
  were measured too and agreed less with float32 on this code's test models (AVX2's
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
import os
import tempfile
import types
import warnings
from pathlib import Path

import numpy as np
import torch

from splatblox_ros.core.checks import check_choice

#: Bump when the export or quantisation recipe changes: old cached graphs are then re-exported.
EXPORT_VERSION = 2
ONNX_OPSET = 17
#: The ONNX runtimes (``clipseg.runtime`` values that use this module).
ONNX_RUNTIMES = ("onnx", "onnx_int8")
#: ``quantize_dynamic`` settings of ``onnx_int8`` (part of the fingerprint).
INT8_SETTINGS = {
    "weight_type": "QInt8", "per_channel": False, "reduce_range": False, "op_types": ["MatMul"], "scope": "vision",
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
    """``(pixel_values, text) -> logits [P, S, S]``: the cut vision encoder, then the decoder."""

    def __init__(self, vision, decoder, extract: list[int], input_size: int) -> None:
        super().__init__()
        self.vision = vision
        self.decoder = decoder
        self.extract = list(extract)
        self.input_size = int(input_size)

    def forward(self, pixel_values: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        hidden = self.vision(pixel_values=pixel_values, output_hidden_states=True).hidden_states
        logits = self.decoder([hidden[i] for i in self.extract], text).logits
        return logits.reshape(-1, self.input_size, self.input_size)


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
    """``CLIPSegMLP.forward`` on [B * T, C] rows (no reshape between fc1 and its activation, so
    that ORT fuses the two)."""
    b, t, c = hidden_states.shape
    return self.fc2(self.activation_fn(self.fc1(hidden_states.reshape(b * t, c)))).reshape(b, t, c)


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


def _export_fp32(graph: _FrameGraph, path: Path, projection_dim: int, fused: bool = True) -> None:
    """The float32 graph; ``fused``: with :func:`_export_forwards` (``onnx``), else the plain
    transformers forwards (``onnx_int8``'s input: quantised from the fused graph, the same
    quantisation agreed less with float32, 92.5 % instead of 96.0 % class agreement on random
    rd64-refined weights)."""
    s = graph.input_size
    px = torch.zeros(1, 3, s, s)
    text = torch.zeros(2, projection_dim)
    forwards = _export_forwards(graph) if fused else contextlib.nullcontext()
    with warnings.catch_warnings(), torch.no_grad(), forwards:
        warnings.simplefilter("ignore")  # tracer warnings about shape-derived Python ints (fixed S here)
        torch.onnx.export(
            graph, (px, text), str(path), dynamo=False, opset_version=ONNX_OPSET,
            input_names=["pixel_values", "text"], output_names=["logits"],
            dynamic_axes={"text": {0: "prompts"}, "logits": {0: "prompts"}}, custom_opsets={"com.microsoft": 1},
        )  # fmt: skip


def _quantize_int8(src: Path, dst: Path) -> None:
    import onnx  # noqa: PLC0415 - optional onnx, only when exporting
    from onnxruntime.quantization import QuantType, quantize_dynamic  # noqa: PLC0415 - optional onnx, only when exporting

    exclude = []
    if INT8_SETTINGS["scope"] == "vision":  # the decoder (prompt-conditioned, 64 wide) stays float32
        exclude = [n.name for n in onnx.load(str(src), load_external_data=False).graph.node
                   if n.op_type in INT8_SETTINGS["op_types"] and not n.name.startswith("/vision/")]  # fmt: skip
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)  # ORT logs a "consider pre-processing" hint at WARNING on every call
    try:
        quantize_dynamic(
            str(src), str(dst), weight_type=getattr(QuantType, INT8_SETTINGS["weight_type"]),
            per_channel=INT8_SETTINGS["per_channel"], reduce_range=INT8_SETTINGS["reduce_range"],
            op_types_to_quantize=INT8_SETTINGS["op_types"], nodes_to_exclude=exclude,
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
        _export_fp32(graph, fp32, projection_dim, runtime == "onnx")
        out = fp32
        if runtime == "onnx_int8":
            out = Path(tmp) / "int8.onnx"
            _quantize_int8(fp32, out)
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
