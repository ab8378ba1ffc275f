"""The contextual model seam: what the teaching loop, the console and the store need of a model.

Both :class:`~incremp.core.contextual.ContextualProMP` (the paper's single joint Gaussian,
eq. 10) and :class:`~incremp.core.mixture.ContextualMixture` (a mixture over ``(w, c)``, the
paper's future work) implement :class:`ContextualModel`. Code outside :mod:`incremp.core` types
models with this protocol, never with ``Any``; :func:`check_model` tests any implementation (in
the spirit of Gymnasium's ``check_env``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from incremp.core.gaussian import Gaussian
from incremp.core.promp import ProMP, ViaPoint


@runtime_checkable
class Prediction(Protocol):
    """``p(tau | c)``: what :meth:`ContextualModel.predict` returns.

    ``mean`` and ``std`` are ``(n_steps, n_dims)`` (or ``(B, n_steps, n_dims)`` for a batch of
    contexts). A mixture's ``mean`` is its most probable component's mean.
    """

    @property
    def mean(self) -> NDArray[np.float64]: ...  # noqa: D102

    @property
    def std(self) -> NDArray[np.float64]: ...  # noqa: D102


@runtime_checkable
class ContextualModel(Protocol):
    """A model of ``p(w, c)`` that is taught one demonstration at a time (Algorithm 1).

    Attributes:
        promp: the :class:`~incremp.core.promp.ProMP` whose weights the model is over (eq. 4
            gives ``w_M = promp.weights(tau_D)``).
        n_dims, n_context, n_basis, n_weights: the sizes.
        n_samples_: demonstrations taught so far (float with forgetting).
        is_fitted: whether :meth:`predict` is defined (data or a prior).
    """

    @property
    def promp(self) -> ProMP: ...  # noqa: D102

    @property
    def n_dims(self) -> int: ...  # noqa: D102

    @property
    def n_context(self) -> int: ...  # noqa: D102

    @property
    def n_basis(self) -> int: ...  # noqa: D102

    @property
    def n_weights(self) -> int: ...  # noqa: D102

    @property
    def n_samples_(self) -> int | float: ...  # noqa: D102

    @property
    def is_fitted(self) -> bool: ...  # noqa: D102

    def predict(
        self,
        context: ArrayLike,
        n_steps: int = 100,
        via_points: Sequence[ViaPoint] | None = None,
    ) -> Prediction:
        """``p(tau | c)`` (eqs. 11-17), optionally also conditioned on via points."""
        ...

    def trajectory_prior(self, n_steps: int = 100) -> Prediction:
        """``p(tau)`` (eqs. 7-9): what the model predicts before any context is given."""
        ...

    def predict_weights(self, context: ArrayLike) -> Gaussian:
        """``p(w | c)`` (eqs. 11-13)."""
        ...

    def novelty(self, context: ArrayLike) -> float | NDArray[np.float64]:
        """How far a context lies from what was taught (Mahalanobis distance under p(c))."""
        ...

    def partial_fit(self, trajectory: Any, context: ArrayLike) -> ContextualModel:
        """Add one demonstration ``(tau, c)``: eq. 4, then eqs. 18-20."""
        ...

    def partial_fit_weights(self, weights: ArrayLike, context: ArrayLike) -> ContextualModel:
        """Add one ``[w_M; c]`` (eqs. 18-20)."""
        ...

    def remove(self, trajectory: Any, context: ArrayLike) -> ContextualModel:
        """Take one demonstration back out (the exact downdate)."""
        ...

    def remove_weights(self, weights: ArrayLike, context: ArrayLike) -> ContextualModel:
        """Take one ``[w_M; c]`` back out (the exact downdate)."""
        ...

    def copy(self) -> ContextualModel:
        """An independent copy (the console updates a copy and swaps it in after the commit)."""
        ...

    def save(self, path: str | os.PathLike) -> Path:
        """Write the model file (npz + JSON header, no pickle)."""
        ...


def check_model(model: ContextualModel, context: ArrayLike, n_steps: int = 50) -> None:
    """Check that ``model`` behaves as a :class:`ContextualModel` on one context.

    Predicts, adds the prediction's own weights as a demonstration on a copy, removes it again
    and checks that the copy returns to the original prediction; the original is not changed.

    Raises:
        TypeError: if an attribute or method of the protocol is missing.
        AssertionError: if a behaviour does not hold (shapes, copy independence, remove).
    """
    if not isinstance(model, ContextualModel):
        missing = [
            n for n in dir(ContextualModel) if not n.startswith("_") and not hasattr(model, n)
        ]
        raise TypeError(f"{type(model).__name__} is not a ContextualModel: missing {missing}")
    c = np.asarray(context, dtype=float)
    dist = model.predict(c, n_steps=n_steps)
    mean = np.asarray(dist.mean)
    assert mean.shape == (n_steps, model.n_dims), f"predict mean has shape {mean.shape}"
    assert np.asarray(dist.std).shape == mean.shape, "predict std differs in shape from mean"
    w = model.promp.weights(mean)
    assert np.shape(w) == (model.n_weights,), f"promp.weights gives shape {np.shape(w)}"
    other = model.copy()
    n0 = model.n_samples_
    other.partial_fit_weights(w, c)
    assert model.n_samples_ == n0, "partial_fit_weights on a copy changed the original"
    other.remove_weights(w, c)
    back = np.asarray(other.predict(c, n_steps=n_steps).mean)
    scale = max(1.0, float(np.abs(mean).max()))
    assert np.allclose(back, mean, atol=1e-6 * scale), "remove_weights did not undo the update"
