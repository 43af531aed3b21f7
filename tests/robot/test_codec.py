"""The snapshot codec: exact round trips of every strategy, and nothing but engage classes."""

from __future__ import annotations

import json
from collections import OrderedDict
from fractions import Fraction

import numpy as np
import pytest
import torch

from engage.robot.codec import SnapshotError, decode, encode
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies.registry import strategy_from_label
from engage.world.scenario_file import load_scenario

LABELS = [
    "paper-mixed",
    "paper-mixed:preset=fitted",
    "paper-mixed:engine=exact",
    "paper-mixed:likelihood=bernoulli",
    "paper-mixed:engine=exact,position_correlation=0.5",
    "decaying-mixed",
    "ucb",
    "thompson",
    "thompson:engine=exact",
    "random",
    "oracle",
]


def _through_json(obj, externals=None):
    tree, arrays = encode(obj, externals)
    text = json.dumps(tree, allow_nan=False)  # strict JSON
    return decode(json.loads(text), arrays, externals)


@pytest.mark.parametrize("label", LABELS)
def test_a_restored_strategy_continues_bit_for_bit(label):
    scenario = load_scenario("paper")
    live = strategy_from_label(label)
    simulate(scenario, live, SimulationConfig(n_days=1, seed=1))
    copy = _through_json(live, {"scenario": scenario})
    assert copy.scenario_ is scenario
    rng = np.random.default_rng(0)
    for k in range(12):
        t, u = np.array([rng.uniform(0, 12)]), rng.random((1, live.n_uniforms))
        a, b = live.choose_position(t, u), copy.choose_position(t, u)
        da, db = live.choose_distance(a.value, t, u), copy.choose_distance(b.value, t, u)
        np.testing.assert_array_equal(a.value, b.value)
        np.testing.assert_array_equal(da.value, db.value)
        np.testing.assert_array_equal(da.probability, db.probability)
        y = np.array([rng.random() < 0.4])
        live.observe(a.value, t, da.value, y, np.array([True]))
        copy.observe(b.value, t, db.value, y, np.array([True]))
        if k == 6:
            live.end_day(2)
            copy.end_day(2)
    if hasattr(live, "surrogate_"):
        grid = np.linspace(0.0, 5.0, 7)
        for x, y in zip(
            live.surrogate_.predict_grid(np.array([5.0]), grid),
            copy.surrogate_.predict_grid(np.array([5.0]), grid),
            strict=True,
        ):
            np.testing.assert_array_equal(x, y)


def test_plain_values_shared_objects_and_tensors():
    shared = [1, 2]
    value = {
        "floats": [0.1, float("nan"), float("inf"), -float("inf")],
        "scalars": (np.float64(0.25), np.int64(-3), np.bool_(True)),
        "bytes": b"\x00\xff",
        "odict": OrderedDict([(b"k", 1), ("j", 2)]),
        "keys": {3: "three", (1, 2): "pair"},
        "tensor": torch.arange(6, dtype=torch.float64).reshape(2, 3),
        "strings": np.array(["mean", "ci"]),
        "a": shared,
        "b": shared,
    }
    back = _through_json(value)
    assert back["floats"][0] == 0.1 and np.isnan(back["floats"][1])
    assert back["floats"][2:] == [float("inf"), -float("inf")]
    assert [type(x) for x in back["scalars"]] == [np.float64, np.int64, np.bool_]
    assert back["bytes"] == b"\x00\xff" and type(back["odict"]) is OrderedDict
    assert list(back["odict"].items()) == [(b"k", 1), ("j", 2)]
    assert back["keys"] == {3: "three", (1, 2): "pair"}
    assert torch.equal(back["tensor"], value["tensor"])
    assert back["strings"].tolist() == ["mean", "ci"]
    assert back["a"] is back["b"]


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (Fraction(1, 3), "fractions.Fraction is not storable"),
        (lambda: 0, "function is not storable"),
        (np.array([object()]), "array of Python objects"),
        (torch.ones(2, requires_grad=True), "tensor with gradients"),
    ],
)
def test_encoding_refuses_what_it_cannot_restore(value, message):
    with pytest.raises(SnapshotError, match=message):
        encode({"x": value})


@pytest.mark.parametrize(
    ("tree", "message"),
    [
        ({"root": {"$object": "os:system", "$id": 0, "state": {}}}, "not an engage class"),
        ({"root": {"$object": "subprocess:Popen", "$id": 0, "state": {}}}, "not an engage"),
        ({"root": {"$object": "engage.robot.codec:encode", "$id": 0, "state": {}}}, "not a class"),
        ({"root": {"$object": "engage.nowhere:Thing", "$id": 0, "state": {}}}, "does not exist"),
        ({"root": {"$array": "a7", "$id": 0}}, "array 'a7' is missing"),
        ({"root": {"$array": ["f8", 0, [3], "<f8"], "$id": 0}}, "is missing from the array"),
        ({"root": {"$ref": 4}}, "reference to object 4"),
        ({"root": {"$pickle": "gASV"}}, "without a known tag"),
        ({"root": {"$external": "scenario"}}, "external object 'scenario' was not supplied"),
    ],
)
def test_decoding_refuses_anything_else(tree, message):
    with pytest.raises(SnapshotError, match=message):
        decode(tree, {})


def test_arrays_are_packed_one_per_dtype_and_checked_against_their_pack():
    value = [np.arange(k, dtype=float) for k in range(50)]
    value += [np.arange(3), torch.ones(2, 2, dtype=torch.float64)]
    tree, arrays = encode(value)
    assert sorted(arrays) == ["f8", "i8"] and arrays["f8"].size == sum(range(50)) + 4
    back = decode(tree, arrays)
    assert all(np.array_equal(a, b) for a, b in zip(back[:51], value[:51], strict=True))
    assert torch.equal(back[-1], value[-1])
    with pytest.raises(SnapshotError, match="does not fit its pack"):
        decode(tree, {"f8": arrays["f8"][:10], "i8": arrays["i8"]})
