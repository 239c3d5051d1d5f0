"""Cost evidence (issue #16): per-view binned votes survive a third of wrong views; a running mean does not.

The view sequences come from a seeded RNG: each view of a Gaussian is wrong with probability 0.3
(its points then take one uniformly random other class), so the inputs are not built by the code
under test.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig
from splatblox_ros.core.gsplat.evidence import accumulate, estimate, view_votes

from .test_spawn import CAMERA, T_ODOM_CAM, _wall

CLASS_COSTS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])  # the colour backend's cost classes
LETHAL = 0.9


def _noisy_views(true_class: np.ndarray, n_views: int, wrong: float, rng: np.random.Generator, points: tuple[int, int] = (2, 9)):
    """Per view: ``(group [M], cost [M])`` of 2-8 points per Gaussian, all of a view's points on one
    Gaussian taking a random other class with probability ``wrong``."""
    n = true_class.size
    for _ in range(n_views):
        k = rng.integers(*points, n)
        cls = true_class.copy()
        bad = rng.random(n) < wrong
        other = rng.integers(0, CLASS_COSTS.size - 1, n)
        cls[bad] = np.where(other >= true_class, other + 1, other)[bad]
        group = np.repeat(np.arange(n), k)
        yield torch.from_numpy(group), torch.from_numpy(CLASS_COSTS[cls[group]])


def _run(true_class: np.ndarray, n_views: int, wrong: float, seed: int, cap: float = 20.0):
    """Votes estimate and the running mean (per point, the past capped at ``cap`` points, as the
    "mean" estimator does) after ``n_views`` noisy views."""
    rng = np.random.default_rng(seed)
    n, B = true_class.size, 20
    votes = torch.zeros(n, B, dtype=torch.float64)
    sums = torch.zeros(n, B, dtype=torch.float64)
    mean, count = torch.zeros(n, dtype=torch.float64), torch.zeros(n, dtype=torch.float64)
    for group, cost in _noisy_views(true_class, n_views, wrong, rng):
        v, s = view_votes(group, cost, n, B)
        votes, sums = accumulate(votes, sums, v, s, cap)
        m = torch.bincount(group, minlength=n).double()
        c = torch.zeros(n, dtype=torch.float64).index_add_(0, group, cost)
        past = count.clamp_max(cap)
        mean = (mean * past + c) / (past + m)
        count += m
    return estimate(votes, sums)[0].double(), mean


@pytest.mark.parametrize("n_views", [6, 15, 40])
def test_votes_keep_rigid_lethal_and_grass_traversable_with_a_third_of_views_wrong(n_views):
    true_class = np.repeat([4, 3], 2000)  # 2000 rigid (cost 1.0) and 2000 grass (0.75) Gaussians
    votes, mean = _run(true_class, n_views, 0.3, seed=n_views)
    rigid, grass = slice(0, 2000), slice(2000, 4000)
    recall = float((votes[rigid] >= LETHAL).double().mean())
    free = float((votes[grass] < LETHAL).double().mean())
    mean_recall = float((mean[rigid] >= LETHAL).double().mean())
    # Binomial odds of a wrong majority among n views at 30 %: 7.0 % (6), 5.0 % (15), 0.8 % (40).
    # Measured: recall 0.925 / 0.953 / 0.996, free 0.9945 / 1.0 / 1.0, running mean recall 0.30 / 0.23 / 0.24.
    assert recall >= 0.9 and free >= 0.98, (recall, free)
    assert mean_recall <= 0.4, mean_recall  # the running mean: ~0.81 on average, below the lethal threshold
    # The estimate is a class cost, not a blend: exact where the majority is right.
    assert float((votes[rigid] == 1.0).double().mean()) == pytest.approx(recall)
    assert float((votes[grass] == 0.75).double().mean()) >= 0.9


def test_cap_lets_the_evidence_follow_a_lasting_change():
    """A Gaussian seen rigid in 30 views, then grass in 30 (the cap is 20 views): it ends grass."""
    n, B = 50, 20
    votes, sums = torch.zeros(n, B, dtype=torch.float64), torch.zeros(n, B, dtype=torch.float64)
    group = torch.arange(n).repeat_interleave(4)
    for c in [1.0] * 30 + [0.75] * 30:
        v, s = view_votes(group, torch.full((4 * n,), c, dtype=torch.float64), n, B)
        votes, sums = accumulate(votes, sums, v, s, 20.0)
    assert float(votes.sum(1).max()) <= 21.0 + 1e-9
    assert torch.all(estimate(votes, sums)[0] == 0.75)


def test_point_weights_scale_a_views_vote_and_default_to_one():
    rng = np.random.default_rng(5)
    n, B = 300, 20
    group = torch.from_numpy(rng.integers(0, n, 3000))
    cost = torch.from_numpy(CLASS_COSTS[rng.integers(0, 5, 3000)])
    v1, s1 = view_votes(group, cost, n, B)
    v2, s2 = view_votes(group, cost, n, B, torch.ones(3000, dtype=torch.float64))
    assert torch.equal(v1, v2) and torch.equal(s1, s2)
    w = torch.from_numpy(rng.uniform(0.05, 1.0, 3000))
    vw, _ = view_votes(group, cost, n, B, w)
    count = torch.bincount(group, minlength=n).double()
    torch.testing.assert_close(vw.sum(1), torch.zeros(n, dtype=torch.float64).index_add_(0, group, w) / count.clamp_min(1))
    # Three confident rigid views against four wrong ones at confidence 0.2: rigid wins.
    votes, sums = torch.zeros(1, B, dtype=torch.float64), torch.zeros(1, B, dtype=torch.float64)
    g = torch.zeros(5, dtype=torch.int64)
    for c, conf in [(1.0, 1.0)] * 3 + [(0.25, 0.2)] * 4:
        v, s = view_votes(g, torch.full((5,), c, dtype=torch.float64), 1, B, torch.full((5,), conf, dtype=torch.float64))
        votes, sums = accumulate(votes, sums, v, s, 20.0)
    assert float(estimate(votes, sums)[0]) == 1.0
    # Unweighted, the four wrong views would have won.
    votes, sums = torch.zeros(1, B, dtype=torch.float64), torch.zeros(1, B, dtype=torch.float64)
    for c in [1.0] * 3 + [0.25] * 4:
        v, s = view_votes(g, torch.full((5,), c, dtype=torch.float64), 1, B)
        votes, sums = accumulate(votes, sums, v, s, 20.0)
    assert float(estimate(votes, sums)[0]) == 0.25


def _wall_views(n_views: int, wrong: float, seed: int, estimator: str, weighted: bool = False) -> tuple[GaussianMapper, list]:
    """A rigid wall (cost 1.0) integrated ``n_views`` times; each view's whole cost image is a random
    other class with probability ``wrong`` (seeded), with confidence 0.2 when ``weighted``. Returns
    the mapper and the highest cost of any wall Gaussian after each view."""
    rng = np.random.default_rng(seed)
    m = GaussianMapper(GSplatConfig(spawn_resolution=0.1, cost_estimator=estimator))
    pts = _wall()
    first = True
    highest = []
    for i in range(n_views):
        bad = (rng.random() < wrong) and not first  # the first view is right (so every run spawns rigid)
        c = float(rng.choice(CLASS_COSTS[:4])) if bad else 1.0
        conf = np.full((48, 64), 0.2 if bad else 1.0, dtype=np.float32) if weighted else None
        m.integrate(pts, i, np.full((48, 64), c, dtype=np.float32), CAMERA, T_ODOM_CAM, weight_image=conf)
        first = False
        highest.append(float(m.map.costs.detach().max()))
    return m, highest


def test_mapper_keeps_a_wall_lethal_through_wrong_views_and_uses_the_weight_image():
    m_votes, _ = _wall_views(15, 0.3, seed=1, estimator="votes")
    m_mean, mean_highest = _wall_views(15, 0.3, seed=1, estimator="mean")
    assert torch.all(m_votes.map.costs.detach() == 1.0) and torch.all(m_votes.map.cost_anchors == 1.0)
    assert min(mean_highest) < LETHAL  # the running mean drops the whole wall below lethal after a wrong view
    # 60 % wrong views: the unweighted median loses the wall; confidences 0.2 on the wrong views keep it.
    lost, _ = _wall_views(15, 0.6, seed=2, estimator="votes")
    kept, _ = _wall_views(15, 0.6, seed=2, estimator="votes", weighted=True)
    assert float(lost.map.costs.detach().max()) < LETHAL
    assert torch.all(kept.map.costs.detach() == 1.0)
    with pytest.raises(ValueError, match="weight_image"):
        m_votes.integrate(_wall(), 99, np.ones((48, 64), np.float32), CAMERA, T_ODOM_CAM, weight_image=np.ones((4, 4)))
    with pytest.raises(ValueError, match="cost_estimator"):
        GSplatConfig(cost_estimator="mode")
