"""The heap's free pages go back to the operating system (glibc ``malloc_trim``)."""

import ctypes

import numpy as np
import psutil
import pytest

import engage.heap
from engage.heap import release_free_memory


@pytest.mark.skipif(engage.heap._malloc_trim() is None, reason="the C library has no malloc_trim")
def test_freed_heap_parts_leave_the_process():
    """1,000 arrays of 80 KB (below glibc's mmap threshold: heap), freed, stay resident until
    :func:`release_free_memory`, which returns at least half of their 80 MB."""
    process = psutil.Process()
    release_free_memory()
    parts = [np.ones(10_000) for _ in range(1_000)]
    held = process.memory_info().rss
    del parts
    freed_but_kept = process.memory_info().rss
    assert release_free_memory() is True
    after = process.memory_info().rss
    assert held - after > 40e6, (held, freed_but_kept, after)


def test_without_malloc_trim_it_does_nothing(monkeypatch):
    def no_libc(*args, **kwargs):
        raise OSError("no such library")

    engage.heap._malloc_trim.cache_clear()
    monkeypatch.setattr(ctypes, "CDLL", no_libc)
    try:
        assert engage.heap._malloc_trim() is None
        assert release_free_memory() is False
    finally:
        monkeypatch.undo()
        engage.heap._malloc_trim.cache_clear()
