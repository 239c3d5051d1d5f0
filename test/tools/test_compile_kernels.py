"""``python -m splatblox_ros.tools.compile_kernels`` (run by ``make setup``) drives the numba
kernels once and fails when no GSplat update ran."""

from __future__ import annotations

import pytest

from splatblox_ros.tools import compile_kernels

pytestmark = pytest.mark.slow


def test_compile_kernels_runs_gsplat_updates(capsys):
    assert compile_kernels.main([]) == 0
    out = capsys.readouterr().out
    assert "GSplat updates in" in out and "numba cache ready" in out
