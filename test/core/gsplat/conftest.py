"""Fixtures of the splat core tests."""

import pytest
import torch


@pytest.fixture
def one_thread():
    """One torch thread: on a shared 2-core machine OpenMP spin-waits make 2 threads many times slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
