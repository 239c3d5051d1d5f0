"""The signed EDT matches scipy's exact EDT on the same occupancy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from splatblox_ros.core.esdf import signed_distance


def _scipy_signed(occ: np.ndarray, res: float) -> np.ndarray:
    out = ndimage.distance_transform_edt(~occ, sampling=res)
    inside = ndimage.distance_transform_edt(occ, sampling=res)
    return np.where(occ, -inside, out)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("density", [0.001, 0.02, 0.3])
def test_matches_scipy_random(seed: int, density: float) -> None:
    rng = np.random.default_rng(seed)
    occ = rng.random((120, 173)) < density
    # blobs, so inside distances are larger than one cell, some touching the border
    occ |= ndimage.binary_dilation(rng.random(occ.shape) < density / 20, iterations=int(rng.integers(1, 6)))
    d = signed_distance(occ, 0.05)
    np.testing.assert_allclose(d, _scipy_signed(occ, 0.05), atol=1e-5)
    assert (d[occ] < 0).all() and (d[~occ] > 0).all()


def test_blob_on_border_and_corner() -> None:
    occ = np.zeros((50, 60), dtype=bool)
    occ[0:12, 0:9] = True  # corner blob: the inside box touches two borders
    occ[30:50, 40:47] = True  # bottom border
    d = signed_distance(occ, 0.1)
    np.testing.assert_allclose(d, _scipy_signed(occ, 0.1), atol=1e-5)
    assert d[0, 0] == pytest.approx(-0.9)  # nearest free cell (0, 9) is 9 cells away


def test_unobserved_is_nan_and_counts_as_free() -> None:
    occ = np.zeros((20, 20), dtype=bool)
    occ[10, 10] = True
    observed = np.ones_like(occ)
    observed[:, :5] = False
    d = signed_distance(occ, 0.05, observed)
    assert np.isnan(d[:, :5]).all()
    assert d[10, 12] == pytest.approx(0.1)
    assert d[10, 10] == pytest.approx(-0.05)


def test_no_obstacle_is_inf_everywhere() -> None:
    d = signed_distance(np.zeros((8, 9), dtype=bool), 0.05)
    assert np.isposinf(d).all()


def test_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="resolution"):
        signed_distance(np.zeros((4, 4), dtype=bool), 0.0)
    with pytest.raises(ValueError, match="2D"):
        signed_distance(np.zeros(4, dtype=bool), 0.05)
