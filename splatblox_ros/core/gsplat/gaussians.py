"""The Gaussian map: parameter tensors, bookkeeping and a masked (sparse) Adam, rows added and removed together."""

from __future__ import annotations

import torch
from torch import Tensor

from .adam_cpu import adam_rows_cpu, adam_rows_ok
from .spawn_cpu import copy_rows_cpu, replace_sorted_keys_cpu, use_numba

# Optimised parameters (leaf tensors with gradients) and their activations:
#   means [N, 3] odom frame (m); log_scales [N, 3] log standard deviations (log m);
#   quats [N, 4] xyzw, unnormalised; opacity_logits [N] (opacity = sigmoid); costs [N] in [0, 1].
PARAMS = ("means", "log_scales", "quats", "opacity_logits", "costs")
# Bookkeeping (no gradients):
#   anchors [N, 3] spawn position (m); cost_anchors [N] running mean of the costs its LiDAR points
#   took from the cost images (the measurement the optimised cost stays near); voxel_keys [N] int64
#   spawn voxel; created_ns, last_seen_ns [N] int64; obs_count [N] int64 LiDAR points that observed
#   the Gaussian; adam_step [N] int64; votes, vote_sums [N, B] float32 the cost evidence of its
#   views (``evidence``; zeros: none); cost_lo, cost_hi [N] float32 the band of costs its evidence
#   allows the optimisation (0 and 1: no bound but max_cost_shift); views_named, views_unnamed [N]
#   float32 how many of its views saw its points on pixels with a cost and on unknown ones (each view
#   split between the two by its points, the past capped like the votes; ``GaussianMapper.unnamed``).
BOOK = ("anchors", "cost_anchors", "voxel_keys", "created_ns", "last_seen_ns", "obs_count", "adam_step", "votes", "vote_sums",
        "cost_lo", "cost_hi", "views_named", "views_unnamed")
OPTIONAL = {"votes": 0.0, "vote_sums": 0.0, "cost_lo": 0.0, "cost_hi": 1.0, "views_named": 0.0,
            "views_unnamed": 0.0}  # rows given without them get these


class GaussianMap:
    """Structure-of-arrays store of N Gaussians on one device (float32 parameters)."""

    def __init__(self, device: str | torch.device = "cpu", bins: int = 20) -> None:
        self.device = torch.device(device)
        self.bins = int(bins)
        f = dict(dtype=torch.float32, device=self.device)
        i = dict(dtype=torch.int64, device=self.device)
        self.means = torch.zeros(0, 3, **f)
        self.log_scales = torch.zeros(0, 3, **f)
        self.quats = torch.zeros(0, 4, **f)
        self.opacity_logits = torch.zeros(0, **f)
        self.costs = torch.zeros(0, **f)
        self.anchors = torch.zeros(0, 3, **f)
        self.cost_anchors = torch.zeros(0, **f)
        self.voxel_keys = torch.zeros(0, **i)
        self.created_ns = torch.zeros(0, **i)
        self.last_seen_ns = torch.zeros(0, **i)
        self.obs_count = torch.zeros(0, **i)
        self.adam_step = torch.zeros(0, **i)
        self.votes = torch.zeros(0, self.bins, **f)
        self.vote_sums = torch.zeros(0, self.bins, **f)
        self.cost_lo = torch.zeros(0, **f)
        self.cost_hi = torch.zeros(0, **f)
        self.views_named = torch.zeros(0, **f)
        self.views_unnamed = torch.zeros(0, **f)
        # Adam moments per parameter, same shapes as the parameters.
        self.exp_avg = {k: torch.zeros_like(getattr(self, k)) for k in PARAMS}
        self.exp_avg_sq = {k: torch.zeros_like(getattr(self, k)) for k in PARAMS}
        self._sorted_keys: tuple[Tensor, Tensor] | None = None
        self._require_grad()

    def __len__(self) -> int:
        return int(self.means.shape[0])

    # ------------------------------------------------------------------ activations
    @property
    def scales(self) -> Tensor:
        """[N, 3] standard deviations (m)."""
        return self.log_scales.exp()

    @property
    def opacities(self) -> Tensor:
        """[N] opacities in (0, 1)."""
        return torch.sigmoid(self.opacity_logits)

    # ------------------------------------------------------------------ rows
    def _require_grad(self) -> None:
        for k in PARAMS:
            setattr(self, k, getattr(self, k).detach().requires_grad_(True))

    def append(self, **rows: Tensor) -> None:
        """Append M new Gaussians: every name of ``PARAMS`` and ``BOOK`` but ``adam_step`` ([M, ...] each;
        ``OPTIONAL`` ones may be left out)."""
        rows = dict(rows)
        m = rows["means"].shape[0]
        rows["adam_step"] = torch.zeros(m, dtype=torch.int64, device=self.device)
        self._fill_optional(rows, m)
        for k in PARAMS + BOOK:
            old = getattr(self, k).detach()
            setattr(self, k, torch.cat([old, rows[k].to(old.dtype).to(self.device)], dim=0))
        for k in PARAMS:
            self.exp_avg[k] = torch.cat([self.exp_avg[k], torch.zeros_like(rows[k], dtype=torch.float32)])
            self.exp_avg_sq[k] = torch.cat([self.exp_avg_sq[k], torch.zeros_like(rows[k], dtype=torch.float32)])
        self._sorted_keys = None
        self._require_grad()

    @torch.no_grad()
    def replace(self, slots: Tensor, **rows: Tensor) -> None:
        """Overwrite the rows ``slots`` [M] int64 with M new Gaussians (same names as :meth:`append`).

        Evict-and-spawn in place: no compaction of the other rows, whose Adam moments stay; the
        moments of the new rows start at zero.
        """
        rows = dict(rows)
        rows["adam_step"] = torch.zeros(slots.numel(), dtype=torch.int64, device=self.device)
        self._fill_optional(rows, slots.numel())
        cpu = use_numba(self.means) and slots.dtype == torch.int64  # spawn_cpu's row loops: the same writes
        if cpu and slots.numel() and not (0 <= int(slots.min()) and int(slots.max()) < len(self)):
            raise IndexError(f"replace: slots out of range for {len(self)} rows")  # (as index_copy_, before any write)
        for k in PARAMS + BOOK:  # index_copy_: what t[slots] = ... writes (slots are distinct), without its index machinery
            t = getattr(self, k)
            src = rows[k].to(t.dtype).to(self.device)
            if cpu:
                copy_rows_cpu(t, slots, src)
            else:
                t.index_copy_(0, slots, src)
        for k in PARAMS:
            for t in (self.exp_avg[k], self.exp_avg_sq[k]):
                if cpu:
                    copy_rows_cpu(t, slots, None)
                else:
                    t.index_fill_(0, slots, 0.0)
        if self._sorted_keys is not None and use_numba(self.voxel_keys):
            # The spatial hash updated by a merge (spawn_cpu) instead of a sort of all N keys on the next
            # lookup: the same arrays while keys are distinct (a repeated key leaves it to the sort).
            self._sorted_keys = replace_sorted_keys_cpu(self._sorted_keys, slots.to(torch.int64),
                                                        self.voxel_keys.index_select(0, slots))
        else:
            self._sorted_keys = None

    def _fill_optional(self, rows: dict, m: int) -> None:
        for k, v in OPTIONAL.items():
            if k not in rows:
                shape = (m, self.bins) if k in ("votes", "vote_sums") else (m,)
                rows[k] = torch.full(shape, v, dtype=torch.float32, device=self.device)

    def sorted_keys(self) -> tuple[Tensor, Tensor]:
        """``(keys ascending [N], row of each key [N])`` of the spatial hash (cached until rows change)."""
        if self._sorted_keys is None:
            keys, rows = torch.sort(self.voxel_keys)
            self._sorted_keys = (keys, rows)
        return self._sorted_keys

    # ------------------------------------------------------------------ optimisation
    def zero_grad(self) -> None:
        for k in PARAMS:
            getattr(self, k).grad = None

    @torch.no_grad()
    def adam_step_rows(self, rows: Tensor, lrs: dict[str, float], beta1: float, beta2: float, eps: float) -> None:
        """One Adam step on the rows ``rows`` [K] only (masked / sparse Adam): other rows and their moments are untouched.

        Each row keeps its own step count, so its bias correction follows how often it was
        optimised, as in sparse Adam for on-the-fly 3DGS.
        """
        if rows.numel() == 0:
            return
        # Rows are distinct: index_select / index_copy_ are what t[rows] and t[rows] = ... do, faster.
        step = self.adam_step.index_select(0, rows) + 1
        self.adam_step.index_copy_(0, rows, step)
        bc1 = 1.0 - beta1 ** step.to(torch.float32)
        bc2 = 1.0 - beta2 ** step.to(torch.float32)
        cpu = use_numba(self.means) and rows.dtype == torch.int64
        if cpu and not (0 <= int(rows.min()) and int(rows.max()) < len(self)):
            raise IndexError(f"adam_step_rows: rows out of range for {len(self)} rows")  # (as index_select, before any write)
        for k in PARAMS:
            p = getattr(self, k)
            if p.grad is None or lrs[k] == 0:
                continue
            if cpu and adam_rows_ok(p, p.grad, self.exp_avg[k], self.exp_avg_sq[k]):
                # the same float32 operations per element in one numba loop, in place (adam_cpu.py)
                adam_rows_cpu(p, p.grad, self.exp_avg[k], self.exp_avg_sq[k], rows, bc1, bc2, lrs[k], beta1, beta2, eps)
                continue
            g = p.grad.index_select(0, rows)
            m = self.exp_avg[k].index_select(0, rows).mul_(beta1).add_(g, alpha=1 - beta1)
            v = self.exp_avg_sq[k].index_select(0, rows).mul_(beta2).addcmul_(g, g, value=1 - beta2)
            self.exp_avg[k].index_copy_(0, rows, m)
            self.exp_avg_sq[k].index_copy_(0, rows, v)
            shape = (-1,) + (1,) * (g.dim() - 1)
            denom = (v / bc2.view(shape)).sqrt_().add_(eps)
            p.index_copy_(0, rows, p.index_select(0, rows) - lrs[k] * (m / bc1.view(shape)) / denom)
