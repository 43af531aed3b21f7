"""Fixtures of the surrogate tests."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """One torch thread: torch's OpenMP threads and OpenBLAS's (busy-waiting after numpy calls)
    fight over 2 cores and made the fitting tests ~10x slower (NOTES-performance, trap 1)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
