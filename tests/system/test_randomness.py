"""A seed or a generator, and the streams keyed by names."""

from __future__ import annotations

import zlib

import numpy as np

from engage.system.randomness import as_generator, name_key, seed_sequence, stream


def test_a_stream_is_the_seed_sequence_of_its_keys_with_names_as_crc32():
    expected = np.random.default_rng(
        np.random.SeedSequence(7, spawn_key=(1, zlib.crc32(b"paper-mixed"), 3))
    ).random(5)
    np.testing.assert_array_equal(stream(7, 1, "paper-mixed", 3).random(5), expected)
    assert name_key("paper-mixed") == zlib.crc32(b"paper-mixed")
    assert seed_sequence(7, np.int64(3)).spawn_key == (3,)


def test_streams_differ_by_any_key_and_repeat_for_the_same_keys():
    draws = {keys: stream(0, *keys).random() for keys in [(0, 1), (1, 1), (0, 2), ("a",), ("b",)]}
    assert len(set(draws.values())) == len(draws)
    assert stream(0, "a").random() == draws[("a",)]


def test_a_generator_is_passed_through_and_a_seed_becomes_one():
    rng = np.random.default_rng(1)
    assert as_generator(rng) is rng
    assert as_generator(5).random() == np.random.default_rng(5).random()
