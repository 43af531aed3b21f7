"""One JSON policy: NaN and infinities are null, NumPy scalars are numbers, the text is strict."""

from __future__ import annotations

import json
import math

import numpy as np

from engage.system.jsonio import dumps, json_float, jsonable


def test_nan_and_infinities_are_null_everywhere_in_a_structure():
    value = {"a": math.nan, "b": [1.0, math.inf, (-math.inf, 2)], "c": {"d": np.float64("nan")}}
    assert jsonable(value) == {"a": None, "b": [1.0, None, [None, 2]], "c": {"d": None}}
    text = dumps(value)
    assert json.loads(text) == {"a": None, "b": [1.0, None, [None, 2]], "c": {"d": None}}
    assert "NaN" not in text and "Infinity" not in text


def test_numpy_scalars_become_python_numbers_and_other_values_stay():
    assert dumps({"n": np.int64(3), "x": np.float32(0.5), "ok": np.bool_(True), "s": "t"}) == (
        '{"n": 3, "x": 0.5, "ok": true, "s": "t"}'
    )
    assert json_float(2) == 2.0 and json_float(np.float64(math.inf)) is None


def test_options_pass_through():
    assert dumps({"b": 1, "a": 2}, sort_keys=True) == '{"a": 2, "b": 1}'
