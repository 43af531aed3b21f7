"""The heap's free pages go back to the operating system (glibc ``malloc_trim``)."""

import ctypes

import numpy as np
import psutil
import pytest

import engage.system.heap
from engage.system.heap import release_free_memory


@pytest.mark.skipif(
    engage.system.heap._malloc_trim() is None, reason="the C library has no malloc_trim"
)
def test_freed_heap_parts_leave_the_process_only_when_asked():
    """Every other one of 1,000 arrays of 80 KB (below glibc's mmap threshold: on the heap) is
    freed: 40 MB of holes between live arrays, which ``free`` cannot hand back from the top of
    the heap. They stay resident until :func:`release_free_memory`, which returns most of them."""
    process = psutil.Process()
    release_free_memory()
    parts = [np.ones(10_000) for _ in range(1_000)]
    del parts[::2]
    freed_but_kept = process.memory_info().rss
    assert release_free_memory() is True
    after = process.memory_info().rss
    assert freed_but_kept - after > 30e6, (freed_but_kept, after)
    assert len(parts) == 500 and all(float(p[-1]) == 1.0 for p in parts)  # the others are intact


def test_without_malloc_trim_it_does_nothing(monkeypatch):
    def no_libc(*args, **kwargs):
        raise OSError("no such library")

    engage.system.heap._malloc_trim.cache_clear()
    monkeypatch.setattr(ctypes, "CDLL", no_libc)
    try:
        assert engage.system.heap._malloc_trim() is None
        assert release_free_memory() is False
    finally:
        monkeypatch.undo()
        engage.system.heap._malloc_trim.cache_clear()
