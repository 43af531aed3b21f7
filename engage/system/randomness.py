"""Random numbers: a seed or a generator, and the streams keyed by names.

Randomness enters engage as a seed or a :class:`numpy.random.Generator` at an entry point and is
passed down (scikit-learn's ``check_random_state`` is the model): :func:`as_generator` is the one
place that turns either into a generator. Streams that must not depend on what else runs beside
them -- a replicate's world and strategy, a strategy's bootstrap -- are keyed: :func:`stream`
derives a generator from a root seed and a tuple of keys, each an integer or a name (a name
counts by its CRC-32, :func:`name_key`), through :class:`numpy.random.SeedSequence`'s spawn key.

Example:
    >>> a = stream(0, 1, "paper-mixed", 7).random()
    >>> b = stream(0, 1, "paper-mixed", 7).random()
    >>> a == b, a == stream(0, 1, "ucb", 7).random()
    (True, False)
    >>> rng = as_generator(3)
    >>> as_generator(rng) is rng
    True
"""

from __future__ import annotations

import zlib

import numpy as np

__all__ = ["as_generator", "name_key", "seed_sequence", "stream"]


def as_generator(seed: int | np.random.Generator | None) -> np.random.Generator:
    """``seed`` itself if it is a generator, else ``numpy.random.default_rng(seed)``."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


def name_key(name: str) -> int:
    """The integer a name counts as in a stream's keys: its CRC-32 (UTF-8)."""
    return zlib.crc32(name.encode())


def seed_sequence(seed: int, *keys: int | str) -> np.random.SeedSequence:
    """``SeedSequence(seed, spawn_key=keys)``, each name replaced by :func:`name_key`."""
    spawn = tuple(name_key(k) if isinstance(k, str) else int(k) for k in keys)
    return np.random.SeedSequence(seed, spawn_key=spawn)


def stream(seed: int, *keys: int | str) -> np.random.Generator:
    """The generator of the stream ``keys`` under root ``seed`` (:func:`seed_sequence`)."""
    return np.random.default_rng(seed_sequence(seed, *keys))
