"""Which model classes a store can hold, and how their states are compared.

A store never imports a module named in the file (that is what pickle does). The model class of a
skill is a short name looked up in :data:`MODEL_CLASSES`, a fixed table of incremp classes that
implement ``to_state() -> (header, arrays)`` and ``from_state(header, arrays)``.
"""

from __future__ import annotations

import importlib
import json
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from incremp.core.model import ContextualModel
from incremp.errors import StoreError, UnknownNameError

#: Short name stored in a skill row -> ``"module:attribute"`` of an incremp model class.
MODEL_CLASSES: dict[str, str] = {
    "ContextualProMP": "incremp.core.contextual:ContextualProMP",
    "ContextualMixture": "incremp.core.mixture:ContextualMixture",
}

State = tuple[dict[str, Any], dict[str, np.ndarray]]


def class_name(model: ContextualModel) -> str:
    """The short name under which ``model``'s class is stored.

    Raises:
        UnknownNameError: the class is not one of :data:`MODEL_CLASSES`.
    """
    name = type(model).__name__
    if name not in MODEL_CLASSES or _load_class(name) is not type(model):
        raise UnknownNameError("model class", name, MODEL_CLASSES)
    return name


def model_class(name: str) -> type:
    """The model class stored under ``name`` (one of :data:`MODEL_CLASSES`).

    Raises:
        UnknownNameError: ``name`` is not one of :data:`MODEL_CLASSES`.
        StoreError: the class cannot be imported.
    """
    return _load_class(name)


def _load_class(name: str) -> type:
    try:
        module, attribute = MODEL_CLASSES[name].split(":")
    except KeyError:
        raise UnknownNameError("model class", name, MODEL_CLASSES) from None
    try:
        return getattr(importlib.import_module(module), attribute)
    except (ImportError, AttributeError):
        raise StoreError(f"model class {name!r} is not available in this incremp") from None


def state_of(model: ContextualModel) -> State:
    """``model.to_state()`` with the header checked to be JSON and the arrays copied."""
    header, arrays = model.to_state()
    header = json.loads(dumps(header))
    return header, {str(k): np.array(v) for k, v in arrays.items()}


def from_state(name: str, header: dict[str, Any], arrays: dict[str, np.ndarray]) -> ContextualModel:
    """Rebuild a model of class ``name`` from its stored state.

    Raises:
        StoreError: the state does not describe a valid model.
    """
    cls = _load_class(name)
    try:
        return cls.from_state(header, arrays)
    except (ValueError, KeyError, TypeError) as exc:
        raise StoreError(f"a stored {name} state cannot be loaded: {exc}") from None


def dumps(obj: Any) -> str:
    """JSON text of ``obj`` (numpy scalars and arrays become numbers and lists)."""
    return json.dumps(obj, sort_keys=True, default=_json_default)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def state_difference(a: State, b: State) -> float:
    """The largest relative difference between two model states (0.0 when bit-identical).

    Each array contributes ``max |x - y| / max(1, max |y|)``; header numbers likewise; a header
    key, array name or shape that differs gives ``inf``. Fingerprint rows (one per
    demonstration held) are compared as a set: their order is the order of teaching.
    """
    header_a, arrays_a = a
    header_b, arrays_b = b
    worst = _header_difference(header_a, header_b)
    if set(arrays_a) != set(arrays_b):
        return math.inf
    for name, x in arrays_a.items():
        y = arrays_b[name]
        if x.shape != y.shape:
            return math.inf
        if name.endswith("fingerprints") and x.ndim == 2:
            # a set of demonstrations: the order in which they were added does not matter
            x, y = x[np.lexsort(x.T[::-1])], y[np.lexsort(y.T[::-1])]
        if x.size == 0:
            continue
        if not (np.issubdtype(x.dtype, np.number) and np.issubdtype(y.dtype, np.number)):
            if not np.array_equal(x, y):
                return math.inf
            continue
        xf, yf = x.astype(float), y.astype(float)
        if not np.array_equal(np.isfinite(xf), np.isfinite(yf)):
            return math.inf
        finite = np.isfinite(yf)
        if not np.all(finite) and not np.array_equal(xf[~finite], yf[~finite]):
            return math.inf
        if np.any(finite):
            diff = np.max(np.abs(xf[finite] - yf[finite]))
            worst = max(worst, float(diff / max(1.0, float(np.max(np.abs(yf[finite]))))))
    return worst


def _header_difference(a: Any, b: Any) -> float:
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return math.inf
        return max((_header_difference(a[k], b[k]) for k in a), default=0.0)
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return math.inf
        return max((_header_difference(x, y) for x, y in zip(a, b, strict=True)), default=0.0)
    if (
        isinstance(a, bool)
        or isinstance(b, bool)
        or not (isinstance(a, int | float) and isinstance(b, int | float))
    ):
        return 0.0 if a == b else math.inf
    if a == b:
        return 0.0
    if not (math.isfinite(a) and math.isfinite(b)):
        return math.inf
    return abs(a - b) / max(1.0, abs(b))


def merged(
    name: str,
    header: dict[str, Any],
    arrays: dict[str, np.ndarray],
    weights: ArrayLike,
    context: ArrayLike,
) -> ContextualModel:
    """The model of state ``(header, arrays)`` plus one demonstration ``[w; c]``, by statistics.

    Two writers taught the same head; the first one's update is the store's head, the second
    one's demonstration is added to it here. For a ``ContextualProMP`` (its state is one
    :class:`~incremp.core.running.RunningGaussian` over ``[w; c]``) the head's sufficient
    statistics ``(n, mean, scatter)`` are merged with those of the demonstration
    (``RunningGaussian.merge``, Chan et al.'s pairwise update); the result equals teaching both
    demonstrations one after the other on one machine (to round-off, ~1e-16 relative). Other
    model classes, and models with forgetting, add it with ``partial_fit_weights`` (eqs. 18-20).
    """
    model = from_state(name, header, arrays)
    w = np.asarray(weights, dtype=float).reshape(-1)
    c = np.asarray(context, dtype=float).reshape(-1)
    if name != "ContextualProMP" or float(header.get("forgetting", 1.0)) != 1.0:
        model.partial_fit_weights(w, c)
        return model
    from incremp.core.running import RunningGaussian

    head = RunningGaussian.from_arrays(arrays)
    sample = RunningGaussian.from_arrays(arrays).reset()
    sample.update(np.concatenate([w, c]))
    head.merge(sample)
    return from_state(name, header, {**arrays, **head.to_arrays()})
