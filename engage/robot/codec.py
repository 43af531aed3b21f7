"""A pickle-free codec for a learner's state: a JSON tree plus a table of numeric arrays.

A robot's learner is a strategy object (its surrogate, caches, hyperparameters, counters) that has
to survive a restart *exactly*: after a crash, the restored learner must make the decisions the
uninterrupted one would have made, bit for bit. :func:`encode` walks the object graph and returns

* a JSON-compatible tree (strict JSON: no ``NaN`` literals), and
* a mapping of array names to NumPy arrays (saved with :func:`numpy.savez`, read back with
  ``allow_pickle=False``; no array may have the ``object`` dtype): every array of the graph is
  stored flat in one *pack* per dtype, and a tree node names its pack, offset, shape and dtype --
  a learner holds thousands of small arrays, and one file entry each would make a snapshot slow,

and :func:`decode` rebuilds an equal graph from them. Unlike :mod:`pickle`, decoding executes no
code named by the data: the only classes it instantiates are classes *defined in engage*
(``engage.*`` modules, found by module and qualified name -- the allow-list of Ax's JSON
registry, by construction), created with ``cls.__new__`` and filled with their attribute
dictionary (or their own ``__setstate__``). Everything else must be one of the tagged kinds
below, or encoding fails with :class:`SnapshotError` naming the attribute path.

Node tags: ``$float`` (non-finite floats), ``$scalar`` (NumPy scalars, with dtype), ``$bytes``
(base64), ``$tuple``, ``$list``, ``$dict`` (string keys), ``$items`` (other keys), ``$odict``
(:class:`collections.OrderedDict`), ``$array`` / ``$tensor`` (a name in the array table),
``$object`` (an engage class), ``$external`` (an object supplied by the caller, such as the
scenario, which is stored separately), ``$ref`` (a second reference to a list, dict, array,
tensor or object already encoded: shared objects stay shared).

A class that holds something this codec cannot store (UCB's BoTorch model, built around the
surrogate) defines ``__getstate__`` without it and ``__setstate__`` that rebuilds it, as for
:mod:`copy`.

Example:
    >>> import numpy as np
    >>> from engage.surrogates import GPHyperparameters
    >>> state = {"hp": GPHyperparameters(), "x": np.arange(3.0), "nan": float("nan")}
    >>> state["again"] = state["x"]
    >>> tree, arrays = encode(state)
    >>> back = decode(tree, arrays)
    >>> back["hp"] == state["hp"], back["x"].tolist(), back["again"] is back["x"]
    (True, [0.0, 1.0, 2.0], True)
"""

from __future__ import annotations

import base64
import importlib
import math
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any, cast

import numpy as np
import torch

from engage.system.errors import EngageError

__all__ = ["SnapshotError", "decode", "encode"]

_TAGS = (
    "$float",
    "$scalar",
    "$bytes",
    "$tuple",
    "$list",
    "$dict",
    "$items",
    "$odict",
    "$array",
    "$tensor",
    "$object",
    "$external",
    "$ref",
)


class SnapshotError(EngageError, ValueError):
    """A learner's state cannot be encoded, or a stored state cannot be decoded."""


def encode(
    obj: object, externals: Mapping[str, object] | None = None
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Encode ``obj`` as ``(tree, arrays)``.

    Args:
        obj: The object graph (e.g. a started strategy).
        externals: Objects not to store, by name: each occurrence becomes ``{"$external": name}``
            and :func:`decode` puts back the object it is given under that name.

    Returns:
        The JSON-compatible tree and the array table it refers to.

    Raises:
        SnapshotError: Something in the graph is not storable; the message names its path.
    """
    return _Encoder(externals or {}).run(obj)


def decode(
    tree: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray],
    externals: Mapping[str, object] | None = None,
) -> Any:
    """Rebuild the object graph from :func:`encode`'s ``(tree, arrays)``.

    Raises:
        SnapshotError: An unknown tag, a class outside engage, a missing array, or a dangling
            reference.
    """
    return _Decoder(arrays, externals or {}).node(tree, "$")


class _Encoder:
    def __init__(self, externals: Mapping[str, object]) -> None:
        self.externals = {id(v): k for k, v in externals.items()}
        self.memo: dict[int, int] = {}
        self.keep: list[object] = []  # keeps encoded objects alive so ids stay unique
        self.parts: dict[str, list[np.ndarray]] = {}  # flat arrays, one pack per dtype
        self.sizes: dict[str, int] = {}

    def run(self, obj: object) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        root = self.node(obj, "state")
        packs = {name: np.concatenate(parts) for name, parts in self.parts.items()}
        return {"root": root}, packs

    def _remember(self, obj: object) -> int:
        n = len(self.memo)
        self.memo[id(obj)] = n
        self.keep.append(obj)
        return n

    def node(self, obj: object, path: str) -> Any:  # noqa: C901 - one branch per kind
        if obj is None or isinstance(obj, bool | str):
            return obj
        if isinstance(obj, np.generic):
            return self._scalar(obj, path)
        if isinstance(obj, int):
            return obj
        if isinstance(obj, float):
            return obj if math.isfinite(obj) else {"$float": repr(obj)}
        if id(obj) in self.externals:
            return {"$external": self.externals[id(obj)]}
        if id(obj) in self.memo:
            return {"$ref": self.memo[id(obj)]}
        if isinstance(obj, bytes):
            return {"$bytes": base64.b64encode(obj).decode("ascii")}
        if isinstance(obj, tuple) and type(obj) is tuple:
            return {"$tuple": [self.node(x, f"{path}[{i}]") for i, x in enumerate(obj)]}
        if type(obj) is list:
            n = self._remember(obj)
            return {"$id": n, "$list": [self.node(x, f"{path}[{i}]") for i, x in enumerate(obj)]}
        if type(obj) in (dict, OrderedDict):
            return self._mapping(cast(dict[Any, Any], obj), path)
        if isinstance(obj, np.ndarray):
            return self._array(obj, path, "$array")
        if isinstance(obj, torch.Tensor):
            if obj.requires_grad or obj.device.type != "cpu":
                raise SnapshotError(f"{path}: a tensor with gradients or off the CPU")
            return self._array(obj, path, "$tensor")
        return self._object(obj, path)

    def _scalar(self, obj: np.generic, path: str) -> dict[str, Any]:
        if obj.dtype.kind not in "biuf":
            raise SnapshotError(f"{path}: NumPy scalar of dtype {obj.dtype} is not storable")
        value = obj.item()
        if isinstance(value, float) and not math.isfinite(value):
            value = {"$float": repr(value)}
        return {"$scalar": obj.dtype.str, "value": value}

    def _mapping(self, obj: dict, path: str) -> dict[str, Any]:
        n = self._remember(obj)
        if type(obj) is dict and all(isinstance(k, str) for k in obj):
            return {"$id": n, "$dict": {k: self.node(v, f"{path}.{k}") for k, v in obj.items()}}
        items = [
            [self.node(k, f"{path}<key {i}>"), self.node(v, f"{path}[{k!r}]")]
            for i, (k, v) in enumerate(obj.items())
        ]
        return {"$id": n, ("$odict" if type(obj) is OrderedDict else "$items"): items}

    def _array(self, obj: np.ndarray | torch.Tensor, path: str, tag: str) -> dict[str, Any]:
        values = obj.detach().numpy() if isinstance(obj, torch.Tensor) else obj
        if values.dtype.hasobject:
            raise SnapshotError(f"{path}: an array of Python objects is not storable")
        n = self._remember(obj)
        pack = f"{values.dtype.kind}{values.dtype.itemsize}{values.dtype.byteorder.strip('=|')}"
        offset = self.sizes.get(pack, 0)
        self.parts.setdefault(pack, []).append(np.array(values, copy=True).reshape(-1))
        self.sizes[pack] = offset + values.size
        return {"$id": n, tag: [pack, offset, list(values.shape), values.dtype.str]}

    def _object(self, obj: object, path: str) -> dict[str, Any]:
        cls = type(obj)
        if not cls.__module__.startswith("engage.") or "<locals>" in cls.__qualname__:
            raise SnapshotError(
                f"{path}: a {cls.__module__}.{cls.__qualname__} is not storable (only engage "
                "classes, NumPy arrays, tensors and plain Python values are)"
            )
        custom = cls.__getstate__ is not object.__getstate__
        state = obj.__getstate__() if custom else _attributes(obj)
        if not isinstance(state, dict):
            raise SnapshotError(f"{path}: {cls.__qualname__}.__getstate__ must return a dict")
        n = self._remember(obj)
        return {
            "$id": n,
            "$object": f"{cls.__module__}:{cls.__qualname__}",
            # attributes in sorted order: the encoding does not depend on assignment order
            "state": {k: self.node(state[k], f"{path}.{k}") for k in sorted(state)},
        }


class _Decoder:
    def __init__(self, arrays: Mapping[str, np.ndarray], externals: Mapping[str, object]) -> None:
        self.arrays = arrays
        self.externals = externals
        self.memo: dict[int, object] = {}

    def node(self, tree: Any, path: str) -> Any:  # noqa: C901 - one branch per tag
        if tree is None or isinstance(tree, bool | int | float | str):
            return tree
        if isinstance(tree, list):
            raise SnapshotError(f"{path}: an untagged list")
        if not isinstance(tree, dict):
            raise SnapshotError(f"{path}: unexpected {type(tree).__name__}")
        if "root" in tree and path == "$":
            return self.node(tree["root"], "state")
        tag = next((t for t in _TAGS if t in tree), None)
        if tag is None:
            raise SnapshotError(f"{path}: a node without a known tag ({sorted(tree)[:3]})")
        value = tree[tag]
        if tag == "$float":
            return float(value)
        if tag == "$scalar":
            inner = tree["value"]
            if isinstance(inner, dict):
                inner = float(inner["$float"])
            return np.dtype(value).type(inner)
        if tag == "$bytes":
            return base64.b64decode(value)
        if tag == "$tuple":
            return tuple(self.node(x, f"{path}[{i}]") for i, x in enumerate(value))
        if tag == "$external":
            if value not in self.externals:
                raise SnapshotError(f"{path}: external object {value!r} was not supplied")
            return self.externals[value]
        if tag == "$ref":
            if value not in self.memo:
                raise SnapshotError(f"{path}: reference to object {value} before its definition")
            return self.memo[value]
        n: Any = tree.get("$id")  # an int in a well-formed tree
        if tag == "$list":
            out: Any = []
            self.memo[n] = out
            out.extend(self.node(x, f"{path}[{i}]") for i, x in enumerate(value))
            return out
        if tag == "$dict":
            out = {}
            self.memo[n] = out
            out.update((k, self.node(v, f"{path}.{k}")) for k, v in value.items())
            return out
        if tag in ("$items", "$odict"):
            out = OrderedDict() if tag == "$odict" else {}
            self.memo[n] = out
            for i, (k, v) in enumerate(value):
                key = self.node(k, f"{path}<key {i}>")
                out[key] = self.node(v, f"{path}[{key!r}]")
            return out
        if tag in ("$array", "$tensor"):
            array = self._array(value, path)
            out = torch.from_numpy(array) if tag == "$tensor" else array
            self.memo[n] = out
            return out
        return self._object(tree, n, path)

    def _array(self, value: Any, path: str) -> np.ndarray:
        try:
            pack, offset, shape, dtype = value
            size = math.prod(shape)
            flat = self.arrays[pack]
        except (TypeError, ValueError, KeyError):
            raise SnapshotError(
                f"{path}: array {value!r} is missing from the array table"
            ) from None
        if flat.dtype.str != dtype or not 0 <= offset <= offset + size <= flat.size:
            raise SnapshotError(f"{path}: array {value!r} does not fit its pack {pack!r}")
        return flat[offset : offset + size].reshape(shape).copy()

    def _object(self, tree: dict[str, Any], n: int, path: str) -> object:
        cls: Any = _engage_class(tree["$object"], path)  # any engage class: its own __new__
        obj = cls.__new__(cls)
        self.memo[n] = obj
        state = {k: self.node(v, f"{path}.{k}") for k, v in tree["state"].items()}
        if hasattr(cls, "__setstate__") and cls.__setstate__ is not getattr(
            object, "__setstate__", None
        ):
            obj.__setstate__(state)
        else:
            for key, value in state.items():
                object.__setattr__(obj, key, value)  # also slots and frozen dataclasses
        return obj


def _attributes(obj: object) -> dict[str, Any]:
    """An object's attributes: its ``__dict__`` and any ``__slots__`` that are set."""
    state = dict(getattr(obj, "__dict__", {}))
    for cls in type(obj).__mro__:
        for name in getattr(cls, "__slots__", ()):
            if name not in ("__dict__", "__weakref__") and hasattr(obj, name):
                state[name] = getattr(obj, name)
    return state


def _engage_class(name: str, path: str) -> type:
    module_name, _, qualname = str(name).partition(":")
    if not module_name.startswith("engage.") or not qualname:
        raise SnapshotError(f"{path}: class {name!r} is not an engage class; refusing to load it")
    try:
        target: Any = importlib.import_module(module_name)
        for part in qualname.split("."):
            target = getattr(target, part)
    except (ImportError, AttributeError):
        raise SnapshotError(
            f"{path}: class {name!r} does not exist in this version of engage"
        ) from None
    if not isinstance(target, type) or target.__module__ != module_name:
        raise SnapshotError(f"{path}: {name!r} is not a class defined in engage")
    return target
