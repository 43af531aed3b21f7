"""One thread per process, for the duration of a simulation.

Every per-trial operation in engage is a small linear-algebra call. With default settings,
torch's OpenMP pool and NumPy/SciPy's OpenBLAS pool each start a thread per core: the pools
oversubscribe the cores, and every small call pays for synchronising threads that have almost
nothing to do, so a simulation runs many times slower than on one thread. engage parallelises
over replicates and processes instead, so :func:`single_threaded` limits both pools to one thread
while engage works and restores the caller's settings afterwards.

Example:
    >>> import torch
    >>> before = torch.get_num_threads()
    >>> with single_threaded():
    ...     torch.get_num_threads()
    1
    >>> torch.get_num_threads() == before
    True
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["one_torch_thread", "single_threaded"]


@contextmanager
def single_threaded() -> Iterator[None]:
    """Limit torch and the BLAS/OpenMP pools to one thread; restore them on exit."""
    import torch
    from threadpoolctl import threadpool_limits

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        torch.set_num_threads(previous)


@contextmanager
def one_torch_thread() -> Iterator[None]:
    """Limit torch to one thread; restore it on exit. Cheap enough to wrap every request.

    :func:`single_threaded` also limits the BLAS pools, which costs milliseconds per call (it
    enumerates the loaded libraries); a robot's learner takes this one around each request.
    """
    import torch

    previous = torch.get_num_threads()
    if previous != 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if previous != 1:
            torch.set_num_threads(previous)
