"""The grid caches an engine keeps up to date, and the one rule for which grids it keeps.

Use :class:`GridCaches` in an engine that keeps, per distance grid, a cache of what its grid
predictions share across calls (the exact engines' ``W = L^-1 k_d(D, grid)``, the Hilbert
engines' distance-only variance): it holds the ``capacity`` most recently used grids, keyed by
the grid's values, and drops the least recently used one when a new grid arrives. Every cache
held is updated by every observation, so a small capacity keeps updates cheap; a strategy
normally uses one grid.

Example:
    >>> import numpy as np
    >>> caches = GridCaches(capacity=2)
    >>> for g in (np.zeros(2), np.ones(2), np.zeros(2), np.full(2, 2.0)):
    ...     if caches.get(g) is None:
    ...         _ = caches.add(g, f"cache of {g[0]}")
    >>> caches.values()
    ['cache of 0.0', 'cache of 2.0']
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = ["GridCaches"]

Cache = TypeVar("Cache")


class GridCaches(Generic[Cache]):
    """The caches of the ``capacity`` most recently used grids, least recently used out.

    Args:
        capacity: How many grids to keep (at least 1).
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._caches: OrderedDict[bytes, Cache] = OrderedDict()

    def get(self, grid: NDArray[np.float64]) -> Cache | None:
        """The cache of ``grid`` (now the most recently used), or ``None`` if not held."""
        key = grid.tobytes()
        cache = self._caches.get(key)
        if cache is not None:
            self._caches.move_to_end(key)
        return cache

    def add(self, grid: NDArray[np.float64], cache: Cache) -> Cache:
        """Hold ``cache`` for ``grid``, dropping the least recently used beyond ``capacity``."""
        self._caches[grid.tobytes()] = cache
        while len(self._caches) > self.capacity:
            self._caches.popitem(last=False)
        return cache

    def values(self) -> list[Cache]:
        """The caches held, least recently used first."""
        return list(self._caches.values())

    def clear(self) -> None:
        """Drop every cache."""
        self._caches.clear()
