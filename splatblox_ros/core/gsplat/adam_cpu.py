"""Numba CPU kernel of ``GaussianMap.adam_step_rows`` (issue #22): the masked Adam step in one loop over the rows.

The torch code gathers each parameter's rows, its gradient's and its two moments' (``index_select``),
runs a dozen [K, C] element-wise ops and scatters three of them back (``index_copy_``): some 60 small
ops per step on the ~30k rows a full view sees. These kernels do the same float32 operations per
element in place, in the same order and with the same roundings as torch's vectorised CPU kernels:

- ``m.mul_(beta1).add_(g, alpha=1 - beta1)``: ``fma(g, 1 - beta1, m * beta1)`` (torch's ``add`` with
  ``alpha`` is a fused multiply-add in its AVX2 / AVX-512 kernels);
- ``v.mul_(beta2).addcmul_(g, g, value=1 - beta2)``: ``fma((1 - beta2) * g, g, v * beta2)``;
- ``denom = (v / bc2).sqrt_().add_(eps)`` and ``p - lr * (m / bc1) / denom`` as written, with the
  square root taken by torch on a [K, C] tensor like the one it took it on: torch's vectorised float32
  ``sqrt`` differs from the correctly rounded one in the last bit for some inputs (about 1 in 5 of
  the Adam denominators measured), so the kernel runs in two loops around it.

The scalars are rounded to float32 first, as torch rounds a Python scalar operand of a float32
tensor. Bit-for-bit equality with the torch code holds where torch dispatches those fused kernels
(:data:`TORCH_FUSES`); elsewhere ``GaussianMap`` keeps the torch code. Tested against the torch code,
kept verbatim, in test/core/gsplat/test_adam_cpu.py.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit
from numba.core import types
from numba.extending import intrinsic
from torch import Tensor

#: torch's CPU kernels round ``a + alpha * b`` (``add``) and ``a + v * b * c`` (``addcmul``) once (an FMA)
#: when it dispatches its AVX2 or AVX-512 builds, which is what the kernel below reproduces
TORCH_FUSES = torch.backends.cpu.get_cpu_capability() in ("AVX2", "AVX512")


@intrinsic
def _fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (``llvm.fma``), for three floats of one type."""
    if not (isinstance(a, types.Float) and a == b == c):
        return None

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return a(a, b, c), codegen


@njit(cache=True, nogil=True, error_model="numpy")
def _adam_moments(grad, m, v, rows, bc2, beta1, one_m_beta1, beta2, one_m_beta2, q):
    """The moments ``m``, ``v`` [N, C] of the rows ``rows`` [K] in place, from ``grad`` [N, C], and
    ``q`` [K, C] = the new ``v`` over the rows' ``bc2`` [K] (all float32; float32 scalars)."""
    C = m.shape[1]
    for k in range(rows.shape[0]):
        i = rows[k]
        b2 = bc2[k]
        for c in range(C):
            g = grad[i, c]
            mk = _fma(g, one_m_beta1, m[i, c] * beta1)
            vk = _fma(one_m_beta2 * g, g, v[i, c] * beta2)
            m[i, c] = mk
            v[i, c] = vk
            q[k, c] = vk / b2


@njit(cache=True, nogil=True, error_model="numpy")
def _adam_params(p, m, rows, bc1, root, lr, eps):
    """``p[i] = p[i] - lr * (m[i] / bc1) / (root + eps)`` for the rows ``i`` of ``rows`` [K] (``p``, ``m``
    [N, C]; ``bc1`` [K]; ``root`` [K, C] torch's square root of ``_adam_moments``' ``q``)."""
    C = p.shape[1]
    for k in range(rows.shape[0]):
        i = rows[k]
        b1 = bc1[k]
        for c in range(C):
            p[i, c] = p[i, c] - lr * (m[i, c] / b1) / (root[k, c] + eps)


def _plane(t: Tensor):
    """[N, C] numpy view of a contiguous CPU float32 tensor [N] or [N, C] (shares its memory)."""
    a = t.detach().numpy()
    return a.reshape(a.shape[0], -1)


def adam_rows_ok(p: Tensor, grad: Tensor, m: Tensor, v: Tensor) -> bool:
    """Whether :func:`adam_rows_cpu` serves these tensors: contiguous CPU float32 of one shape, fused torch."""
    ts = (p, grad, m, v)
    return TORCH_FUSES and all(t.device.type == "cpu" and t.dtype == torch.float32 and t.is_contiguous()
                               and t.shape == p.shape for t in ts)


def adam_rows_cpu(p: Tensor, grad: Tensor, m: Tensor, v: Tensor, rows: Tensor, bc1: Tensor, bc2: Tensor,
                  lr: float, beta1: float, beta2: float, eps: float) -> None:
    """``GaussianMap.adam_step_rows``' step of one parameter ``p`` [N, ...] on the distinct rows ``rows`` [K]
    int64 (in range), in place (``p``, its moments ``m``, ``v``); ``bc1``, ``bc2`` [K] float32. Bumps the
    autograd version counters, as the in-place torch ops do."""
    f = np.float32
    idx, m_, shape = rows.numpy(), _plane(m), (rows.numel(),) + tuple(p.shape[1:])
    q = torch.empty(shape, dtype=torch.float32)
    _adam_moments(_plane(grad), m_, _plane(v), idx, bc2.contiguous().numpy(), f(beta1), f(1 - beta1), f(beta2),
                  f(1 - beta2), _plane(q))
    q.sqrt_()  # torch's: its vectorised float32 square root is not always the correctly rounded one
    _adam_params(_plane(p), m_, idx, bc1.contiguous().numpy(), _plane(q), f(lr), f(eps))
    for t in (p, m, v):
        torch.autograd.graph.increment_version(t)


def warm_up() -> None:
    """Run both kernels once on one row (loaded from numba's cache, or compiled: 1.4 s at load 10 without
    the cache, 0.04 s with it), so that the first optimisation iteration, which the mapper's cost model
    times, does not include that."""
    if not TORCH_FUSES:
        return
    t = [torch.zeros(1, 1) for _ in range(4)]
    one = torch.ones(1)
    adam_rows_cpu(*t, torch.zeros(1, dtype=torch.int64), one, one, 0.0, 0.9, 0.999, 1e-15)
