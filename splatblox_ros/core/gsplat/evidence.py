"""Per-Gaussian cost evidence: binned votes that multi-view agreement builds up (issue #16).

A running mean of noisy costs is the wrong estimator for "is this rigid": a Gaussian of cost 1.0
seen otherwise in a third of its views averages below the 0.9 lethal threshold. Instead each
Gaussian keeps a histogram of the costs its LiDAR points took from the cost images:
``votes`` [N, B] (weight per cost bin, bin b = [b / B, (b + 1) / B), 1.0 in the last) and
``vote_sums`` [N, B] (weighted sum of the costs in each bin, so a bin's value is the exact mean
of what it holds, e.g. a class cost). Each view (one ``integrate`` call) casts one vote per
Gaussian, split over the bins of its points in proportion to their weights, of total weight the
mean weight of those points (1 unless the caller passes per-pixel weights, e.g. a segmentation
confidence). The past weighs at most ``cap`` views: older votes are scaled down so that their
total is at most ``cap`` before a new view's vote is added.

The cost estimate is the value of the weighted (upper) median bin; the optimisation may move a
cost only within ``[q(0.5 - BAND_HALF_WIDTH), q(0.5 + BAND_HALF_WIDTH)]`` of the votes (and within
``max_cost_shift`` of the estimate): where the views agree the band is a single value, where they
are split (class boundaries, blended footprints) the optimisation chooses within the split.
"""

from __future__ import annotations

import torch
from torch import Tensor

BAND_HALF_WIDTH = 0.1  # the optimisation band spans the votes' quantiles 0.4 .. 0.6


def bin_of(cost: Tensor, bins: int) -> Tensor:
    """[M] int64 bin of each cost [M] in [0, 1] (1.0 falls in the last bin)."""
    return (cost.clamp(0.0, 1.0) * bins).long().clamp_max(bins - 1)


def view_votes(group: Tensor, cost: Tensor, n_groups: int, bins: int, weight: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """One view's votes ``(votes, vote_sums)`` [n_groups, bins] float64 from its points.

    Args:
        group: [M] int64 Gaussian (or voxel) of each point, in [0, n_groups).
        cost: [M] cost of each point in [0, 1].
        n_groups: number of groups.
        bins: number of cost bins.
        weight: [M] optional weight of each point in (0, 1] (default 1.0 for every point).
    Each group's votes total the mean weight of its points (one vote per view).
    """
    dev = cost.device
    w = torch.ones_like(cost, dtype=torch.float64) if weight is None else weight.to(torch.float64)
    count = torch.bincount(group, minlength=n_groups).clamp_min(1).to(torch.float64)
    share = w / count[group]
    flat = group * bins + bin_of(cost, bins)
    votes = torch.zeros(n_groups * bins, dtype=torch.float64, device=dev).index_add_(0, flat, share)
    sums = torch.zeros(n_groups * bins, dtype=torch.float64, device=dev).index_add_(0, flat, share * cost.to(torch.float64))
    return votes.view(n_groups, bins), sums.view(n_groups, bins)


def accumulate(votes: Tensor, sums: Tensor, new_votes: Tensor, new_sums: Tensor, cap: float) -> tuple[Tensor, Tensor]:
    """``(votes, sums)`` [K, B] after adding one view's votes to the past ones, the past scaled to total at most ``cap``."""
    total = votes.sum(dim=1, keepdim=True)
    scale = torch.where(total > cap, cap / total.clamp_min(1e-12), torch.ones_like(total))
    return (votes * scale + new_votes).to(votes.dtype), (sums * scale + new_sums).to(sums.dtype)


def _quantile_bins(votes: Tensor, qs: tuple[float, ...]) -> list[Tensor]:
    """For each q, [K] int64: the first bin whose cumulative weight exceeds q of the total (the upper quantile)."""
    cum = votes.double().cumsum(dim=1)
    total = cum[:, -1:]
    last = votes.shape[1] - 1
    return [((cum <= q * total * (1.0 + 1e-9)).sum(dim=1)).clamp_max(last) for q in qs]


def estimate(votes: Tensor, sums: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """``(cost, lo, hi)`` [K] float32: the median bin's mean cost and the band the optimisation may use.

    Rows without votes give NaN (the caller keeps its own value there).
    """
    med, lo, hi = _quantile_bins(votes, (0.5, 0.5 - BAND_HALF_WIDTH, 0.5 + BAND_HALF_WIDTH))
    value = sums.double() / votes.double().clamp_min(1e-12)
    empty = votes.sum(dim=1) <= 0
    nan = torch.tensor(float("nan"), dtype=torch.float64, device=votes.device)
    out = [torch.where(empty, nan, value.gather(1, b[:, None]).squeeze(1)).float() for b in (med, lo, hi)]
    return out[0], out[1], out[2]
