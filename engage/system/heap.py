"""Give the process's freed heap memory back to the operating system.

A simulation grows its log a day at a time in parts of about 100 KB per column (150 replicates x
82 trials x 8 bytes), below glibc's ``mmap`` threshold, so the parts live on the heap; when the
log is assembled the parts are freed, but glibc keeps the freed pages mapped, and the resident
memory of a study worker stays as if the parts were still there (docs/performance.md gives the
size). :func:`release_free_memory` asks the allocator to return them
(glibc's ``malloc_trim(0)``, which also releases free pages inside the heap), the same remedy as
Dask's ``trim_memory`` for its workers. :mod:`engage.bench.memory` calls it before each reading, so
that a leak is not hidden in memory freed earlier. Elsewhere (another C library, another system)
it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

__all__ = ["release_free_memory"]


@functools.cache
def _malloc_trim():
    """The C library's ``malloc_trim`` (glibc), or ``None`` where it has none."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim


def release_free_memory() -> bool:
    """Return the heap's free pages to the operating system (glibc ``malloc_trim(0)``).

    Returns:
        Whether memory was released (``False`` where there was none to release or the C library
        has no ``malloc_trim``).

    Example:
        >>> import numpy as np
        >>> parts = [np.ones(10_000) for _ in range(100)]  # 80 KB each: on the heap
        >>> del parts
        >>> isinstance(release_free_memory(), bool)
        True
    """
    trim = _malloc_trim()
    return bool(trim(0)) if trim is not None else False
