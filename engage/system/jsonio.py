"""JSON written by engage, with one policy for what JSON cannot hold: NaN and infinities are null.

Every ``--json`` output of the command line, every answer of the robot's service and every JSON
record engage writes goes through :func:`jsonable` (or :func:`dumps`, which calls it): a float
that is NaN or infinite -- an interval that could not be formed, a ratio to a zero -- becomes
``null``, NumPy scalars become the Python numbers they hold, and tuples become lists. The text is
then strict JSON (``allow_nan=False``) that any parser reads; Python's own ``json.dumps`` would
write ``NaN`` and ``Infinity``, which are not JSON.

Example:
    >>> dumps({"tau": float("nan"), "n": np.int64(3), "ci": (0.1, float("inf"))})
    '{"tau": null, "n": 3, "ci": [0.1, null]}'
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["dumps", "json_float", "jsonable"]


def json_float(value: float) -> float | None:
    """``float(value)``, or ``None`` where it is NaN or infinite."""
    value = float(value)
    return value if math.isfinite(value) else None


def jsonable(value: Any) -> Any:
    """``value`` with NaN and infinite floats ``None``, NumPy scalars unwrapped, tuples lists."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return json_float(value)
    if isinstance(value, Mapping):
        return {key: jsonable(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(item) for item in value]
    return value


def dumps(value: Any, **options: Any) -> str:
    """``json.dumps(jsonable(value), allow_nan=False, **options)``: strict JSON."""
    return json.dumps(jsonable(value), allow_nan=False, **options)
